"""IMU + mono: the analogue of the paper's "SLAM IMU" (paper §3, Tables 2–6) — monocular visual
odometry whose unknown scale, and so the distance from the bottom, comes from an accelerometer and
gyro.

The monocular front end of ``rovlib.methods.mono`` (left image only, flat-bottom depths at unit
axis distance, the stereo method's robust interaction-matrix solver) gives each frame interval's
camera twist up to scale, (v/D, ω). Every inertial sample between two frames propagates the
visual-inertial scale filter of ``rovlib.methods.inertial`` (an EKF on body velocity, axis
distance D and accelerometer bias; Nützi et al., J. Intell. Robot. Syst. 61, 2011), and the
frame's v/D corrects it. The filter's D is the distance from the bottom and the scale of the
twist: twist = (D v_unit, ω).

What it is not: ORB-SLAM3's tightly coupled visual-inertial bundle adjustment (no map, no
keyframes, no pre-integration, attitude from the AHRS rather than estimated). Its weakness is the
method's own, not the implementation's: D is observable only while the camera moves (best while it
accelerates), so at hover or at constant speed the distance rests on the prior and on the
accelerometer's drift. The filter starts from its own prior, ``PRIOR_DISTANCE_M`` ± ``PRIOR_
DISTANCE_STD_M``: a guess in the middle of the paper's envelope, not where a run starts (the
simulated runs start at their first distance setpoint, 0.4 m), so nothing of the world's truth
enters it. Until the filter has converged (σ_D / D below its threshold) the distance is reported
as not valid; the twist is still given, scaled by the filter's current D and flagged in ``reason``,
because the camera must move for D to become observable at all (the loop holds depth on the
pressure sensor meanwhile: ``rovlib.live.loop``).
"""

from __future__ import annotations

from rovlib.core import config
from rovlib.methods.inertial import ScaleFilter
from rovlib.methods.mono import MonoOdometry
from rovlib.core.measurements import InertialSample
from rovlib.vision.pipeline import DESCRIPTOR, PipelineConfig
from rovlib.calibration.rig import Mount

PRIOR_DISTANCE_M = 0.5  # m along the axis: the middle of the 0.2-0.6 m envelope, rounded up
PRIOR_DISTANCE_STD_M = 0.2  # m: covers the envelope at 1.5 sigma


class ImuMonoOdometry(MonoOdometry):
    """``process(left, right=None)`` -> ``Estimate``; feed every ``InertialSample`` (and attitude
    samples) to ``observe`` between frames. ``mount`` is the left camera's mount on the body
    (lever arm and tilt); ``distance0`` ± ``distance_std0`` the prior axis distance (m);
    ``filter_options`` go to the :class:`~rovlib.methods.inertial.ScaleFilter` (e.g. the noise
    it assumes)."""

    def __init__(self, calibration, settings: PipelineConfig = DESCRIPTOR,
                 rate_hz: float = config.FRAME_RATE_HZ, mount: Mount = Mount(),
                 distance0: float = PRIOR_DISTANCE_M,
                 distance_std0: float = PRIOR_DISTANCE_STD_M, **filter_options):
        super().__init__(calibration, settings, rate_hz, tilt_rad=mount.tilt_rad)
        self.mount = mount
        self.distance0, self.distance_std0 = distance0, distance_std0
        self.filter = ScaleFilter(mount, distance0=distance0, distance_std0=distance_std0,
                                  **filter_options)

    def observe(self, sample) -> None:
        """An ``InertialSample`` propagates the scale filter (and sets the attitude); any other
        sample with roll and pitch sets the attitude only."""
        if isinstance(sample, InertialSample):
            self.filter.propagate(sample)
        super().observe(sample)

    def _scale(self, gray, unit_twist, valid):
        estimate = self.filter.update(unit_twist[:3] if valid else None)
        reason = "ok" if estimate.ok else f"scale not converged: {estimate.reason}"
        return float(estimate.distance), estimate.ok, reason

    def _interval_scale(self, distance_m: float, ok: bool) -> float | None:
        # the filter's D (clamped to its range, never NaN) refers to the end of the interval its
        # visual measurement covered; it scales the twist even before it has converged (module
        # docstring), while the distance itself is reported only once it has
        return distance_m if distance_m > 0 else None
