"""IMU + mono: the analogue of the paper's "SLAM IMU" (paper §3, Tables 2–6) — monocular visual
odometry whose unknown scale, and so the distance from the bottom, comes from an accelerometer and
gyro.

The monocular front end of ``rovlib.baselines.mono`` (left image only, flat-bottom depths at unit
axis distance, the stereo method's robust interaction-matrix solver) gives each frame interval's
camera twist up to scale, (v/D, ω). Every inertial sample between two frames propagates the
visual-inertial scale filter of ``rovlib.baselines.inertial`` (an EKF on body velocity, axis
distance D and accelerometer bias; Nützi et al., J. Intell. Robot. Syst. 61, 2011), and the
frame's v/D corrects it. The filter's D is the distance from the bottom and the scale of the
twist: twist = (D v_unit, ω).

What it is not: ORB-SLAM3's tightly coupled visual-inertial bundle adjustment (no map, no
keyframes, no pre-integration, attitude from the AHRS rather than estimated). Its weakness is the
method's own, not the implementation's: D is observable only while the camera moves (best while it
accelerates), so at hover or at constant speed the distance rests on the prior and on the
accelerometer's drift. The filter is started at the distance the run starts at (the first distance
setpoint, ± ``distance_std0``) — the same start every method gets.
"""

from __future__ import annotations

from rovlib import config
from rovlib.baselines.inertial import ScaleFilter
from rovlib.baselines.mono import MonoOdometry
from rovlib.pipeline import DESCRIPTOR, PipelineConfig
from rovlib.sim.camera import Mount
from rovlib.sim.sensors import InertialSample


class ImuMonoOdometry(MonoOdometry):
    """``process(left, right=None)`` -> ``Estimate``; feed every ``InertialSample`` (and attitude
    samples) to ``observe`` between frames. ``mount`` is the left camera's mount on the body
    (lever arm and tilt); ``distance0`` ± ``distance_std0`` the prior axis distance (m)."""

    def __init__(self, calibration, settings: PipelineConfig = DESCRIPTOR,
                 rate_hz: float = config.FRAME_RATE_HZ, mount: Mount = Mount(),
                 distance0: float = 0.4, distance_std0: float = 0.1):
        super().__init__(calibration, settings, rate_hz, tilt_rad=mount.tilt_rad)
        self.mount = mount
        self.distance0, self.distance_std0 = distance0, distance_std0
        self.filter = ScaleFilter(mount, distance0=distance0, distance_std0=distance_std0)

    def observe(self, sample) -> None:
        """An ``InertialSample`` propagates the scale filter (and sets the attitude); any other
        sample with roll and pitch sets the attitude only."""
        if isinstance(sample, InertialSample):
            self.filter.propagate(sample)
        super().observe(sample)

    def _scale(self, gray, unit_twist, valid):
        estimate = self.filter.update(unit_twist[:3] if valid else None)
        reason = "ok" if estimate.ok else f"scale not converged: {estimate.reason}"
        # the filter's D is always a usable number (clamped to its range, never NaN); whether it
        # has converged is reported, but a controller needs a distance to start moving at all
        return float(estimate.distance), True, reason

    def _interval_scale(self, distance_m: float, ok: bool) -> float | None:
        # the filter's D refers to the end of the interval its visual measurement covered
        return distance_m if ok else None
