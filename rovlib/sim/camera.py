"""A downward stereo rig on the vehicle: what each distorted camera sees of the seabed, with truth.

Frames (docs/design.md, § Frames). World = NED (x north, y east, z down). Body = SNAME/Fossen
(x forward, y starboard, z down); the vehicle pose eta = (x, y, z, phi, theta, psi) gives
R_nb = R_zyx(phi, theta, psi) (Fossen 2011, eq. 2.18; ``rovlib.core.kinematics``) and the body origin's
position. Camera = OpenCV (x right, y down, z along the optical axis). The mount
(``rovlib.calibration.rig.Mount``) gives R_bc = ``rovlib.calibration.geometry.mount_rotation(tilt)`` (at zero tilt camera
x = body y, camera y = -body x, camera z = body z; a positive tilt pitches the optical axis forward)
and r_bc, the left camera's optical centre in the body frame (the lever arm). The right camera
follows from the calibration, x_r = R x_l + T: R_b,right = R_bc R^T, r_b,right = r_bc - R_bc R^T T.
World pose of a camera: R_wc = R_nb R_bc, p_wc = p_nb + R_nb r_bc.

Camera twist. For a body twist nu = (u, v, w, p, q, r) = (v_b, w_b), the camera's velocity in its own
frame is v_c = R_bc^T (v_b + w_b x r_bc), w_c = R_bc^T w_b (rigid-body transport; it does not depend
on eta, because nu is already body-fixed). This is the twist of the paper's eqs. (10)-(13) (camera
velocity, with the errata of docs/design.md, § Errata) that the vision pipeline estimates.

Geometry of rendering. Each pixel centre (u, v) of the distorted image is traced back through the
Brown-Conrady lens (``cv2.undistortPoints``, as ``rovlib.sim.chessboard`` does; cached per camera) to
the ray p(t) = p_wc + t R_wc (x, y, 1), so t is the depth Z along the optical axis. Over a flat bottom
the ray meets z = D at t = (D - p_z) / d_z, and the map from (x, y) to texture coordinates is one
homography (``cv2.perspectiveTransform``). Over relief or obstacles, rays on a coarse grid (every
8 px) are intersected first. A ray whose segment through the slab the bottom lies in can reach no
obstacle, over a relief whose slope times the ray's obliquity k is at most 0.5, meets the bottom
once: fixed-point steps t <- (D(p_x(t), p_y(t)) - p_z) / d_z from the base plane contract by k to
1e-7 m. The other rays are intersected robustly (linear search through the slab in steps about
12 mm deep, then regula falsi with the Illinois rule, after Policarpo et al. 2005, each ray until
a step moves its estimate less than 0.1 um), each obstacle evaluated only on the rays that can
reach it. The coarse t and texture coordinates are interpolated to every pixel (bilinear:
micrometres and 0.005 texel on the smooth relief); inside each obstacle's pixel rectangle (around
the coarse hits on its support) and in the half-block strips along the image border (beyond the
outermost coarse samples) t is refined by two fixed-point steps and the coordinates computed per pixel; the steps
converge where the bottom's slope times the ray's obliquity is below 1
(everywhere but the walls and silhouettes of obstacles, where about 1 % of the pixels in view of
one may see the other side of the edge; ``tests/test_sim_render.py`` checks the depth against a
brute-force ray march). The albedo is sampled with ``cv2.remap`` (bilinear, one
sample per pixel, wrapping with the texture's period) from the level of a texture pyramid whose texels
are at least 1/1.5 of the pixel footprint on the optical axis: level 0 (0.5 mm) up to 0.65 m, so the
whole 0.2-0.6 m working range sees the full-resolution texture.

Image formation (grey, after Jaffe 1990 / McGlamery 1980 as simplified by Akkaynak & Treibitz 2018):

    I = g [ rho E exp(-c r) + B_inf (1 - exp(-c r)) ] (*) G_sigma + n,   n ~ N(0, sigma_n^2)

with rho the albedo, r the range from the camera along the ray, c the beam attenuation, B_inf the
veiling light of an infinitely long line of sight, and the irradiance of the bottom

    E = E_ambient + sum_lamps P cos^m(beta) cos(i) exp(-c d) / d^2,

beta the angle off the lamp's beam axis, i the angle of incidence on the bottom, d the lamp-to-bottom
distance (P is the irradiance 1 m down the beam axis, in units of full scale). With
``Optics.vignetting`` n > 0 the bracket is multiplied by cos^n of the pixel's angle off the optical
axis (n = 4: the natural cos^4 fall-off of a lens; Ray, *Applied Photographic Optics*, 2002). G_sigma is a Gaussian
for defocus and forward scattering, sigma = hypot(blur_px, forward_scatter_px_per_m x mean range), and
n additive sensor noise in 8-bit digital numbers. The smooth factors E exp(-c r) and
B_inf (1 - exp(-c r)) are computed on the 8-px grid and interpolated, which is exact to a fraction
of a percent except across the walls of obstacles. Gain g is fixed, or set per frame so that the left
image's mean is ``target_level`` of full scale (auto exposure, shared by both cameras as on a
synchronised rig). The backscatter term ignores the lamps' geometry (its B_inf stands for the veil
they produce at this standoff), and noise is signal-independent: both are stated simplifications.

Timing within a frame (``StereoCamera(exposure_s=..., trigger_skew_s=...)``, both 0 by default;
``rovlib.sim.conditions`` sets them). Poses within a frame are the frame's pose carried by the body
twist held constant (``rovlib.core.kinematics.advance``). A late right trigger renders the right view,
lamps included, at the pose that much later. An exposure of T s centres on the frame's instant: the
albedo image is averaged over sub-exposure instants, each pixel shifted back along the image motion
d(tau) of the bottom point it sees (coarse-grid points projected through the lens at +-T/2, linear
in tau on each half), so the blur follows the true motion (longer where the bottom is near, along
circles in a turn), not a fixed kernel (``StereoCamera._motion_blur``; tested against the mean of
sub-exposure renders).

Laser scalers (optional, ``rovlib.calibration.rig.Lasers``). Two laser pointers parallel to the left optical axis start at the
left optical centre +-separation/2 along the left camera's x axis (the usual two-dot scaler of
inspection ROVs, the paper's "SLAM lasers" rig). Each beam is ray-cast to the bottom like the optical
axis; its spot is a Gaussian of 1/e^2 radius ``spot_radius_m`` (sigma = radius / 2) on the bottom's
tangent plane at the hit point, seen through each lens model (distortion included) on a small patch
of pixels around its projection, with radiance power exp(-c (l + r)) (l the beam's path in water, r
the range to the camera; a collimated beam does not spread, so there is no inverse square). It is
added to the linear image after auto exposure (the spot covers < 0.1 % of the frame; a real auto
exposure would dim the frame by a fraction of a percent) and before blur and noise, so it is blurred
like the rest and saturates near 255. Not modelled: the beams' glow in the water, occlusion of a spot
from the right camera by relief, speckle.

References: T. I. Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control, Wiley 2011;
J. S. Jaffe, "Computer modeling and the design of optimal underwater imaging systems", IEEE J. Oceanic
Eng. 15(2), 1990; B. L. McGlamery, "A computer model for underwater camera systems", Proc. SPIE 208,
1980; D. Akkaynak & T. Treibitz, "A revised underwater image formation model", CVPR 2018;
F. Chaumette & S. Hutchinson, "Visual servo control I", IEEE RAM 13(4), 2006 (camera twist).

The optics and their presets are ``rovlib.sim.optics``; the rays and where they meet the bottom,
``rovlib.sim.raycast``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from rovlib.core import config
from rovlib.calibration.rectification import StereoCalibration, require_pinhole
from rovlib.core.errors import (RovlibError, finite_vector, require_non_negative,
                           require_positive)
from rovlib.core.kinematics import advance, rotation_matrix, skew
from rovlib.calibration.rig import Lasers, Mount
from rovlib.sim.scene import TEXTURE_MARGIN, Seabed
from rovlib.sim.optics import POOL, Optics
from rovlib.sim.raycast import (BLOCK, MAX_RANGE_M, _MIN_DZ, _border_strips, _coarse_points,
                                 _fill_nan, _intersect_coarse, _intersect_exact, _Lens,
                                 _obstacle_crops, _plane, _refine_crops, _up_normal,
                                 _up_normal_fast)

MAX_TEXELS_PER_PIXEL = 1.5  # beyond this, sample a coarser level of the texture pyramid
MAX_BLUR_SAMPLES = 64  # motion blur: sub-exposure samples per image, at most (about 1 per pixel)


@dataclass(frozen=True)
class CameraTwist:
    """A camera's own velocity in its own frame (OpenCV axes): v (m/s) and omega (rad/s)."""

    v: np.ndarray
    omega: np.ndarray

    @property
    def vector(self) -> np.ndarray:
        return np.concatenate([self.v, self.omega])


