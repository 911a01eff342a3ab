"""One loop of the paper's vision pipeline, with per-stage timings (paper §2.4, Fig. 1).

For each stereo pair: undistort and rectify (§2.3.1–2.3.2) → enhance (§2.2, histogram
equalisation by default) → ORB in the left image → for each feature, block matching along the same
row of the right image (§2.3.3, ``rovlib.vision.stereo``) → triangulation Z = b f / d (eq. 6) → descriptor
matching to the previous left frame → the camera's six velocities from the stacked interaction
matrices, robustly (eqs. 13–16, ``rovlib.vision.motion``) → the distance from the bottom.

Velocities are solved in the rectified left frame (where the stereo depths live) and rotated into
the real left camera's frame, R1ᵀ (R1 rotates camera to rectified coordinates), so that they follow
the contract of the simulator's ``truth.csv``: the left camera's own twist in its own OpenCV frame.
The distance from the bottom is where the left optical axis meets a plane fitted robustly to the
triangulated points (the altitude is the plane's distance along its normal); on a flat bottom both
are exact, on relief they are those of the local mean plane.

Two front ends, chosen by ``PipelineConfig.tracker``:

- ``descriptor`` (``PAPER``, ``DESCRIPTOR``): the chain above, ORB re-detected in every frame. The
  stereo VO baseline (``rovlib.methods.stereo_vo``) needs it: it matches descriptors to keyframes.
- ``klt`` (``TRACKING``, which is ``FAST``): the points are followed instead of re-found
  (``rovlib.vision.tracking``): pyramidal Lucas–Kanade (Lucas & Kanade 1981; Bouguet 2000) carries the
  last frame's points into the new left image from where the last twist predicts them (eq. 13),
  with a forward–backward check, and each point into the right image from its last disparity,
  checked against the rectified epipolar line (§2.3.3) give or take one row offset common to all
  points (a right camera that fires late, ``max_row_offset_px``); FAST corners top the points up in empty
  grid cells; all of it on the rectified images at half resolution (§2.3.1–2.3.2), enhanced there
  by CLAHE for the tracking in time (local contrast where lamps, sand or a dim floor leave little;
  the left–right step uses the images as they are, since each camera's CLAHE maps its own tiles).
  Where tracking fails (a jump, a loss) it falls back to ORB matches between the two
  images, and where no disparity can be guessed (first frame, after a loss) to the row template
  search on rectified images. Triangulation, the velocity solve (eqs. 13–16) and the distance are
  the same. The twist needs ``min_inliers`` consensus points and a distance from the same
  frame's stereo matches (the solve's depths are theirs).

``process`` never raises for bad image content: a frame with too few features, no stereo matches
or no consensus gives an ``Estimate`` with ``valid`` (velocity) or ``distance_valid`` False, finite
zeros in place of the numbers, and the reason.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from rovlib.core import config
from rovlib.vision import enhance, features, gyro as gyro_bias, motion, stereo, tracking
from rovlib.calibration.rectification import StereoCalibration
from rovlib.core.errors import RovlibError, require_positive
from rovlib.core.images import check_image

STAGES = ("rectify", "enhance", "detect", "stereo", "triangulate", "track", "solve")
MIN_PLANE_POINTS = 10
FAST_MOTION_PX = 60  # klt: predicted image motion (half-resolution px) that calls for more LK
PLANE_FILL = 0.6  # klt plane_depth: only when stereo matched fewer than this share of the points
# klt plane_depth: only when the matched disparities scatter about their plane by at most this
# (robust sigma, rectified px; envelope study: ~0.05 over the pool floor, 0.26 under the lamps,
# 0.6-0.8 over relief)
PLANE_FLAT_PX = 0.25
# ... or by this share of the median disparity, if larger: close to the bottom a disparity of
# 430 px (0.2 m) is matched to 0.13-0.28 px over a flat floor (``_refine_rows``), which is 0.05 %
# of the depth (development split of the out-of-sample study)
PLANE_FLAT_SHARE = 0.001
# klt refine_stereo: LK matches within REFINE_ROW_PX of their row are searched again along it,
# +-4 px about LK's disparity with a 15 px template
REFINE_ROW_PX, REFINE_PX, REFINE_WINDOW = 2.0, 4, 15
# klt refine_stereo: where LK fails, the row search +-12 px about the guess, its best match
# ahead of any other by 0.1 in correlation
GUESS_SEARCH_PX, GUESS_DISTINCT = 12, 0.1
PREDICTION_SLACK_PX = 8.0  # klt shift_guess: how far (half-res px) a point may land off its prediction
STEREO_MARGIN_PX = 32  # klt stereo_detect: new points this far (px) inside the right camera's view
# klt shift_rescue: the least phase-correlation peak believed, and the shift's standard error
# (half-resolution px) its covariance assumes
SHIFT_MIN_RESPONSE, SHIFT_STD_PX = 0.3, 1.5
# ... and w, kept from the last twist: one frame's change in distance close up is too noisy to
# give it (development split, 0.2 m: errors of 10-55 mm/s), and a vehicle's heave changes slowly
SHIFT_HEAVE_STD_M_S = 0.01
# klt, with a gyro: the whole image's shift (``_shift_twist``) is scaled by the last distance alone
# where this frame gives none, if that one is at most this many frames old (0.4 s at 5 Hz: the
# bottom's distance changes by under 1 % in that time at the dive cell's rate)
RESCUE_DISTANCE_FRAMES = 2
TWIST_MEMORY = 5  # klt: frames (1 s at 5 Hz) the last valid twist still predicts the image motion


@dataclass(frozen=True)
class PipelineConfig:
    """Choices of the pipeline. ``PAPER`` is what the paper describes; ``FAST`` rovlib's best
    (``TRACKING``); ``DESCRIPTOR`` the descriptor front end with rovlib's narrowed row search. The
    ``klt_*``, ``fb_px``, ``epipolar_px``, ``refill`` and ``min_inliers`` fields are the ``klt``
    tracker's (``match_method``, ``window`` and ``distance_range_m`` serve both)."""

    enhancement: str = "he"
    detector: str = "orb"
    max_features: int = 500
    match_method: str = "ccoeff"
    distance_range_m: tuple[float, float] | None = (0.15, 1.2)  # None: search the whole row
    # Narrow the search to the depths of the previous frame's bottom (+-30 %), within the range
    # above: the bottom cannot move far in 0.2 s at inspection speeds.
    adaptive_range: bool = True
    window: int = 15
    jacobian: str = "mean"
    robust: bool = True
    ratio: float = 0.8
    # Front end: "descriptor" re-detects ORB in every frame and matches descriptors (the paper's);
    # "klt" tracks the points by Lucas-Kanade in time and from left to right (rovlib.vision.tracking).
    tracker: str = "descriptor"
    klt_window: int = 11  # LK window, px of the half-resolution image (22 px at full resolution)
    klt_levels: int = 2  # LK pyramid levels above the half-resolution image
    klt_fast_window: int = 0  # LK window when the predicted motion is fast (0: klt_window + 4)
    klt_stereo_window: int = 15  # left -> right LK window, half-resolution px: a larger patch
    # averages more noise out of the disparity, and with one level and a close guess it is cheap
    klt_stereo_levels: int = 1  # left -> right: the guess (last disparity) is close
    fb_px: float = 0.5  # forward-backward tolerance, half-resolution px
    epipolar_px: float = 1.0  # |y_left - y_right| allowed in rectified px
    refill: float = 0.8  # detect new points when fewer than refill x max_features remain
    min_ncc: float = tracking.MIN_NCC  # least correlation coefficient of an LK stereo match
    plane_depth: bool = False  # klt: depth from the disparity plane where stereo finds none
    # klt: the largest common row offset y_right - y_left (rectified px) the stereo step allows
    # (0: none, the rows must agree within epipolar_px): a right camera that fires late sees the
    # bottom moved along the rows (``_row_offset``)
    max_row_offset_px: float = 0.0
    # klt: a twist whose translational standard error (``motion.speed_std``) exceeds this (m/s)
    # cannot be trusted and is invalid (0: no such test)
    max_speed_std: float = 0.0
    min_inliers: int = 12  # a klt twist needs this many consensus points (one jump fools fewer)
    # klt: the standard error (rad/s) of the gyro rates ``process`` may be given, for the prior
    # on the rotation (``motion.solve_velocity``'s rotation_prior; 0: the gyro is not used)
    gyro_std: float = 0.0
    # klt: the part of gyro_std that is white noise over one interval (rad/s); if > 0 the rest,
    # the gyro's bias, is learned against vision (``rovlib.vision.gyro.GyroBias``) and taken off
    gyro_noise_std: float = 0.0
    # klt: without a twist to predict from, guess the points' motion by the images' shift as a
    # whole (``_shift_guess``) instead of no motion
    shift_guess: bool = False
    # klt: a twist turning faster than this (rad/s) about the camera's x or y axis is invalid
    # (0: no test): the body's pitch and roll rates for the downward rig, which a stable
    # vehicle keeps to a few degrees a second; a strip of points can be fitted by a pitch rate of
    # 60°/s in place of the surge (development split, 0.2 m: 0.2 m/s read as 0.01 m/s)
    max_tilt_rate: float = 0.0
    # klt: refine each LK disparity by the row search about it (``_refine_rows``)
    refine_stereo: bool = False
    # klt: the distance from the stereo points in the twist's consensus, when there are enough
    consensus_distance: bool = False
    # klt: a distance that changed by more than this share since the last frame is invalid, and
    # the stereo matches are searched afresh (0: no test)
    max_distance_jump: float = 0.0
    # klt: a distance whose standard error (``BottomPlane.distance_std``) exceeds this share of
    # it is not valid (0: no test): the plane through a few points in one corner of the view has
    # a tilt the points hardly tell, and the axis meets it far from them
    max_distance_std: float = 0.0
    # klt: new points only where the last frame's disparity plane says the right camera sees
    # them (``_stereo_visible``), packed as densely as the whole image would be
    stereo_detect: bool = False
    # klt refine_stereo: where LK finds no match, the row search about the guess
    # (``GUESS_SEARCH_PX``, a match that stands out by ``GUESS_DISTINCT``)
    rescue_stereo: bool = False
    # klt, with a gyro: where the points give no twist (too few tracked with depth: close to
    # the bottom, fast, over a bland strip), the translation from the whole left image's shift
    # once the gyro's rotation is taken out (``_shift_twist``)
    shift_rescue: bool = False


