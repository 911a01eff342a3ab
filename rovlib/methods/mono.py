"""Monocular visual odometry up to scale, over a flat horizontal bottom: the common core of the
paper's "SLAM lasers" and "SLAM IMU" comparison methods (paper §3, Tables 2–6).

One camera (the left one; the right image is ignored, so the loop time is that of one image): undistort
and rectify (§2.3.1–2.3.2, the left map of ``rovlib.calibration.rectification.Rectifier``) → enhance (§2.2) → ORB
with a mask (``_mask``) → descriptor matching to the previous frame (``VisionPipeline._track``) →
the depth of each tracked point from a flat, horizontal bottom at UNIT distance along the optical axis
→ the robust interaction-matrix solver of the stereo method (eqs. 13–16, ``rovlib.vision.motion``) → a twist
known up to scale → the scale from ``_scale``.

Depth per point. The bottom's downward normal in the left camera frame, n = R_bcᵀ R_nb(φ, θ, 0)ᵀ e_z
(Fossen 2011, eq. 2.18; R_bc = ``rovlib.calibration.geometry.mount_rotation(tilt)``), comes from the vehicle's
roll φ and pitch θ (``observe``, default level) and the known mount tilt. A point seen along the ray
(x, y, 1) of the real left camera lies on the plane n·P = h, h = D n·e_z for a distance D along the
optical axis, so Z = D n·e_z / n·(x, y, 1) (in the rectified frame with R1 n in place of n). The
translational columns of each point's interaction matrix (eq. 13) are proportional to 1/Z and the
rotational ones do not depend on Z, so the twist solved with the unit-distance depths is (v/D, ω):
the metric twist is (D v_unit, ω) for the true D. This is exact for a flat bottom at the attitude
used; relief shows up as depth errors of (relief height / D), like a stereo method's noise but
correlated across the image.

Hooks for subclasses (``process`` calls them once per frame, in this order, on the rectified,
un-enhanced left image):

* ``_mask(gray) -> uint8 mask or None``: where features may be detected (nonzero) — e.g. not on laser
  dots. Default: everywhere.
* ``_scale(gray, unit_twist, valid) -> (distance_m, ok, reason)``: the axis distance D at this frame,
  given the unit-distance twist (u, v, w, p, q, r) in the real left camera's frame and whether it is
  valid. Default: no scale (ok False, "no scale source"). ``rovlib.methods.laser_mono`` measures it
  from two laser dots; a visual-inertial subclass can run a scale filter on ``unit_twist`` here.
* ``_interval_scale(distance_m, ok) -> float | None``: the D that scales this interval's twist.
  Default: the mean of this frame's and the previous frame's D for the ``mean`` Jacobian (each frame's
  depths enter it), the previous frame's for ``current``; a filter that already returns the
  interval's scale can override it to return ``distance_m``.
* ``observe(sample)``: takes objects with ``.roll`` and ``.pitch`` (rad), e.g.
  ``rovlib.core.measurements.ImuSample``; a subclass may extend it to keep inertial samples.

This is not a SLAM system: no map, no keyframes, no loop closure, no bundle adjustment — one frame
pair at a time, as the paper's stereo method, with the stereo depth replaced by the flat-bottom model.

References: F. Chaumette & S. Hutchinson, "Visual servo control I", IEEE RAM 13(4), 2006 (interaction
matrix; depth enters only the translational columns); T. I. Fossen, Handbook of Marine Craft
Hydrodynamics and Motion Control, Wiley 2011 (attitude).
"""

from __future__ import annotations

import math

import numpy as np

from rovlib.core import config
from rovlib.vision import enhance, features
from rovlib.core.errors import RovlibError, as_finite
from rovlib.calibration.geometry import mount_rotation
from rovlib.core.images import check_image
from rovlib.vision.pipeline import DESCRIPTOR, PipelineConfig, VisionPipeline, _Frame, stage_clock
from rovlib.core.kinematics import rotation_matrix

# A point whose ray meets the unit-distance bottom farther than this (near the horizon under a steep
# tilt) has an ill-known depth: its relative error grows with it. Left out.
MAX_UNIT_DEPTH = 20.0
_MIN_DENOMINATOR = 1e-3