@dataclass(frozen=True, eq=False)
class RenderTruth:
    """Ground truth of one rendered stereo frame.

    Rotations are world <- camera, positions the optical centres in the world (NED, metres).
    ``depth`` is Z along the left optical axis for each pixel of the distorted left image (float32,
    metres; NaN where the pixel sees open water). ``distance_m`` is the distance from the left
    optical centre to the bottom along its optical axis. With lasers: ``laser_points`` (2 x 3, world)
    where the beams (``Lasers.origins`` order) meet the bottom, NaN rows for a beam that misses;
    ``laser_left_px`` and ``laser_right_px`` (2 x 2) their projections into the distorted images,
    NaN where a spot is out of view. None without lasers. ``exposure_s`` and ``trigger_skew_s``
    are the rig's (``StereoCamera``); with a skew, the right pose is the one at the later instant.
    """

    eta: np.ndarray
    left_rotation: np.ndarray
    left_position: np.ndarray
    right_rotation: np.ndarray
    right_position: np.ndarray
    depth: np.ndarray
    distance_m: float
    gain: float
    blur_px: tuple[float, float]
    laser_points: np.ndarray | None = None
    laser_left_px: np.ndarray | None = None
    laser_right_px: np.ndarray | None = None
    exposure_s: float = 0.0
    trigger_skew_s: float = 0.0


def camera_twist(nu, mount: Mount = Mount()) -> CameraTwist:
    """The left camera's twist in its own frame from the body twist nu = (u, v, w, p, q, r).

    v_c = R_bc^T (v_b + w_b x r_bc), w_c = R_bc^T w_b. Independent of eta (nu is body-fixed).
    """
    nu = finite_vector("nu", nu, 6)
    R_bc = mount.rotation
    omega_b = nu[3:]
    return CameraTwist(v=R_bc.T @ (nu[:3] + np.cross(omega_b, mount.position)),
                       omega=R_bc.T @ omega_b)