PAPER = PipelineConfig(distance_range_m=None, adaptive_range=False, jacobian="current")
DESCRIPTOR = PipelineConfig()
# fast: LK tracking of ~150 points (enough for six unknowns; every point costs LK time twice) on
# CLAHE-enhanced half-resolution images (local contrast under lamps, over sand or a dim floor); a
# larger LK window and the plane's depths close to the bottom, where the right camera sees under
# half of the left image; a common row offset for a right camera that fires late; the twist's own
# standard error as a validity test; no fixed depth range, LK's disparities refined along the row,
# the images' shift as LK's guess, the distance from the twist's consensus, and the tilt-rate,
# distance-jump and distance-uncertainty tests against valid-but-wrong intervals (a standard error
# of 1 % keeps a distance within the 2 % the distance controller is scored by, at 2 sigma). Each option's measured effect: the
# envelope study, docs/design.md § Methods; the development split, docs/design.md § Out of sample.
TRACKING = PipelineConfig(tracker="klt", enhancement="clahe", max_features=150,
                          klt_fast_window=31, plane_depth=True, max_row_offset_px=8.0,
                          max_speed_std=0.01, distance_range_m=None, shift_guess=True,
                          refine_stereo=True, consensus_distance=True, max_tilt_rate=0.5,
                          max_distance_jump=0.15, max_distance_std=0.01)
FAST = TRACKING
# The gyro's standard error over one 0.2 s interval: a residual turn-on bias of 0.2 °/s and a noise
# density of 0.03 °/s/√Hz (the low-cost MEMS gyro assumed by rovlib.sim.sensors.InertialUnit; a
# user's datasheet gives theirs): sqrt(0.2² + 0.03² x 5) °/s = 3.7 mrad/s, of which the noise is
# 0.03 x √5 °/s = 1.2 mrad/s.
GYRO_NOISE_STD_RAD_S = math.radians(0.03 * math.sqrt(config.FRAME_RATE_HZ))
GYRO_STD_RAD_S = math.hypot(math.radians(0.2), GYRO_NOISE_STD_RAD_S)
# fast with the rotation from the gyro (``process(..., gyro=)``): visual-inertial, its own name.
# The surge's error over a flat bottom is Z times the pitch rate's (``motion.solve_velocity``),
# which the gyro pins; with three unknowns left, 8 consensus points are as many equations per
# unknown as 12 were for six. Where too few points are tracked with a depth (close to the bottom:
# a bland strip, or the strip's points gone out of view), the whole image's shift once the gyro's
# rotation is out (``shift_rescue``; docs/design.md § Out of sample).
FAST_GYRO = dataclasses.replace(FAST, gyro_std=GYRO_STD_RAD_S, min_inliers=8,
                                gyro_noise_std=GYRO_NOISE_STD_RAD_S, stereo_detect=True,
                                rescue_stereo=True, shift_rescue=True)
TRACKERS = ("descriptor", "klt")


@dataclass(frozen=True)
class Estimate:
    """What one stereo pair (and the one before it) tell: see the module docstring.

    ``twist`` is the left camera's mean twist (u, v, w, p, q, r) since the previous frame, in its
    own frame; ``distance_m`` the distance from the bottom along the left optical axis at this
    frame. Times are milliseconds per stage and in total.
    """

    twist: np.ndarray
    valid: bool
    reason: str
    n_features: int
    n_stereo: int
    n_tracked: int
    n_inliers: int
    distance_m: float
    altitude_m: float
    distance_valid: bool
    timings_ms: dict = field(default_factory=dict)
    # What a sensor for an autopilot needs beyond the numbers above (``rovlib.live.mavlink_sensor``):
    # the twist's least-squares covariance (6 x 6, (m/s, rad/s)^2, the left camera's own frame;
    # ``motion.twist_covariance`` rotated by R1ᵀ) where the method has one and the twist is valid,
    # and the bottom's plane (``BottomPlane``, the left camera's frame) where the distance is valid
    covariance: np.ndarray | None = None
    bottom: "BottomPlane | None" = None


@dataclass
class _Frame:
    normalised: np.ndarray  # N x 2 in the rectified left frame
    descriptors: np.ndarray | None
    depth: np.ndarray  # N, NaN where stereo failed
    xyz: np.ndarray  # N x 3 in the rectified left frame, NaN rows where stereo failed


@dataclass
class _Tracks:
    """The klt front end's points at the last frame (all with a valid disparity)."""

    small: np.ndarray  # the rectified left image at half resolution
    rect: np.ndarray  # N x 2 float32, rectified left pixels (full resolution)
    disparity: np.ndarray  # N, rectified px
    twist: np.ndarray | None  # the last valid twist (rectified frame), for the prediction
    twist_age: int  # frames since that twist was measured
    plane: np.ndarray | None  # disparity = a x + b y + c over the points (rectified px)
    row_offset: float = 0.0  # y_right - y_left of the last frame's stereo matches (rectified px)