class MonoOdometry(VisionPipeline):
    """``process(left, right=None)`` -> ``rovlib.vision.pipeline.Estimate`` from the left image alone.

    Without a scale source (this class alone) every estimate is invalid with the reason "no scale
    source"; subclasses supply ``_scale`` (module docstring). ``tilt_rad`` is the mount's forward
    tilt (``rovlib.calibration.rig.Mount``).
    """

    def __init__(self, calibration, settings: PipelineConfig = DESCRIPTOR,
                 rate_hz: float = config.FRAME_RATE_HZ, tilt_rad: float = 0.0):
        if settings.tracker != "descriptor":  # tracking to the previous frame is by descriptors
            raise RovlibError(f"monocular odometry needs the descriptor tracker, got "
                              f"{settings.tracker!r} (use pipeline.DESCRIPTOR)")
        super().__init__(calibration, settings, rate_hz)
        tilt = as_finite("tilt_rad", tilt_rad)
        if not abs(tilt) < math.pi / 2:
            raise RovlibError(f"tilt_rad must be a finite angle within (-pi/2, pi/2), got "
                              f"{tilt_rad!r}")
        self.tilt_rad = tilt
        self._R_bc = mount_rotation(tilt)
        self._attitude = (0.0, 0.0)
        self._previous_distance: float | None = None

    def reset(self) -> None:
        super().reset()
        self._previous_distance = None

    def observe(self, sample) -> None:
        """Keep the latest roll and pitch (rad) of ``sample`` (e.g. an ``ImuSample``)."""
        try:
            roll, pitch = float(sample.roll), float(sample.pitch)
        except (AttributeError, TypeError, ValueError):
            raise RovlibError(f"sample must have numeric roll and pitch (rad), got "
                              f"{sample!r}") from None
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            raise RovlibError(f"sample roll and pitch must be finite, got {roll!r}, {pitch!r}")
        self._attitude = (roll, pitch)

    def floor_normal(self) -> np.ndarray:
        """The bottom's downward unit normal in the real left camera frame at the latest attitude."""
        R_nb = rotation_matrix(self._attitude[0], self._attitude[1], 0.0)
        return self._R_bc.T @ R_nb.T @ np.array([0.0, 0.0, 1.0])

    def unit_depths(self, normalised: np.ndarray) -> np.ndarray:
        """Z (rectified frame) of points at rectified normalised (x, y) on the flat bottom at unit
        distance along the real left optical axis; NaN for rays that miss it or nearly graze it."""
        normal = self.floor_normal()
        rays = np.column_stack([normalised, np.ones(len(normalised))])
        denominator = rays @ (self.R1 @ normal)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = normal[2] / denominator
        good = (denominator > _MIN_DENOMINATOR) & (depth > 0) & (depth < MAX_UNIT_DEPTH)
        return np.where(good, depth, np.nan)

    def process(self, left: np.ndarray, right: np.ndarray | None = None):
        """One loop on a raw (distorted) left image of the calibration's size; ``right`` is ignored."""
        timings, lap = stage_clock()  # the scale is timed with the distance ("triangulate")

        try:  # a frame of the wrong kind is a frame without an estimate, not a crash
            check_image(left, "left image")
            if left.ndim == 3:
                left = enhance.to_gray(left)
            rect = self.rectifier.rectify_left(left)
        except RovlibError as error:
            self.reset()
            lap("rectify")
            empty = features.Features((), None, 0.0)
            return self._result(np.zeros(6), False, str(error), empty, 0, 0, 0, 0.0, 0.0, False,
                                timings, lap)
        lap("rectify")
        gray = self.enhance(rect)
        lap("enhance")
        found = self.method.detect(gray, self._mask(rect))
        lap("detect")
        points = found.points.astype(np.float64).reshape(-1, 2)
        normalised = np.column_stack([(points[:, 0] - self.cx) / self.f,
                                      (points[:, 1] - self.cy) / self.f])
        depth = self.unit_depths(normalised)
        frame = _Frame(normalised, found.descriptors, depth,
                       np.column_stack([normalised * depth[:, None], depth]))  # unit scale
        lap("triangulate")
        previous, self._previous = self._previous, frame
        twist_rect, motion_ok, motion_reason, n_tracked, n_inliers = \
            self._motion(previous, frame, lap)
        unit_twist = np.concatenate([self.R1.T @ twist_rect[:3], self.R1.T @ twist_rect[3:]])
        lap("solve")
        distance, distance_ok, scale_reason = self._scale(rect, unit_twist, motion_ok)
        distance_ok = bool(distance_ok and np.isfinite(distance) and distance > 0)
        scale = self._interval_scale(distance, distance_ok)
        self._previous_distance = float(distance) if distance_ok else None
        lap("triangulate")
        valid = bool(motion_ok and scale is not None)
        reasons = [r for r, ok in ((motion_reason, motion_ok), (scale_reason, distance_ok))
                   if not ok]
        reason = "; ".join(reasons) if reasons else "ok"
        twist = np.concatenate([(scale or 0.0) * unit_twist[:3], unit_twist[3:]])
        if not distance_ok:
            distance = 0.0
        altitude = float(distance * self.floor_normal()[2])
        return self._result(twist, valid, reason, found, int(np.isfinite(depth).sum()),
                            n_tracked, n_inliers, float(distance), altitude, distance_ok,
                            timings, lap)

    # --- hooks (module docstring) --------------------------------------------------------------

    def _mask(self, gray: np.ndarray) -> np.ndarray | None:
        """Where features may be detected in the rectified left image (nonzero); None: anywhere."""
        return None

    def _scale(self, gray: np.ndarray, unit_twist: np.ndarray, valid: bool):
        """(axis distance D in m, ok, reason) at this frame; the base class has no scale source."""
        return 0.0, False, "no scale source"

    def _interval_scale(self, distance_m: float, ok: bool) -> float | None:
        """The D that scales this frame interval's twist, or None if there is none."""
        if not ok:
            return None
        previous = self._previous_distance
        if previous is None:
            return distance_m
        return 0.5 * (previous + distance_m) if self.settings.jacobian == "mean" else previous