def simulated_calibration(baseline: float = config.STEREO_BASELINE_M,
                          image_size: tuple[int, int] = (config.IMAGE_WIDTH_PX,
                                                         config.IMAGE_HEIGHT_PX),
                          focal_px: float | None = None, distortion: float = 1.0,
                          misalignment: float = 1.0) -> StereoCalibration:
    """A consistent, rectified calibration of a simulated rig like the paper's.

    f = ``config.FOCAL_LENGTH_M / config.PIXEL_SIZE_M`` (864 px) unless given; mild barrel
    distortion (k1 about -0.12: 3.5 % at the corners) scaled by ``distortion``; small differences
    between the cameras (principal points a few px off centre, focal lengths 0.1-0.4 % apart, a
    0.5 degree relative rotation, T off the x axis by 1-1.5 % of the baseline) scaled by
    ``misalignment``. Rectification as ``rovlib.calibration.rectification`` does it (Bouguet, zero disparity at
    infinity, alpha 0). Use ``distortion=0, misalignment=0`` for an ideal rig. ``rms`` is 0.
    """
    baseline = require_positive("baseline", baseline)
    width, height = _image_size(image_size)
    f = config.FOCAL_LENGTH_M / config.PIXEL_SIZE_M if focal_px is None \
        else require_positive("focal_px", focal_px)
    k = require_non_negative("distortion", distortion)
    m = require_non_negative("misalignment", misalignment)
    cx, cy = (width - 1) / 2, (height - 1) / 2
    K1 = np.array([[f, 0, cx + 3.0 * m], [0, f * (1 - 0.001 * m), cy - 2.0 * m], [0, 0, 1]])
    K2 = np.array([[f * (1 + 0.004 * m), 0, cx - 2.5 * m],
                   [0, f * (1 + 0.003 * m), cy + 3.0 * m], [0, 0, 1]])
    D1 = k * np.array([[-0.12, 0.06, 0.0005, -0.0003, 0.0]])
    D2 = k * np.array([[-0.11, 0.05, -0.0004, 0.0003, 0.0]])
    R = cv2.Rodrigues(np.radians([0.3, -0.4, 0.2]) * m)[0]
    T = np.array([[-baseline], [0.010 * baseline * m], [0.015 * baseline * m]])
    E = skew(T.ravel()) @ R
    F = np.linalg.inv(K2).T @ E @ np.linalg.inv(K1)
    F = F / F[2, 2]
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K1, D1, K2, D2, (width, height), R, T,
                                                flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    return StereoCalibration((width, height), K1, D1, K2, D2, R, T, E, F, R1, R2, P1, P2, Q, 0.0)


@dataclass
class _View:
    """What one camera saw: linear image (before blur, gain and noise), depth, mean range."""

    linear: np.ndarray
    depth: np.ndarray | None
    mean_range: float