@dataclass(frozen=True)
class BottomPlane:
    """The bottom as the plane n·P = ``altitude`` fitted to the stereo points (``bottom_plane``),
    in the frame of the points (the left camera's own): ``normal`` the unit normal away from the
    camera, ``distance`` where the optical axis meets it, and ``coefficients`` the covariance
    (3 x 3, m², m, 1) of the plane written as Z = c0 + c1 X + c2 Y, from the fit's own residuals:
    s_z² (AᵀA)⁻¹ over the points kept, A = [1, X, Y], s_z the residual spread along Z (the
    least-squares covariance, Björck 1996, §1.1, as ``motion.twist_covariance``). c0 is the
    distance along the optical axis, so its variance is ``coefficients[0, 0]``."""

    normal: np.ndarray
    altitude: float
    distance: float
    coefficients: np.ndarray

    @property
    def distance_std(self) -> float:
        """The standard error (m) of the distance along the optical axis."""
        return math.sqrt(max(float(self.coefficients[0, 0]), 0.0))

    def range_along(self, direction) -> tuple[float, float]:
        """(range, standard error) in m from the camera to the plane along the unit vector
        ``direction`` (the points' frame): altitude / (n·u), and its error from the plane's
        covariance through r = c0 / (u_z − c1 u_x − c2 u_y); (NaN, NaN) if the direction meets
        the plane edge-on (n·u <= 0.2, as the axis test of ``bottom_plane``) or behind."""
        u = np.asarray(direction, float).ravel()
        u = u / np.linalg.norm(u)
        along = float(self.normal @ u)
        if not along > 0.2:
            return math.nan, math.nan
        r = self.altitude / along
        n = self.normal
        c1, c2 = -n[0] / n[2], -n[1] / n[2]
        denominator = u[2] - c1 * u[0] - c2 * u[1]
        gradient = np.array([1.0, r * u[0], r * u[1]]) / denominator
        return r, math.sqrt(max(float(gradient @ self.coefficients @ gradient), 0.0))


def bottom_distance(points: np.ndarray) -> tuple[float, float, bool]:
    """(distance along the optical axis, altitude, valid) of the bottom seen as ``points``
    (N x 3, finite, in the camera's own frame): where the axis meets a plane fitted robustly to
    them (module docstring); the altitude is the plane's distance along its normal. ORB-SLAM3's
    client scores its tracked map points with the same fit (``rovlib.methods.orbslam3``)."""
    plane = bottom_plane(points)
    return (plane.distance, plane.altitude, True) if plane is not None else (0.0, 0.0, False)


def bottom_plane(points: np.ndarray) -> BottomPlane | None:
    """The robust plane fit of ``bottom_distance`` (``BottomPlane``), or None where it gives no
    valid distance."""
    points = np.asarray(points, float).reshape(-1, 3)
    if len(points) < MIN_PLANE_POINTS:
        return None
    # Start from the points near the median depth: a wrong disparity puts a point far off
    # the bottom and would tilt a first least-squares plane through all of them.
    z = points[:, 2]
    keep = np.abs(z - np.median(z)) <= 3 * 1.4826 * np.median(np.abs(z - np.median(z))) + 1e-3
    if keep.sum() < MIN_PLANE_POINTS:
        return None
    for _ in range(3):  # fit, drop points far off the plane (3 MAD), refit
        fitted = keep
        centre = points[keep].mean(axis=0)
        normal = np.linalg.svd(points[keep] - centre, full_matrices=False)[2][2]
        if normal[2] < 0:
            normal = -normal
        offset = (points - centre) @ normal
        spread = 1.4826 * np.median(np.abs(offset[keep])) + 1e-4
        keep = np.abs(offset) < 3 * spread
        if keep.sum() < MIN_PLANE_POINTS:
            return None
    altitude = float(centre @ normal)
    if not (normal[2] > 0.2 and altitude > 0):  # plane seen edge-on or behind the camera
        return None
    return BottomPlane(normal, altitude, altitude / float(normal[2]),
                       _plane_covariance(points[fitted], offset[fitted], float(normal[2])))


def _plane_covariance(points: np.ndarray, offset: np.ndarray, normal_z: float) -> np.ndarray:
    """s_z² (AᵀA)⁻¹ of the plane Z = c0 + c1 X + c2 Y over the fitted ``points`` whose offsets
    from the plane (along its normal) are ``offset``; s_z = s_⊥ / n_z (``BottomPlane``)."""
    A = np.column_stack([np.ones(len(points)), points[:, 0], points[:, 1]])
    variance = float(offset @ offset) / max(len(points) - 3, 1) / normal_z ** 2
    try:
        return variance * np.linalg.inv(A.T @ A)
    except np.linalg.LinAlgError:
        return np.full((3, 3), np.inf)


def stage_clock():
    """(timings, lap): ``lap(stage)`` adds the milliseconds since the previous lap to
    ``timings[stage]`` (a stage may run in pieces: its times add up)."""
    timings = {}
    clock = time.perf_counter()

    def lap(stage):
        nonlocal clock
        now = time.perf_counter()
        timings[stage] = timings.get(stage, 0.0) + (now - clock) * 1e3
        clock = now

    return timings, lap