class StereoCamera:
    """The simulated stereo rig on the vehicle, rendering ``seabed`` through ``optics``.

    ``render(eta)`` returns (left, right, truth): uint8 grey images of the calibration's size as
    the distorted cameras see them, and a ``RenderTruth``. Noise comes from ``seed`` (or the
    Generator passed to ``render``): two rigs built alike render alike.

    Timing within a frame (both 0 by default: an instantaneous, synchronised pair).
    ``exposure_s``: the shutter stays open that long, centred on the frame's instant, and the
    image is the mean over the exposure (motion blur; ``_motion_blur``). ``trigger_skew_s``: the
    right camera fires that much later than the left (``RenderTruth.right_*`` are its pose then).
    Either needs the body twist ``nu`` in ``render``: poses within the frame are η carried by ν
    held constant (``rovlib.core.kinematics.advance``).

    ``calibration`` is the rig's true geometry, the one rendered through. ``reported_calibration``
    is the one its user is given (the file beside a recording, the closed loop's); by default the
    same object. A simulated calibration error renders with the truth and reports another file.
    """

    def __init__(self, calibration: StereoCalibration, seabed: Seabed, mount: Mount = Mount(),
                 optics: Optics = POOL, seed: int | np.random.Generator = 0,
                 lasers: Lasers | None = None, exposure_s: float = 0.0,
                 trigger_skew_s: float = 0.0,
                 reported_calibration: StereoCalibration | None = None):
        _check_calibration(calibration)
        if reported_calibration is not None:
            _check_calibration(reported_calibration)
            if tuple(reported_calibration.image_size) != tuple(calibration.image_size):
                raise RovlibError("the reported calibration must be of the same image size as "
                                  "the true one")
        self.exposure_s = require_non_negative("exposure_s", exposure_s)
        self.trigger_skew_s = require_non_negative("trigger_skew_s", trigger_skew_s)
        if self.exposure_s > 1.0 or self.trigger_skew_s > 1.0:
            raise RovlibError("exposure_s and trigger_skew_s are fractions of a frame: at most 1 s")
        self.reported_calibration = calibration if reported_calibration is None \
            else reported_calibration
        if not isinstance(seabed, Seabed):
            raise RovlibError(f"seabed must be a Seabed, got {type(seabed).__name__}")
        if not isinstance(mount, Mount):
            raise RovlibError(f"mount must be a Mount, got {type(mount).__name__}")
        if not isinstance(optics, Optics):
            raise RovlibError(f"optics must be an Optics, got {type(optics).__name__}")
        if lasers is not None and not isinstance(lasers, Lasers):
            raise RovlibError(f"lasers must be a Lasers or None, got {type(lasers).__name__}")
        self.lasers = lasers
        self.calibration = calibration
        self.seabed = seabed
        self.mount = mount
        self.optics = optics
        if not isinstance(seed, np.random.Generator):
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise RovlibError(f"seed must be a non-negative whole number or a numpy "
                                  f"Generator, got {seed!r}")
            seed = np.random.default_rng(seed)
        self.rng = seed
        c = calibration
        size = tuple(int(v) for v in c.image_size)
        self._lenses = (_Lens(np.asarray(c.K1, float), np.asarray(c.D1, float), size),
                        _Lens(np.asarray(c.K2, float), np.asarray(c.D2, float), size))
        R, T = np.asarray(c.R, float), np.asarray(c.T, float).reshape(3)
        R_bl = mount.rotation
        self._body_poses = ((R_bl, mount.position),
                            (R_bl @ R.T, mount.position - R_bl @ (R.T @ T)))
        self._noise = np.empty((size[1], size[0]), np.float32)

    @property
    def image_size(self) -> tuple[int, int]:
        return tuple(int(v) for v in self.calibration.image_size)

    def poses(self, eta) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """((R_wl, p_wl), (R_wr, p_wr)): world <- camera rotation and optical centre of each."""
        eta = finite_vector("eta", eta, 6)
        R_nb = rotation_matrix(*eta[3:])
        return tuple((R_nb @ R_bc, eta[:3] + R_nb @ r_bc) for R_bc, r_bc in self._body_poses)

    def optical_centres(self, eta) -> tuple[np.ndarray, np.ndarray]:
        """(p_wl, p_wr): the optical centres of ``poses`` alone, without the rotations (the loop's
        bottom check, every physics step). ``R @ r`` as ``R.dot(r)``: the same BLAS product."""
        eta = finite_vector("eta", eta, 6)
        R_nb = rotation_matrix(*eta[3:])
        return tuple(eta[:3] + R_nb.dot(r_bc) for _, r_bc in self._body_poses)

    def twist(self, nu) -> CameraTwist:
        """The left camera's twist (``camera_twist`` with this rig's mount)."""
        return camera_twist(nu, self.mount)

    @property
    def timed(self) -> bool:
        """Whether rendering needs the body twist (an exposure time or a trigger skew)."""
        return self.exposure_s > 0 or self.trigger_skew_s > 0

    def render(self, eta, rng: np.random.Generator | None = None, timings: dict | None = None,
               nu=None):
        """Render the stereo pair at vehicle pose eta = (x, y, z, phi, theta, psi).

        Returns (left, right, truth). Pixels whose rays miss the bottom (horizon in view) show
        open water (B_inf) and have NaN depth. RovlibError if a camera is above the surface or
        inside the bottom, or if the left optical axis does not meet the bottom. Noise comes from
        ``rng`` if given, else the rig's own Generator. Stage times (s) are added to ``timings``.
        ``nu``, the body twist at eta, is needed (and only used) with an exposure time or a
        trigger skew (class docstring).
        """
        clock = _Clock(timings)
        eta = finite_vector("eta", eta, 6)
        rng = self.rng if rng is None else rng
        if not isinstance(rng, np.random.Generator):
            raise RovlibError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        eta_right = eta
        if self.timed:
            if nu is None:
                raise RovlibError("this rig has an exposure time or a trigger skew: render needs "
                                  "the body twist nu = (u, v, w, p, q, r) too")
            nu = finite_vector("nu", nu, 6)
            if self.trigger_skew_s > 0:
                eta_right = advance(eta, nu, self.trigger_skew_s)
        (R_wl, p_wl), (R_wr, p_wr) = self.poses(eta)
        if eta_right is not eta:
            R_wr, p_wr = self.poses(eta_right)[1]
        for side, position in (("left", p_wl), ("right", p_wr)):
            self._check_position(side, position, eta)
        distance = self._axis_distance(R_wl, p_wl, eta)
        clock.lap("truth")
        level = self._texture_level(distance)
        motion = (nu, self.exposure_s) if self.exposure_s > 0 else None
        views = [self._view("left", self._lenses[0], R_wl, p_wl, eta, clock, True, level,
                            motion and (0, eta, *motion)),
                 self._view("right", self._lenses[1], R_wr, p_wr, eta_right, clock, False, level,
                            motion and (1, eta_right, *motion))]
        optics = self.optics
        gain = optics.gain
        if optics.auto_exposure:
            mean_level = cv2.mean(views[0].linear)[0]
            gain = optics.target_level / mean_level if mean_level > 1e-6 else 1.0
        laser_truth = {}
        if self.lasers is not None:
            clock.lap("blur")  # the exposure, as without lasers
            laser_truth = self._draw_lasers(views, R_wl, p_wl, R_wr, p_wr)
            clock.lap("lasers")
        images, sigmas = [], []
        for view in views:
            sigma = math.hypot(optics.blur_px, optics.forward_scatter_px_per_m * view.mean_range)
            image = view.linear
            if sigma > 0.05:
                image = cv2.GaussianBlur(image, (0, 0), sigma)
            clock.lap("blur")
            if optics.noise_dn > 0:
                # OpenCV's generator is 4x faster than numpy's; reseeding its per-thread state
                # from our Generator keeps every render reproducible.
                cv2.setRNGSeed(int(rng.integers(2**31 - 1)))
                cv2.randn(self._noise, 0.0, float(optics.noise_dn))
                out = cv2.addWeighted(image, 255.0 * gain, self._noise, 1.0, 0.0, dtype=cv2.CV_8U)
            else:
                out = cv2.convertScaleAbs(image, alpha=255.0 * gain)
            clock.lap("noise")
            images.append(out)
            sigmas.append(sigma)
        truth = RenderTruth(eta=eta, left_rotation=R_wl, left_position=p_wl, right_rotation=R_wr,
                            right_position=p_wr, depth=views[0].depth, distance_m=distance,
                            gain=float(gain), blur_px=(sigmas[0], sigmas[1]),
                            exposure_s=self.exposure_s, trigger_skew_s=self.trigger_skew_s,
                            **laser_truth)
        return images[0], images[1], truth

    def _draw_lasers(self, views, R_wl, p_wl, R_wr, p_wr) -> dict:
        """Add both laser spots to both views' linear images; their truth (RenderTruth fields)."""
        lasers = self.lasers
        direction = R_wl[:, 2].reshape(3, 1)
        points, lengths = np.full((2, 3), np.nan), np.full(2, np.nan)
        for i, offset in enumerate(lasers.origins):
            origin = p_wl + R_wl @ offset
            t = _intersect_exact(self.seabed, origin, direction)[0]
            if np.isfinite(t):
                points[i], lengths[i] = origin + t * direction[:, 0], t
        c = self.calibration
        pixels = []
        for view, lens, K, D, (R_wc, p_wc) in zip(views, self._lenses, (c.K1, c.K2), (c.D1, c.D2),
                                                  ((R_wl, p_wl), (R_wr, p_wr))):
            pixels.append(np.array([self._draw_spot(view.linear, lens, K, D, R_wc, p_wc, point,
                                                    length)
                                    for point, length in zip(points, lengths)]))
        return {"laser_points": points, "laser_left_px": pixels[0], "laser_right_px": pixels[1]}

    def _draw_spot(self, linear, lens: _Lens, K, D, R_wc, p_wc, point, beam_length) -> np.ndarray:
        """Add one spot to ``linear`` on a small patch; its distorted pixel (NaN out of view)."""
        nowhere = np.full(2, np.nan)
        if not np.all(np.isfinite(point)):
            return nowhere
        P = R_wc.T @ (point - p_wc)
        if P[2] <= _MIN_DZ:
            return nowhere
        K, D = np.asarray(K, float), np.asarray(D, float)
        pixel = cv2.projectPoints(P.reshape(1, 1, 3), np.zeros(3), np.zeros(3), K, D)[0].ravel()
        height, width = linear.shape
        sigma = 0.5 * self.lasers.spot_radius_m
        # 4 sigma of the spot, at the depth of its nearest point, bounds its image (plus blur).
        half = min(200, math.ceil(4 * sigma * K[0, 0] / max(P[2] - 4 * sigma, 1e-3)) + 2)
        u0, v0 = int(round(pixel[0])), int(round(pixel[1]))
        rows = slice(max(0, v0 - half), min(height, v0 + half + 1))
        cols = slice(max(0, u0 - half), min(width, u0 + half + 1))
        if rows.start < rows.stop and cols.start < cols.stop:
            x, y = lens.x[rows, cols].astype(np.float64), lens.y[rows, cols].astype(np.float64)
            rays = R_wc[:, 0, None, None] * x + R_wc[:, 1, None, None] * y \
                + R_wc[:, 2, None, None]
            # Each pixel sees the bottom's tangent plane at the spot (exact on a flat bottom).
            normal = _up_normal(self.seabed, point.reshape(3, 1)).ravel()
            denominator = np.einsum("i,ihw->hw", normal, rays)
            t = np.where(denominator < -_MIN_DZ,
                         float(normal @ (point - p_wc)) / np.minimum(denominator, -_MIN_DZ), -1.0)
            seen = rays * t - (point - p_wc).reshape(3, 1, 1)
            radius2 = np.einsum("ihw,ihw->hw", seen, seen)
            path = beam_length + float(np.linalg.norm(point - p_wc))
            peak = self.lasers.power * math.exp(-self.optics.attenuation_per_m * path)
            spot = np.where(t > 0, peak * np.exp(-radius2 / (2 * sigma**2)), 0.0)
            linear[rows, cols] += spot.astype(np.float32)
        inside = -0.5 <= pixel[0] <= width - 0.5 and -0.5 <= pixel[1] <= height - 0.5
        return pixel if inside else nowhere

    def _texture_level(self, distance: float) -> int:
        """Pyramid level whose texels are at least 1/MAX_TEXELS_PER_PIXEL of a pixel on the axis.

        One bilinear sample per pixel is fine while a pixel covers at most 1.5 texels (up to
        0.65 m with the default 0.5 mm texels); farther away a coarser level avoids aliasing.
        Both cameras use the left camera's level, so the pair stays consistent.
        """
        texture = self.seabed.texture
        footprint = distance / (float(self.calibration.K1[0, 0]) * texture.texel_m)
        if footprint <= MAX_TEXELS_PER_PIXEL:
            return 0
        return min(texture.levels - 1, math.ceil(math.log2(footprint / MAX_TEXELS_PER_PIXEL)))

    # --- geometry -----------------------------------------------------------------------------

    def _check_position(self, side: str, position: np.ndarray, eta: np.ndarray) -> None:
        if position[2] < 0:
            raise RovlibError(f"the {side} camera is {-position[2]:.3f} m above the water surface "
                              f"at eta={_fmt(eta)}: the simulator renders underwater only")
        bottom = float(self.seabed.depth_at(position[0], position[1]))
        if position[2] >= bottom:
            raise RovlibError(f"the {side} camera is {position[2] - bottom:.3f} m below the seabed "
                              f"at x={position[0]:.3f}, y={position[1]:.3f} (eta={_fmt(eta)}): "
                              "the pose puts it inside the bottom")

    def _axis_distance(self, R_wc: np.ndarray, p_wc: np.ndarray, eta: np.ndarray) -> float:
        direction = R_wc[:, 2].reshape(3, 1)
        t = _intersect_exact(self.seabed, p_wc, direction)[0]
        if not np.isfinite(t):
            raise RovlibError(f"the left camera's optical axis does not meet the bottom within "
                              f"{MAX_RANGE_M:g} m at eta={_fmt(eta)}: the view sees no bottom")
        return float(t)

    def _view(self, side: str, lens: _Lens, R_wc, p_wc, eta, clock: _Clock,
              need_depth: bool, level: int, motion=None) -> _View:
        seabed, optics = self.seabed, self.optics
        texture = seabed.texture
        padded, texel_m = texture.padded_u16(level)
        inverse_texel = 1.0 / texel_m
        height, width = lens.x.shape

        # Coarse grid: rays, their hits, radiometry.
        coarse_dir = np.einsum("ij,jhw->ihw", R_wc[:, :2], lens.coarse_xy) \
            + R_wc[:, 2].reshape(3, 1, 1)
        if seabed.is_flat:
            h = seabed.depth - p_wc[2]
            with np.errstate(divide="ignore"):
                t_coarse = np.where(coarse_dir[2] > _MIN_DZ, h / coarse_dir[2], np.inf)
        else:
            t_coarse = _intersect_coarse(seabed, p_wc, coarse_dir)
        t_coarse[t_coarse > MAX_RANGE_M] = np.inf
        coarse_hit = np.isfinite(t_coarse)
        if not coarse_hit.any() and seabed.is_flat:
            raise RovlibError(f"no pixel of the {side} camera sees the bottom at eta={_fmt(eta)}")
        # Texture offsets reduced by the period in float64 (float32 maps stay small and exact) and
        # placed so that the view falls inside the padded texture, off remap's slow border path.
        north, east, _ = _coarse_points(np.zeros(3), coarse_dir, t_coarse)
        offset_row = _texture_offset(p_wc[0], north, texel_m, padded.shape[0] - TEXTURE_MARGIN,
                                     padded.shape[0])
        offset_col = _texture_offset(p_wc[1], east, texel_m, padded.shape[1] - TEXTURE_MARGIN,
                                     padded.shape[1])
        clock.lap("rays")

        # Full resolution: depth Z = t and texture coordinates of every pixel.
        miss = None
        if seabed.is_flat:
            h = seabed.depth - p_wc[2]
            border_dz = lens.border @ R_wc[2, :2] + R_wc[2, 2]
            w_row = R_wc[2]
            # Texture coordinates are a homography of (x, y): (a.(x,y,1)) / (w.(x,y,1)), w = R_wc[2].
            dz = _plane(lens, w_row)
            inverse_dz = cv2.divide(1.0, dz)
            map_col = cv2.multiply(_plane(lens, offset_col * w_row
                                          + h * inverse_texel * R_wc[1]), inverse_dz)
            map_row = cv2.multiply(_plane(lens, offset_row * w_row
                                          + h * inverse_texel * R_wc[0]), inverse_dz)
            depth = None
            border_miss = border_dz.min() <= _MIN_DZ or h / border_dz.min() > MAX_RANGE_M
            if need_depth or border_miss:
                depth = inverse_dz * np.float32(h)
                if border_miss:  # else every ray meets the floor (extremes lie on the border)
                    miss = (dz <= _MIN_DZ) | (depth > MAX_RANGE_M)
            clock.lap("rays")
            albedo = cv2.remap(padded, map_col, map_row, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_WRAP)
        else:
            t_fill = np.where(coarse_hit, t_coarse, np.nan)
            if not coarse_hit.any():
                raise RovlibError(f"no pixel of the {side} camera sees the bottom at "
                                  f"eta={_fmt(eta)}")
            t_fill = _fill_nan(t_fill).astype(np.float32)
            t = cv2.resize(t_fill, (width, height), interpolation=cv2.INTER_LINEAR)
            hits = _coarse_points(p_wc, coarse_dir, t_coarse)
            crops = _obstacle_crops(seabed, hits, (height, width))
            # The coarse hits are converged; between them the smooth relief is bilinear to well
            # under a texel, and so are the texture coordinates. Only where an obstacle is in
            # view are steps taken, and the coordinates computed, at every pixel.
            t64 = t_fill.astype(np.float64)
            map_col = cv2.resize((t64 * coarse_dir[1] * inverse_texel + offset_col)
                                 .astype(np.float32), (width, height),
                                 interpolation=cv2.INTER_LINEAR)
            map_row = cv2.resize((t64 * coarse_dir[0] * inverse_texel + offset_row)
                                 .astype(np.float32), (width, height),
                                 interpolation=cv2.INTER_LINEAR)
            # Beyond the outermost coarse samples (half a block at each border) interpolation
            # would hold the values constant: the border strips are refined like the crops.
            strips = _border_strips(t.shape, t_fill.shape)
            for rows, cols, dxc, dyc in _refine_crops(seabed, p_wc, t, lens, R_wc,
                                                      crops + strips):
                tc = t[rows, cols]
                map_col[rows, cols] = cv2.multiply(tc, dyc, scale=inverse_texel) \
                    + np.float32(offset_col)
                map_row[rows, cols] = cv2.multiply(tc, dxc, scale=inverse_texel) \
                    + np.float32(offset_row)
            depth = t
            border_dz = lens.border @ R_wc[2, :2] + R_wc[2, 2]
            if coarse_hit.all() and border_dz.min() > _MIN_DZ:
                # Every ray points down (d_z is linear in (x, y): its least value is on the
                # border) and, outside the crops, t is interpolated between positive hits
                # nearer than MAX_RANGE_M: only the refined crops can hold a miss.
                miss = None
                for _, rows, cols in crops:
                    part = t[rows, cols]
                    bad = ~(part > 0) | (part > MAX_RANGE_M)
                    if bad.any():
                        miss = np.zeros(t.shape, bool) if miss is None else miss
                        miss[rows, cols] |= bad
            else:
                miss = (_plane(lens, R_wc[2]) <= _MIN_DZ) | ~(depth > 0) | (depth > MAX_RANGE_M)
            clock.lap("rays")
            albedo = cv2.remap(padded, map_col, map_row, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_WRAP)
        clock.lap("texture")
        if motion is not None:
            albedo = self._motion_blur(albedo, lens, p_wc, coarse_dir, t_coarse, *motion)
            clock.lap("motion blur")

        signal, veil, mean_range = self._radiometry(p_wc, coarse_dir, t_coarse, lens, eta)
        linear = cv2.resize(signal, (width, height), interpolation=cv2.INTER_LINEAR)
        linear = cv2.multiply(albedo, linear, scale=1 / 65535, dtype=cv2.CV_32F)
        if optics.backscatter > 0:
            linear = cv2.add(linear, cv2.resize(veil, (width, height),
                                                interpolation=cv2.INTER_LINEAR))
        if miss is not None and miss.any():
            if miss.all():
                raise RovlibError(f"no pixel of the {side} camera sees the bottom at "
                                  f"eta={_fmt(eta)}")
            linear[miss] = optics.backscatter
            depth = depth.copy()
            depth[miss] = np.nan
        if not need_depth:
            depth = None
        clock.lap("radiometry")
        return _View(linear=linear, depth=depth, mean_range=mean_range)

    def _motion_blur(self, albedo, lens: _Lens, p_wc, coarse_dir, t_coarse, index: int, eta,
                     nu, exposure: float) -> np.ndarray:
        """The albedo image averaged over the exposure [-T/2, T/2] around the frame's instant.

        The bottom point seen at pixel p at the instant moves in the image by d(τ) at time τ:
        the coarse grid's bottom points (this view's hits, t_coarse) are projected through the
        lens (distortion included) at the poses η advanced by ν τ for τ = ±T/2 and at τ = 0;
        d is interpolated to every pixel, linear in τ on each half of the exposure (so a turn's
        curved path is followed to second order). The mean over K sub-exposure instants
        (midpoint rule, K about the path length in pixels, at most ``MAX_BLUR_SAMPLES``) of the
        albedo image at p - d(τ) is the image of a shutter open over T (to first order in the
        flow's variation along the path). Only the albedo is blurred: the lamps and the water
        move with the camera, so their smooth factors hardly change within 20 ms. Not modelled:
        bottom newly uncovered within the exposure at the image border (the border is
        replicated) and behind obstacle walls; laser spots (drawn after).
        """
        hit = np.isfinite(t_coarse)
        t = np.where(hit, t_coarse, np.max(t_coarse[hit]) if hit.any() else 1.0)
        points = (p_wc.reshape(3, 1, 1) + coarse_dir * t).reshape(3, -1).T
        coarse_shape = t.shape

        def pixels(tau: float) -> np.ndarray:
            R_wc, p_c = self.poses(advance(eta, nu, tau))[index]
            local = (points - p_c) @ R_wc  # R_wc^T (X - p) per row
            local[:, 2] = np.maximum(local[:, 2], 1e-3)
            projected = cv2.projectPoints(local.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                          lens.K, lens.D)[0]
            return projected.reshape(*coarse_shape, 2)

        here = pixels(0.0)
        width, height = lens.size
        later = (pixels(exposure / 2) - here).astype(np.float32)
        earlier = (pixels(-exposure / 2) - here).astype(np.float32)
        # the longest path in pixels (bilinear upsampling exceeds no coarse value)
        path = float(np.hypot(later[..., 0], later[..., 1]).max()
                     + np.hypot(earlier[..., 0], earlier[..., 1]).max())
        if path < 0.05:
            return albedo
        samples = int(min(MAX_BLUR_SAMPLES, max(1, math.ceil(path))))
        later = cv2.resize(later, (width, height), interpolation=cv2.INTER_LINEAR)
        earlier = cv2.resize(earlier, (width, height), interpolation=cv2.INTER_LINEAR)
        grid = lens.grid
        total = np.zeros((height, width), np.float32)
        for k in range(samples):
            s = -1.0 + 2.0 * (k + 0.5) / samples  # tau / (T/2)
            shift = later if s > 0 else earlier
            where = cv2.scaleAdd(shift, -abs(s), grid)  # p - d(tau), both coordinates at once
            sample = cv2.remap(albedo, where, None, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE)
            cv2.accumulate(sample, total)
        return total * np.float32(1.0 / samples)

    def _radiometry(self, p_wc, coarse_dir, t_coarse, lens: _Lens, eta):
        """E exp(-c r) and B_inf (1 - exp(-c r)) on the coarse grid (float32), mean range."""
        optics, seabed = self.optics, self.seabed
        hit = np.isfinite(t_coarse)
        t = np.where(hit, t_coarse, 0.0)
        rng_m = t * lens.coarse_norm
        c = optics.attenuation_per_m
        transmission = np.where(hit, np.exp(-c * rng_m), 0.0)
        irradiance = np.full(t.shape, optics.ambient)
        if optics.lamps:
            points = p_wc.reshape(3, 1, 1) + coarse_dir * t
            normal = _up_normal_fast(seabed, points, p_wc)
            R_nb = rotation_matrix(*eta[3:])
            for lamp in optics.lamps:
                if lamp.power <= 0:
                    continue
                source = eta[:3] + R_nb @ np.array(lamp.position_m)
                axis = R_nb @ np.array(lamp.direction)
                ray = points - source.reshape(3, 1, 1)
                d = np.maximum(np.sqrt(np.einsum("ihw,ihw->hw", ray, ray)), 1e-3)
                cos_beam = np.maximum(np.einsum("i,ihw->hw", axis, ray) / d, 0.0)
                cos_incidence = np.maximum(-np.einsum("ihw,ihw->hw", normal, ray) / d, 0.0)
                irradiance = irradiance + lamp.power * cos_beam ** lamp.beam_exponent \
                    * cos_incidence * np.exp(-c * d) / d**2
        signal = np.where(hit, irradiance * transmission, 0.0)
        veil = optics.backscatter * (1.0 - transmission)
        if optics.vignetting > 0:  # the lens passes cos^n of the light off its axis
            falloff = lens.coarse_norm ** -optics.vignetting
            signal, veil = signal * falloff, veil * falloff
        signal, veil = signal.astype(np.float32), veil.astype(np.float32)
        mean_range = float(rng_m[hit].mean()) if hit.any() else MAX_RANGE_M
        return signal, veil, mean_range


def _texture_offset(position: float, local: np.ndarray, texel_m: float, period: int,
                    padded_size: int) -> float:
    """Texel coordinate of ``position`` modulo the period, shifted by one period if that keeps
    the view's coordinates (``local`` metres from the camera, coarse grid) inside the padding."""
    offset = (position / texel_m) % period
    if local.size:
        low = offset + local.min() / texel_m - 2 * BLOCK
        high = offset + local.max() / texel_m + 2 * BLOCK
        if low < 0 and high + period < padded_size - 1:
            offset += period
    return offset


# --- validation and small helpers ------------------------------------------------------------

def _check_calibration(calibration) -> None:
    if not isinstance(calibration, StereoCalibration):
        raise RovlibError(f"calibration must be a StereoCalibration, got "
                          f"{type(calibration).__name__}")
    require_pinhole(calibration, "the simulator (it renders Brown lenses)")
    _image_size(calibration.image_size, "calibration image_size")
    for name in ("K1", "K2"):
        K = np.asarray(getattr(calibration, name), float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise RovlibError(f"calibration {name} must be a finite 3x3 camera matrix, "
                              f"got shape {K.shape}")
        if not (K[0, 0] > 0 and K[1, 1] > 0) or not np.allclose(K[2], [0, 0, 1]):
            raise RovlibError(f"calibration {name} must have positive fx, fy and last row 0 0 1")
    for name in ("D1", "D2"):
        D = np.asarray(getattr(calibration, name), float)
        if D.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(D)):
            raise RovlibError(f"calibration {name} must hold 4, 5, 8, 12 or 14 finite distortion "
                              f"coefficients, got shape {D.shape}")
    R = np.asarray(calibration.R, float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3),
                                                                        atol=1e-6) \
            or np.linalg.det(R) < 0:
        raise RovlibError(f"calibration R must be a 3x3 rotation matrix, got shape {R.shape}")
    T = np.asarray(calibration.T, float)
    if T.size != 3 or not np.all(np.isfinite(T)) or np.linalg.norm(T) <= 0:
        raise RovlibError(f"calibration T must be a non-zero 3-vector (metres), got shape {T.shape}")


def _image_size(size, name: str = "image_size") -> tuple[int, int]:
    try:
        width, height = size
    except (TypeError, ValueError):
        raise RovlibError(f"{name} must be (width, height), got {size!r}") from None
    for value in (width, height):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)) \
                or int(value) != value or value < 2:
            raise RovlibError(f"{name} must be two whole numbers of pixels >= 2, got {size!r}")
    return int(width), int(height)


def _fmt(eta: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in eta) + "]"


@dataclass
class _Clock:
    timings: dict | None
    start: float = field(default_factory=time.perf_counter)

    def lap(self, stage: str) -> None:
        if self.timings is None:
            return
        now = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + now - self.start
        self.start = now