class VisionPipeline:
    """``process(left, right)`` per stereo pair, in time order; ``reset()`` forgets the last frame."""

    def __init__(self, calibration: StereoCalibration, settings: PipelineConfig = FAST,
                 rate_hz: float = config.FRAME_RATE_HZ):
        if not isinstance(calibration, StereoCalibration):
            raise RovlibError(f"calibration must be a StereoCalibration, got "
                              f"{type(calibration).__name__}")
        self.calibration = calibration
        self.settings = settings
        self.dt = 1.0 / require_positive("rate", rate_hz)
        self.rectifier = calibration.rectifier()
        self.enhance = enhance.get(settings.enhancement)
        self.method = features.Method(settings.detector, settings.max_features)
        stereo.method_code(settings.match_method)  # an unknown name fails here, listing the known
        P1, P2 = calibration.P1, calibration.P2
        self.f, self.cx, self.cy = float(P1[0, 0]), float(P1[0, 2]), float(P1[1, 2])
        self.baseline = float(-P2[0, 3] / P2[0, 0])
        if not self.baseline > 0:
            raise RovlibError(f"calibration's rectified baseline is {self.baseline!r}: the right "
                              f"camera must be to the right of the left one")
        self.disparity_range = None if settings.distance_range_m is None else \
            stereo.disparity_range(self.f, self.baseline, settings.distance_range_m)
        self.R1 = np.asarray(calibration.R1, float)
        self._previous: _Frame | None = None
        self._gyro = None  # this pair's gyro rates in the rectified frame (``process``)
        self._bias = None  # the gyro's bias, learned against vision (``gyro_noise_std``)
        if settings.gyro_std > 0 and settings.gyro_noise_std > 0:
            if not settings.gyro_std > settings.gyro_noise_std:
                raise RovlibError(f"gyro_std ({settings.gyro_std:g} rad/s) must exceed its white "
                                  f"noise part gyro_noise_std ({settings.gyro_noise_std:g})")
            self._bias = gyro_bias.GyroBias(
                math.sqrt(settings.gyro_std ** 2 - settings.gyro_noise_std ** 2),
                settings.gyro_noise_std)
        self._last_distance = None  # the last frame's distance (klt ``max_distance_jump``)
        self._distance_age = 0  # frames since ``_last_distance`` was measured
        self._bottom = None  # the last ``_distance``'s plane (``Estimate.bottom``)
        self._covariance = None  # the last ``_motion``'s twist covariance (rectified frame)
        self._float_maps = None  # the rectification maps as floats, for ``_refine_rows``
        self._rng = np.random.default_rng(0)
        if settings.tracker not in TRACKERS:
            raise RovlibError(f"unknown tracker {settings.tracker!r}; known: {', '.join(TRACKERS)}")
        self._klt: _Tracks | None = None
        if settings.tracker == "klt":
            self._half = tracking.HalfRectifier(calibration)
            self._orb = cv2.ORB_create(500)
            self._fast_threshold = tracking.FAST_THRESHOLD
            width, height = calibration.image_size
            # grid cell (full-resolution px) such that ~1.5 x max_features cells cover the image
            self._cell = max(8, int(np.sqrt(width * height / (1.5 * settings.max_features))))
            # phase correlation's window over a rectified image (``_image_row_offset``), made once
            self._hanning = cv2.createHanningWindow((width, height), cv2.CV_32F)
            self._hanning_half = cv2.createHanningWindow((width // 2, height // 2), cv2.CV_32F)

    def reset(self) -> None:
        self._previous = None
        self._klt = None
        self._last_distance = None

    def process(self, left: np.ndarray, right: np.ndarray, gyro=None) -> Estimate:
        """One loop on a raw (distorted) stereo pair of the calibration's size. ``gyro``: the left
        camera's mean angular rate (p, q, r) since the previous pair, rad/s in its own frame,
        from a gyro (through the mount), used when ``settings.gyro_std`` > 0."""
        timings, lap = stage_clock()
        self._gyro = None
        if gyro is not None and self.settings.gyro_std > 0:
            gyro = np.asarray(gyro, float).ravel()
            if gyro.shape == (3,) and np.isfinite(gyro).all():  # else: vision alone
                self._gyro = self.R1 @ gyro  # into the rectified frame, where the solve is

        try:  # a frame of the wrong kind is a frame without an estimate, not a crash
            check_image(left, "left image")
            check_image(right, "right image")
            if left.ndim == 3:
                left, right = enhance.to_gray(left), enhance.to_gray(right)
            if self.settings.tracker == "klt":
                self._check_size(left, right)
            else:
                rect_left, rect_right = self.rectifier.rectify(left, right)
        except RovlibError as error:
            self.reset()
            lap("rectify")
            empty = features.Features((), None, 0.0)
            return self._result(np.zeros(6), False, str(error), empty, 0, 0, 0, 0.0, 0.0, False,
                                timings, lap)
        if self.settings.tracker == "klt":
            return self._process_klt(left, right, timings, lap)
        lap("rectify")
        gray_left, gray_right = self.enhance(rect_left), self.enhance(rect_right)
        lap("enhance")
        found = self.method.detect(gray_left)
        lap("detect")
        points = found.points.astype(np.float64)
        if len(points):
            matches = stereo.match(gray_left, gray_right, points, self.settings.match_method,
                                   self._search_range(), window=self.settings.window)
            disparity = np.where(matches.valid, matches.disparity, np.nan)
        else:
            disparity = np.empty(0)
        lap("stereo")
        xyz = stereo.triangulate(points, disparity, self.f, self.cx, self.cy, self.baseline)
        distance, altitude, distance_ok = self._distance(xyz)
        normalised = np.column_stack([(points[:, 0] - self.cx) / self.f,
                                      (points[:, 1] - self.cy) / self.f]) if len(points) else \
            np.empty((0, 2))
        frame = _Frame(normalised, found.descriptors, xyz[:, 2] if len(xyz) else np.empty(0),
                       xyz if len(xyz) else np.empty((0, 3)))
        lap("triangulate")
        previous, self._previous = self._previous, frame
        n_stereo = int(np.isfinite(frame.depth).sum())
        self._covariance = None  # set by this class's ``_motion``, not by a subclass's own
        twist_rect, valid, reason, n_tracked, n_inliers = self._motion(previous, frame, lap)
        twist = np.concatenate([self.R1.T @ twist_rect[:3], self.R1.T @ twist_rect[3:]])
        return self._result(twist, valid, reason, found, n_stereo, n_tracked, n_inliers,
                            distance, altitude, distance_ok, timings, lap,
                            covariance=self._covariance, bottom=self._bottom)

    def _track(self, first: _Frame, second: _Frame) -> np.ndarray:
        """Descriptor matches (K x 2 indices) from frame ``first`` to frame ``second``."""
        if first.descriptors is None or second.descriptors is None:
            return np.empty((0, 2), int)
        return self.method.match(features.Features((), first.descriptors, 0.0),
                                 features.Features((), second.descriptors, 0.0),
                                 self.settings.ratio)[0]

    def _motion(self, previous: _Frame | None, frame: _Frame, lap):
        """(twist in the rectified frame, valid, reason, tracked, inliers): eqs. (13)–(16)."""
        if previous is None:
            return np.zeros(6), False, "first frame", 0, 0
        pairs = self._track(previous, frame)
        lap("track")
        first, second = pairs[:, 0], pairs[:, 1]
        estimate = motion.solve_velocity(
            previous.normalised[first], frame.normalised[second], previous.depth[first], self.dt,
            frame.depth[second] if self.settings.jacobian == "mean" else None,
            jacobian=self.settings.jacobian, robust=self.settings.robust, rng=self._rng)
        self._covariance = estimate.covariance  # for ``process`` (a subclass's scale is its own)
        return estimate.twist, estimate.valid, estimate.reason, len(pairs), estimate.n_inliers

    def _result(self, twist, valid, reason, found, n_stereo, n_tracked, n_inliers, distance,
                altitude, distance_ok, timings, lap, *, covariance=None, bottom=None):
        """The ``Estimate``; ``covariance`` is the twist's in the rectified frame (rotated here
        into the real left camera's, as the twist is), ``bottom`` the plane of the distance."""
        lap("solve")
        for stage in STAGES:
            timings.setdefault(stage, 0.0)
        timings["total"] = sum(timings[s] for s in STAGES)
        if not np.all(np.isfinite(twist)):
            twist, valid, reason = np.zeros(6), False, "non-finite velocity"
        n_features = found if isinstance(found, int) else len(found.keypoints)
        if valid and covariance is not None:
            B = np.zeros((6, 6))
            B[:3, :3] = B[3:, 3:] = self.R1.T  # rectified -> real left frame, as the twist
            covariance = B @ covariance @ B.T
        return Estimate(twist if valid else np.zeros(6), bool(valid), reason,
                        n_features, n_stereo, n_tracked, n_inliers, distance, altitude,
                        distance_ok, timings, covariance if valid else None,
                        bottom if distance_ok else None)

    def _search_range(self):
        """The disparity range to search: the configured one, narrowed to the last bottom."""
        if not (self.settings.adaptive_range and self.disparity_range and self._previous):
            return self.disparity_range
        depth = self._previous.depth[np.isfinite(self._previous.depth)]
        if len(depth) < MIN_PLANE_POINTS:
            return self.disparity_range
        near, far = np.percentile(depth, [2, 98])
        lo, hi = stereo.disparity_range(self.f, self.baseline, (near / 1.3, far * 1.3), margin=0)
        lo, hi = max(lo, self.disparity_range[0]), min(hi, self.disparity_range[1])
        return (lo, hi) if hi - lo >= 4 else self.disparity_range

    def _distance(self, xyz_rect: np.ndarray) -> tuple[float, float, bool]:
        """(distance along the left optical axis, altitude, valid) from a robust plane fit;
        the plane itself is kept in ``_bottom`` (the last call's is the frame's distance)."""
        self._bottom = None
        if not len(xyz_rect):
            return 0.0, 0.0, False
        good = np.isfinite(xyz_rect).all(axis=1)
        self._bottom = bottom_plane(xyz_rect[good] @ self.R1)  # rectified -> real left (R1ᵀ P)
        plane = self._bottom
        return (plane.distance, plane.altitude, True) if plane is not None else (0.0, 0.0, False)

    # --- the klt front end (rovlib.vision.tracking) -------------------------------------------

    def _check_size(self, left: np.ndarray, right: np.ndarray) -> None:
        size = tuple(self.calibration.image_size)
        for view, image in (("left", left), ("right", right)):
            if image.shape[1::-1] != size:
                raise RovlibError(f"{view} image is {image.shape[1]}x{image.shape[0]}, the "
                                  f"calibration is for {size[0]}x{size[1]}")

    def _process_klt(self, left, right, timings, lap) -> Estimate:
        """One loop of the tracking front end (``rovlib.vision.tracking``); same stages and contract.

        Stages: ``enhance``, ``rectify`` the images at half resolution, ``track``
        the last points into this left image, ``detect`` new ones where they thinned out,
        ``stereo`` by LK into the right image, ``triangulate`` (eq. 6), ``solve`` (eqs. 13–16).
        """
        s = self.settings
        self._distance_age += 1
        # enhanced at half resolution, where LK works: a quarter of the pixels (CLAHE ~1 ms)
        reduced = tracking.reduce(left), tracking.reduce(right)
        half_left = self.enhance(reduced[0])  # only the left image is tracked in time
        lap("enhance")
        small_left = self._half.remap(half_left, 0)
        # left to right on the images as they are: each camera's CLAHE maps its own tiles, which
        # the other view frames differently, and that biases the disparity (docs/design.md
        # § Methods); in time, one camera, it is harmless
        plain_left = small_left if s.enhancement == "none" else self._half.remap(reduced[0], 0)
        plain_right = self._half.remap(reduced[1], 1)
        lap("rectify")
        state, self._klt = self._klt, None
        prev_index = np.empty(0, int)
        rect = np.empty((0, 2), np.float32)
        guess_disparity = np.empty(0)
        note = ""
        if state is not None and len(state.rect):
            half, ok, note = self._follow(state, small_left)
            prev_index = np.flatnonzero(ok)
            rect = tracking.to_full(half[ok])
            guess_disparity = state.disparity[ok]
        lap("track")
        wanted = s.max_features - len(rect)
        if len(rect) < s.refill * s.max_features:
            cell, where = self._cell, None
            if s.stereo_detect and state is not None and state.plane is not None:
                cell, where = self._stereo_visible(state.plane)
            new, self._fast_threshold = tracking.detect(
                small_left, tracking.to_half(rect), cell / 2, wanted, self._fast_threshold,
                where=where)
            rect = np.vstack([rect, tracking.to_full(new)]).astype(np.float32)
        lap("detect")
        plane = state.plane if state is not None else None
        fresh = rect[len(guess_disparity):]  # new points: the last frame's disparity plane
        guess_disparity = np.concatenate([guess_disparity, fresh @ plane[:2] + plane[2]
                                          if plane is not None else np.full(len(fresh), np.nan)])
        disparity, row_offset = self._stereo_klt(
            left, right, plain_left, plain_right, rect, guess_disparity,
            state.row_offset if state is not None else 0.0)
        lap("stereo")
        xyz = stereo.triangulate(rect, disparity, self.f, self.cx, self.cy, self.baseline) \
            if len(rect) else np.empty((0, 3))
        # the distance from the stereo points (``_distance``), unless the twist's consensus gives
        # it (below): fitted once, when known which
        distance = None
        matched = np.isfinite(disparity)
        plane_now = self._plane(rect[matched], disparity[matched])
        if s.plane_depth and plane_now is not None and matched.sum() < PLANE_FILL * len(rect) \
                and self._flat(plane_now, rect[matched], disparity[matched]):
            # Points the right camera does not see (close to the bottom it sees under half of
            # the left image) get their depth from this frame's disparity plane: the twist is
            # then solved over the whole image, not a strip, where a surge and a pitch rate
            # move the points alike (the error of v follows Z x that of p). Only over a flat
            # bottom (``_flat``): over rocks the plane's depths are wrong by centimetres, yet
            # within the consensus threshold, and they biased the twist (relief, 0.2 m:
            # surge error 1.4/3.4 mm/s median/p90 without the plane, 3.3/7.2 with it).
            guessed = rect @ plane_now[:2] + plane_now[2]
            lo = self.disparity_range[0] if self.disparity_range else 1.0
            fill = ~matched & (guessed >= lo)
            disparity = np.where(fill, guessed, disparity)
            xyz[fill] = stereo.triangulate(rect[fill], disparity[fill], self.f, self.cx, self.cy,
                                           self.baseline)
        good = np.isfinite(disparity)
        normalised = np.column_stack([(rect[:, 0] - self.cx) / self.f,
                                      (rect[:, 1] - self.cy) / self.f]) if len(rect) else \
            np.empty((0, 2))
        frame = _Frame(normalised[good], None, xyz[good, 2], xyz[good])
        lap("triangulate")
        previous, self._previous = self._previous, frame
        alone = (None, None)  # the rotation the flow gives alone, for the gyro's bias
        covariance = None
        if state is None or previous is None:
            twist_rect, valid, reason, n_pairs, n_inliers = np.zeros(6), False, "first frame", 0, 0
        else:
            tracked = good[:len(prev_index)]  # tracked points that kept a stereo match
            first, second = prev_index[tracked], np.flatnonzero(tracked)
            second_in_frame = np.cumsum(good)[second] - 1
            estimate = motion.solve_velocity(
                previous.normalised[first], frame.normalised[second_in_frame],
                previous.depth[first], self.dt, frame.depth[second_in_frame]
                if s.jacobian == "mean" else None, jacobian=s.jacobian, robust=s.robust,
                rng=self._rng, sampling="vectorised",
                rotation_prior=self._rotation_prior())
            twist_rect, valid, reason = estimate.twist, estimate.valid, estimate.reason
            n_pairs, n_inliers = len(first), estimate.n_inliers
            covariance = estimate.covariance
            alone = (estimate.rotation_alone, estimate.rotation_information)
            if valid and s.consensus_distance:
                # the distance from the stereo points the motion agrees with: a point matched to
                # the wrong repeat of a pattern (a pool's grid) has the wrong depth, so its flow
                # disagrees with the twist's by far more than the consensus threshold
                agreed = np.flatnonzero(good)[second_in_frame[estimate.inliers]]
                agreed = agreed[matched[agreed]]
                if len(agreed) >= MIN_PLANE_POINTS:
                    distance, altitude, distance_ok = self._distance(xyz[agreed])
            if distance is None:  # the stereo points (the plane's fill is not theirs)
                distance, altitude, distance_ok = self._distance(xyz[matched])
            if valid and s.max_tilt_rate > 0 and \
                    np.abs(self.R1.T @ estimate.twist[3:])[:2].max() > s.max_tilt_rate:
                valid, reason = False, (f"implausible rate about the camera's x or y axis "
                                        f"(over {s.max_tilt_rate:g} rad/s)")
            if valid and n_inliers < s.min_inliers:
                valid, reason = False, f"{n_inliers} consensus points, {s.min_inliers} needed"
            if valid and s.max_speed_std > 0 and estimate.speed_std > s.max_speed_std:
                # too few points, or too little agreement among them, to pin the speed down
                # (a tiled floor's few corners, the strip of rocks both cameras see at 0.2 m)
                valid, reason = False, (f"speed uncertain: standard error "
                                        f"{estimate.speed_std * 1e3:.1f} mm/s")
            if valid and not distance_ok:
                # every depth of the solve comes from this frame's stereo matches (and their
                # plane): where they are too few to give a distance they do not give the twist's
                # scale either (right frame 10 ms late: 76 % of the intervals valid and wrong)
                valid, reason = False, "no distance from this frame's stereo matches"
            # not with a distance its plane is unsure of (below): after a jump there is no last
            # one to temper it, and the image's shift takes its scale whole
            depth = self._rescue_depth(distance if distance_ok and not
                                       self._uncertain(distance) else None)
            if not valid and s.shift_rescue and depth is not None:
                rescued = self._shift_twist(state, small_left, depth)
                if rescued is not None:
                    twist_rect, covariance = rescued
                    valid, reason, alone = True, "ok (the whole image's shift)", (None, None)
            if not valid and note:
                reason = f"{reason} ({note})"
        if distance is None:
            distance, altitude, distance_ok = self._distance(xyz[matched])
        jumped = False
        # Development split, 0.25 m turning with the right camera 10 ms late: the distances 2-95 %
        # off had a standard error over 1 % (11 of 12), against 6 of 1471 right ones
        # (docs/design.md § Out of sample). Such a distance is not valid, nor the next frame's
        # reference for the jump test; the twist, whose depths are the points' own, stands.
        uncertain = distance_ok and self._uncertain(distance)
        if s.max_distance_jump > 0 and distance_ok:
            last = self._last_distance
            if last is not None and abs(distance - last) > s.max_distance_jump * last:
                # Over a repeating floor (a pool's grid) the stereo step can lock onto the next
                # repeat, and each frame's guess (the last disparity) keeps it there: the depth
                # comes out 25-100 % long, the twist scaled with it, both self-consistent. The
                # bottom does not move by that much in one frame: this frame says nothing, and the
                # next searches its rows afresh (no disparity is carried over) and is believed.
                # Tested before the uncertainty below: a far-off distance may be such a lock,
                # and only a fresh search ends it.
                jumped = True
                valid, distance_ok = False, False
                reason = f"distance jumped from {last:.3f} to {distance:.3f} m"
            if jumped:
                self._last_distance = None
            elif not uncertain:
                self._last_distance, self._distance_age = distance, 0
        if uncertain and distance_ok:
            distance_ok = False
        if valid and self._bias is not None and alone[0] is not None:
            self._bias.update(self._gyro, *alone)
        # The prediction keeps the last valid twist through a few lost frames: the vehicle does
        # not stop because the camera lost its points, and the prediction is what finds them again.
        if valid:
            last_twist, age = twist_rect, 0
        elif state is not None and state.twist is not None and state.twist_age < TWIST_MEMORY:
            last_twist, age = state.twist, state.twist_age + 1
        else:
            last_twist, age = None, 0
        if jumped:  # carry the points, not their disparities: the rows are searched again
            self._klt = _Tracks(small_left, np.empty((0, 2), np.float32), np.empty(0), last_twist,
                                age, None, row_offset)
        else:
            self._klt = _Tracks(small_left, rect[good], disparity[good], last_twist, age,
                                plane_now, row_offset)
        twist = np.concatenate([self.R1.T @ twist_rect[:3], self.R1.T @ twist_rect[3:]])
        return self._result(twist, valid, reason, int(len(rect)), int(matched.sum()), n_pairs,
                            n_inliers, distance, altitude, distance_ok, timings, lap,
                            covariance=covariance, bottom=self._bottom)

    def _rotation_prior(self):
        """This pair's rotation prior for ``motion.solve_velocity``: the gyro's rates, less the
        bias learned so far (``gyro_noise_std``) or with ``gyro_std``; None without a gyro."""
        if self._gyro is None:
            return None
        if self._bias is not None:
            return self._bias.prior(self._gyro)
        return self._gyro, self.settings.gyro_std

    def _uncertain(self, distance: float) -> bool:
        """Whether the last plane fit (``_distance``) is unsure of its ``distance``: its standard
        error over ``max_distance_std`` of it."""
        limit = self.settings.max_distance_std
        return limit > 0 and self._bottom.distance_std > limit * distance

    def _rescue_depth(self, distance: float | None) -> float | None:
        """The bottom's distance along the axis that scales ``_shift_twist``: the mean of the last
        frame's and this one's (``distance``, None where this frame gave none); either alone
        where the other is missing, the last one only if at most ``RESCUE_DISTANCE_FRAMES``
        old. Close to the bottom the right camera sees a third of the left image, and a bland
        patch there (a fish's fin in the seabed photographs, 0.25 m, turning) leaves this frame
        without a distance just when the points give no twist; after a distance jump there is
        no last one, and this frame's stands alone (docs/design.md § Out of sample)."""
        last = self._last_distance if self._distance_age <= RESCUE_DISTANCE_FRAMES else None
        known = [d for d in (last, distance) if d is not None and d > 0]
        return float(np.mean(known)) if known else None

    def _shift_twist(self, state: _Tracks, small_left: np.ndarray, mean_depth: float):
        """(twist, covariance) in the rectified frame from the whole left image's shift, or None:
        where the points give no twist (``shift_rescue``).

        The gyro's rotation R = exp([ω dt]×) is taken out of the last left image by the
        homography K Rᵀ K⁻¹ (a rotation moves every point whatever its depth; Hartley &
        Zisserman 2004, §8.4), the image moved on by the shift the last twist predicts, and what
        is left found by phase correlation (Kuglin & Hines 1975) against this image, where both
        see the bottom. Over a flat bottom a translation then moves the image by one shift,
        −f v dt / Z at the centre (eq. 13 at x = y = 0), Z the bottom's distance along the
        axis (``mean_depth``, ``_rescue_depth``: robust plane fits of the stereo points). The shift says nothing of w, which is the last twist's (its covariance says
        so: ``SHIFT_HEAVE_STD_M_S``). Believed only with the last twist to predict from, a
        clear peak (``SHIFT_MIN_RESPONSE``) and the shift within the slack LK's points are
        held to (``PREDICTION_SLACK_PX``)."""
        prior = self._rotation_prior()
        if prior is None or state.twist is None:
            return None
        rates, rate_std = prior
        f, cx, cy = self.f / 2, (self.cx - 0.5) / 2, (self.cy - 0.5) / 2  # half resolution
        K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
        rotation = cv2.Rodrigues(np.asarray(rates, float) * self.dt)[0]
        predicted = -f * self.dt * np.asarray(state.twist[:2], float) / mean_depth
        moved = np.array([[1, 0, predicted[0]], [0, 1, predicted[1]], [0, 0, 1.0]])
        H = moved @ K @ rotation.T @ np.linalg.inv(K)
        height, width = small_left.shape[:2]
        before = cv2.warpPerspective(np.float32(state.small), H, (width, height),
                                     flags=cv2.INTER_LINEAR)
        # only where both images see the bottom: a border filled in (reflected, blank) would
        # give phase correlation a second, false shift (close up 130 of 288 rows a frame)
        x0, y0 = int(np.ceil(max(predicted[0], 0))) + 2, int(np.ceil(max(predicted[1], 0))) + 2
        x1 = width + int(np.floor(min(predicted[0], 0))) - 2
        y1 = height + int(np.floor(min(predicted[1], 0))) - 2
        if x1 - x0 < width // 4 or y1 - y0 < height // 4:
            return None
        window = cv2.createHanningWindow((x1 - x0, y1 - y0), cv2.CV_32F)
        left_over, response = cv2.phaseCorrelate(before[y0:y1, x0:x1],
                                                 np.float32(small_left[y0:y1, x0:x1]), window)
        left_over = np.asarray(left_over, float)
        if not (response >= SHIFT_MIN_RESPONSE and np.isfinite(left_over).all()) or \
                np.linalg.norm(left_over) > PREDICTION_SLACK_PX + 0.5 * np.linalg.norm(predicted):
            return None
        shift = predicted + left_over
        twist = np.concatenate([-shift * mean_depth / (f * self.dt), [state.twist[2]], rates])
        speed_std = SHIFT_STD_PX * mean_depth / (f * self.dt)
        covariance = np.diag(np.r_[speed_std, speed_std, SHIFT_HEAVE_STD_M_S,
                                   np.full(3, rate_std)] ** 2)
        return twist, covariance

    def _stereo_visible(self, plane: np.ndarray):
        """(grid cell, mask of half-resolution points) for new points where the right camera
        sees the bottom by the disparity plane d = a x + b y + c (rectified px): x - d >= a
        margin. Close to the bottom the right camera sees a strip of the left image (0.2 m:
        disparity ~430 of 768 px), and points beside it have a depth only from the plane, which
        only a flat bottom gives; the cell shrinks with the strip so that as many points fit."""
        width, height = self.calibration.image_size
        a, b, c = plane
        gx, gy = np.meshgrid(np.linspace(0, width, 33), np.linspace(0, height, 25))
        share = float(np.mean(gx - (a * gx + b * gy + c) >= STEREO_MARGIN_PX))
        if share <= 0.05:
            return self._cell, None
        cell = max(8, int(np.sqrt(share * width * height / (1.5 * self.settings.max_features))))

        def where(half):
            full = tracking.to_full(half)
            return full[:, 0] - (a * full[:, 0] + b * full[:, 1] + c) >= STEREO_MARGIN_PX
        return cell, where

    def _follow(self, state: _Tracks, small_left: np.ndarray):
        """The last points in this (half-resolution) left image: (positions, ok, note).

        First from where the last twist predicts them; if too few survive the forward–backward
        check, from the images' shift (``shift_guess``) or no prediction, with two pyramid levels
        more (the vehicle may have just started or stopped turning); if still too few, from a
        similarity transform fitted to ORB matches between the two images (a jump too large for
        LK's pyramid)."""
        s = self.settings
        points = tracking.to_half(state.rect)
        enough = max(motion.MIN_POINTS, s.min_inliers, len(points) // 3)
        guess, shifted = self._predict(state), None
        if guess is None and s.shift_guess:
            guess = shifted = self._shift_guess(state.small, small_left, points)
        window, levels = s.klt_window, s.klt_levels
        if guess is not None and np.median(np.abs(guess - points).max(axis=1)) > FAST_MOTION_PX:
            # fast image motion (close to the bottom): the patch changes more between frames
            # (scale, blur), and a larger window and one more level hold on to it
            window, levels = s.klt_fast_window or window + 4, levels + 1
        half, ok = tracking.track_fb(state.small, small_left, points, guess, window, levels,
                                     s.fb_px)
        if guess is not None and s.shift_guess:
            # LK may leave the prediction for the camera's own vignetting, which at the coarse
            # pyramid levels of a soft bottom outweighs the texture: a point far from where the
            # twist put it is not the point (half-resolution px: the prediction misses a change
            # of motion by less than half of the motion, plus a few px)
            moved = np.linalg.norm(guess - points, axis=1)
            ok &= np.linalg.norm(half - guess, axis=1) <= PREDICTION_SLACK_PX + 0.5 * moved
        if ok.sum() >= enough:
            return half, ok, ""
        tried = [(int(ok.sum()), half, ok)]
        # then from the images' shift (``shift_guess``), else from no motion: on a soft bottom
        # a search from no motion can settle on the camera's own vignetting and report a
        # standstill that more points agree on than on the true motion
        if shifted is None and s.shift_guess:  # once a frame: the images do not change
            shifted = self._shift_guess(state.small, small_left, points)
        half, ok = tracking.track_fb(state.small, small_left, points, shifted, s.klt_window,
                                     s.klt_levels + 2, s.fb_px)
        tried.append((int(ok.sum()), half, ok))
        if ok.sum() < enough:
            guess = tracking.similarity_guess(state.small, small_left, points, self._orb)
            if guess is not None:
                half, ok = tracking.track_fb(state.small, small_left, points, guess,
                                             s.klt_window, 1, s.fb_px)
                tried.append((int(ok.sum()), half, ok))
        count, half, ok = max(tried, key=lambda t: t[0])
        return half, ok, "" if count >= enough else f"tracking lost: {count} of {len(points)} " \
                                                     f"points followed"

    def _shift_guess(self, before: np.ndarray, after: np.ndarray, points: np.ndarray):
        """The points moved by the whole image's shift between two half-resolution left images
        (phase correlation, Kuglin & Hines 1975; ``_image_row_offset``): the guess when no twist
        predicts the motion (first frames, after a loss). Over a repeating floor (tiles, a pool's
        grid) LK from no guess locks onto the pattern one period off, and its twist then predicts
        the next frames just as wrong; the image's shift as a whole is not fooled so."""
        shift, response = cv2.phaseCorrelate(np.float32(before), np.float32(after),
                                             self._hanning_half)
        if not (response > 0.05 and np.isfinite(shift).all()):
            return None
        return (points + np.float32(shift)).astype(np.float32)

    def _predict(self, state: _Tracks):
        """Half-resolution positions the last twist moves the points to (eq. 13), or None."""
        if state.twist is None:
            return None
        depth = self.baseline * self.f / state.disparity
        x, y = (state.rect[:, 0] - self.cx) / self.f, (state.rect[:, 1] - self.cy) / self.f
        motion_ = (motion.interaction_matrix(x, y, depth) @ state.twist).reshape(-1, 2) * self.dt
        rect = state.rect + motion_ * self.f
        if not np.isfinite(rect).all():
            return None
        return tracking.to_half(rect)

    def _stereo_klt(self, left, right, small_left, small_right, rect, guess, row_guess=0.0):
        """(disparity, row offset): the disparity (rectified px, NaN where not found) of each left
        point, LK from the guessed disparity into the right image, kept if on the same rectified
        row (give or take the common row offset, ``_row_offset``) within the range. Points
        without a guess, and all points when LK found too few, are searched by template matching
        along the row (§2.3.3) on the rectified images, as the descriptor front end."""
        s = self.settings
        n = len(rect)
        disparity = np.full(n, np.nan)
        if n == 0:
            return disparity, row_guess
        lo, hi = self.disparity_range if self.disparity_range else (1.0, float(rect[:, 0].max()))
        has = np.isfinite(guess)
        row_offset = None
        if has.any():
            index = np.flatnonzero(has)
            d0 = np.clip(guess[has], lo, hi)
            right_guess = np.column_stack([rect[has, 0] - d0, rect[has, 1] + row_guess])
            half, ok = tracking.lk(small_left, small_right, tracking.to_half(rect[has]),
                                   tracking.to_half(right_guess), s.klt_stereo_window,
                                   s.klt_stereo_levels)
            right_rect = tracking.to_full(half[ok])
            d = rect[index[ok], 0] - right_rect[:, 0]
            dy = right_rect[:, 1] - rect[index[ok], 1]
            # the match check LK lacks (§2.3.3's correlation coefficient): on noise, blur or a
            # blank frame LK converges somewhere all the same, near the guessed disparity; the
            # row refinement makes that check itself, on the row
            alike = np.ones(len(d), bool) if s.refine_stereo else tracking.patch_ncc(
                small_left, small_right, tracking.to_half(rect[index[ok]]), half[ok],
                s.klt_stereo_window) >= s.min_ncc
            candidate = alike & (d >= lo) & (d <= hi)
            row_offset = self._row_offset(dy[candidate])
            # refined along the row, LK's own row need only be near it (on a soft bottom its y
            # is off by most of a pixel)
            tolerance = REFINE_ROW_PX if s.refine_stereo else s.epipolar_px
            same_row = np.abs(dy - (row_offset or 0.0)) <= tolerance
            disparity[index[ok]] = np.where(same_row & candidate, d, np.nan)
            if s.refine_stereo:
                which = np.flatnonzero(np.isfinite(disparity))
                disparity[which] = self._refine_rows(left, right, rect[which], disparity[which],
                                                     row_offset or 0.0)
            if s.refine_stereo and s.rescue_stereo:
                # where LK lost its way (weak texture, the patch at the right image's edge), the
                # row search about the guess itself: the guess (the last disparity, the plane's)
                # is within a few px of the match over a bottom that moved little in depth
                lost = np.flatnonzero(has & ~np.isfinite(disparity))
                disparity[lost] = self._refine_rows(left, right, rect[lost],
                                                    np.clip(guess[lost], lo, hi),
                                                    row_offset or 0.0, GUESS_SEARCH_PX,
                                                    GUESS_DISTINCT)
        # Enough for the plane and the solve: searching the rows as well would not find more
        # where the bottom is too close for the right camera to see most of the left image.
        if has.all() and np.isfinite(disparity).sum() >= min(2 * MIN_PLANE_POINTS, n):
            return disparity, row_offset or 0.0
        # No usable prior (first frame, after a loss, a jump in distance): search the rows.
        missing = ~np.isfinite(disparity)
        rect_left, rect_right = self.rectifier.rectify(left, right)
        gray_left, gray_right = self.enhance(rect_left), self.enhance(rect_right)
        if row_offset is None and s.max_row_offset_px > 0:
            row_offset = self._image_row_offset(gray_left, gray_right)
        if row_offset:  # the right image moved back onto the left one's rows
            gray_right = cv2.warpAffine(gray_right, np.float64([[1, 0, 0], [0, 1, -row_offset]]),
                                        gray_right.shape[::-1], flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_REPLICATE)
        found = stereo.match(gray_left, gray_right, rect[missing], s.match_method,
                             self._near_last(guess), window=s.window)
        disparity[missing] = np.where(found.valid, found.disparity, np.nan)
        return disparity, row_offset or 0.0

    def _near_last(self, guess: np.ndarray):
        """The row search's disparity range: about the last bottom (its points' disparities
        2nd-98th percentile, +-30 % in depth), within the configured range; the configured range
        (None: the whole row) when there is no last bottom. ``PAPER``'s adaptive range, for the
        tracking front end, so that a range from the calibration alone costs a whole-row search
        only on the first frame and after a loss."""
        known = guess[np.isfinite(guess) & (guess > 0)]
        if len(known) < MIN_PLANE_POINTS:
            return self.disparity_range
        low, high = np.percentile(known, [2, 98])
        lo, hi = stereo.disparity_range(self.f, self.baseline, (self.f * self.baseline / high / 1.3,
                                        self.f * self.baseline / low * 1.3), margin=0)
        if self.disparity_range:
            lo, hi = max(lo, self.disparity_range[0]), min(hi, self.disparity_range[1])
        return (lo, hi) if hi - lo >= 4 else self.disparity_range

    def _refine_rows(self, left, right, rect, disparity, row_offset, radius=REFINE_PX,
                     distinct=0.0):
        """Disparities ``disparity`` of points ``rect`` (rectified px) refined by the row
        template search of §2.3.3 about each, within ``REFINE_PX``, on the row moved by the
        common offset (``tracking.row_search``, on the raw images through the rectification maps:
        only the patches are rectified); NaN where it finds no match.

        LK solves for both image coordinates at half resolution; on a soft, blurry bottom its y
        is off by most of a pixel and, through the aperture problem, so is its x (development
        split, 0.2 m over EUVP photographs: disparity error 1.1 px robust sigma, 0.13-0.28 px
        searched along the row); the plane's depths and the twist inherit that. Over a sharp
        bottom the refinement changes little (the survey window of tests/test_pipeline.py:
        distance error median 9 -> 5 um)."""
        if self._float_maps is None:
            self._float_maps = tuple(tracking.float_maps(m) for m in self.rectifier.maps)
        found, ok = tracking.row_search(left, right, rect, disparity, row_offset, radius,
                                        REFINE_WINDOW, self._float_maps, distinct)
        return np.where(ok, found, np.nan)

    def _row_offset(self, dy: np.ndarray) -> float | None:
        """The common row offset y_right - y_left (rectified px) of stereo candidates, or None
        (too few, or larger than ``max_row_offset_px``; 0 when no offset is allowed).

        With the right camera fired δ s after the left (no hardware trigger), it images the
        bottom from where the vehicle is δ later: a surge v moves the whole right image by
        f v δ / Z along the rows (0.2 m/s, 10 ms, 0.45 m: ~3 px), which the epipolar test of
        §2.3.3 rejects although the disparity is unchanged (the camera moves along y, the
        baseline lies along x). The median of the candidates' offsets is that shift, and the
        epipolar test then applies about it (what this assumes: docs/design.md, § Methods)."""
        if self.settings.max_row_offset_px <= 0:
            return 0.0
        if len(dy) < MIN_PLANE_POINTS:
            return None
        offset = float(np.median(dy))
        return offset if abs(offset) <= self.settings.max_row_offset_px else None

    def _image_row_offset(self, left_rect, right_rect) -> float | None:
        """The right image's row offset against the left (rectified px) from phase correlation
        of the rectified pair (C. D. Kuglin & D. C. Hines, "The phase correlation image alignment
        method", IEEE Conf. Cybernetics and Society, 1975; ``cv2.phaseCorrelate``, ~5 ms): the
        whole-image shift (disparity along x, the offset along y) when no stereo match gives it
        (first frame, after a loss), or None if larger than allowed. Its sub-pixel peak is off by
        up to a quarter pixel (at half-pixel shifts), which the row search's template tolerates;
        the next frame's LK matches measure the offset again. At half resolution the error was
        twice that, in full-resolution px."""
        (_, offset), _ = cv2.phaseCorrelate(np.float32(left_rect), np.float32(right_rect),
                                            self._hanning)
        return offset if abs(offset) <= self.settings.max_row_offset_px else None

    @staticmethod
    def _flat(plane: np.ndarray, rect: np.ndarray, disparity: np.ndarray) -> bool:
        """Whether the matched points lie on their disparity plane (robust scale of the
        residuals <= ``PLANE_FLAT_PX`` or ``PLANE_FLAT_SHARE`` of the disparity): a flat bottom,
        whose plane can stand in for stereo."""
        residual = np.column_stack([rect, np.ones(len(rect))]) @ plane - disparity
        limit = max(PLANE_FLAT_PX, PLANE_FLAT_SHARE * float(np.median(disparity)))
        return 1.4826 * float(np.median(np.abs(residual))) <= limit

    def _plane(self, rect: np.ndarray, disparity: np.ndarray):
        """(a, b, c) with disparity ≈ a x + b y + c (rectified px): exact for a flat bottom, where
        1/Z is affine in the image coordinates; the guess for new points' disparities."""
        if len(rect) < MIN_PLANE_POINTS:
            return None
        A = np.column_stack([rect, np.ones(len(rect))])
        keep = np.ones(len(rect), bool)
        for _ in range(2):  # fit, drop the far-off points (3 MAD), refit
            coefficients = np.linalg.lstsq(A[keep], disparity[keep], rcond=None)[0]
            residual = np.abs(A @ coefficients - disparity)
            keep = residual <= 3 * 1.4826 * np.median(residual[keep]) + 0.5
            if keep.sum() < MIN_PLANE_POINTS:
                return None
        return coefficients if np.isfinite(coefficients).all() else None
