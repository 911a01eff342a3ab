"""IMU + mono: the analogue of the paper's "SLAM IMU" (paper §3, Tables 2–6) — monocular visual
odometry whose unknown scale, and so the distance from the bottom, comes from an accelerometer and
gyro.

The monocular front end of ``rovlib.methods.mono`` (left image only, flat-bottom depths at unit
axis distance, the stereo method's robust interaction-matrix solver) gives each frame interval's
camera twist up to scale, (v/D, ω). Every inertial sample between two frames propagates the
visual-inertial scale filter of ``rovlib.methods.inertial`` (an EKF on the body velocity at
unit distance, the log of the axis distance D and the accelerometer bias; after Nützi et al., J.
Intell. Robot. Syst. 61, 2011), and the frame's v/D corrects it. The filter's D is the distance
from the bottom and the scale of the twist: twist = (D v_unit, ω).

What it is not: ORB-SLAM3's tightly coupled visual-inertial bundle adjustment (no map, no
keyframes, no pre-integration, attitude from the AHRS rather than estimated). Its weakness is the
method's own, not the implementation's: D is observable only while the camera accelerates, so at
hover or at constant speed the distance rests on the prior and on what earlier accelerations
showed. The filter starts from its own prior, ``PRIOR_DISTANCE_M`` ± ``PRIOR_DISTANCE_STD_M``: a
guess in the middle of the paper's envelope, not where a run starts (the simulated runs start at
their first distance setpoint, 0.4 m), so nothing of the world's truth enters it.

Validity. The distance is valid once the filter has converged (σ_D / D below
``rovlib.methods.inertial.CONVERGED_RATIO``). The velocity, D v_unit, is valid once its own
error is known to be within the tolerance a valid velocity may have: 2 σ ≤
max(``VELOCITY_TOLERANCE_M_S``, ``VELOCITY_TOLERANCE_SHARE`` of the speed), the bound of "valid
but wrong" the project scores every method by (docs/design.md, § Out of sample: "Scoring"),
σ² = tr of ``ScaleFilter.scaled_velocity_covariance``, the scale's share (|D v_unit| σ_D / D)
and the front end's. With a consistent filter (rovlib.methods.inertial: Monte Carlo NEES) at
most about 5 % of the valid velocities are then wrong. At rest any scale gives a good velocity,
and it is valid; at 0.2 m/s and 0.4 m it needs σ_D / D below about 3.3 % (the front end's own
assumed σ, 7.5 mm/s there, takes most of the 10 mm/s allowed). Before that the twist
is not valid and ``converging`` is True (the features were tracked; only the scale is short):
the loop then keeps the vehicle moving and swinging its speed (``rovlib.live.piloting.
Excitation``), because a camera that stops — the safe state's surge 0 — would never let the
scale converge. A guard of the filter (D clamped, a step refused) is a fault, not convergence;
so is a twist the filter refused as an outlier (its NIS above ``ScaleFilter.innovation_gate``)
and one whose front end alone is too noisy for the tolerance (|v/D| beyond about 1 /s, where it
fails: ``rovlib.methods.inertial.VISUAL_NOISE``): the twist is then invalid and ``converging``
False. Flown in the simulator's closed loop (``benchmarks/imu_validity.py``: 60 s of constant
surge at 0.2 m/s, seeds 0–2, 900 loops; 95 % Wilson intervals): the velocity valid in 43.2 %
[40.0, 46.5] of the loops, 0.5 % [0.1, 1.9] of those (2 of 389) off the truth over their interval
by more than the tolerance; valid whatever the scale (the validity before this one), 100 % valid
and 19.7 % [17.2, 22.4] off.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rovlib.core import config
from rovlib.methods.inertial import ScaleFilter
from rovlib.methods.mono import MonoOdometry
from rovlib.core.measurements import InertialSample
from rovlib.vision.pipeline import DESCRIPTOR, PipelineConfig
from rovlib.calibration.rig import Mount

PRIOR_DISTANCE_M = 0.5  # m along the axis: the middle of the 0.2-0.6 m envelope, rounded up
PRIOR_DISTANCE_STD_M = 0.2  # m: covers the envelope at 1.5 sigma
# a valid velocity's tolerance, the bound of "valid but wrong" (docs/design.md, § Out of sample:
# "Scoring"): its error within max(20 mm/s, 10 % of the speed), at this many σ
VELOCITY_TOLERANCE_M_S = 0.020
VELOCITY_TOLERANCE_SHARE = 0.10
VELOCITY_BOUND_SIGMAS = 2.0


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
        self.converging = False  # the last frame's twist was tracked but its scale is short
        self._velocity_reason = "ok"

    def reset(self) -> None:
        super().reset()
        self.converging, self._velocity_reason = False, "ok"

    def observe(self, sample) -> None:
        """An ``InertialSample`` propagates the scale filter (and sets the attitude); any other
        sample with roll and pitch sets the attitude only."""
        if isinstance(sample, InertialSample):
            self.filter.propagate(sample)
        super().observe(sample)

    def process(self, left, right=None):
        """One frame (``rovlib.methods.mono.MonoOdometry.process``); the twist is valid only once
        its scale is good enough (module docstring), and the reason then says so."""
        estimate = super().process(left, right)
        if self._velocity_reason != "ok" and self._velocity_reason not in estimate.reason:
            reason = self._velocity_reason if estimate.reason == "ok" else \
                f"{estimate.reason}; {self._velocity_reason}"
            estimate = dataclasses.replace(estimate, reason=reason)
        return estimate

    def _scale(self, gray, unit_twist, valid):
        estimate = self.filter.update(unit_twist[:3] if valid else None)
        self._judge_velocity(unit_twist[:3], valid)
        reason = "ok" if estimate.ok else f"scale not converged: {estimate.reason}"
        return float(estimate.distance), estimate.ok, reason

    def _judge_velocity(self, v_unit: np.ndarray, tracked: bool) -> None:
        """Is D v_unit within its tolerance at ``VELOCITY_BOUND_SIGMAS`` (module docstring)?
        Sets the reason it is not and ``converging``."""
        self.converging, self._velocity_reason = False, "ok"
        if not tracked:
            return  # the front end's own reason says why
        guard = self.filter.guard or self.filter.rejected
        if guard:
            self._velocity_reason = f"scale filter: {guard}"
            return
        sigma = math.sqrt(float(np.trace(self.filter.scaled_velocity_covariance(v_unit))))
        distance = self.filter.distance
        own = distance * math.sqrt(float(np.trace(self.filter.visual_noise(v_unit))))
        speed = distance * float(np.linalg.norm(v_unit))
        tolerance = max(VELOCITY_TOLERANCE_M_S, VELOCITY_TOLERANCE_SHARE * speed)
        if VELOCITY_BOUND_SIGMAS * own > tolerance:
            # the front end's own noise alone is too large (beyond its range): no scale helps
            self._velocity_reason = (
                f"monocular front end beyond its range: its own {VELOCITY_BOUND_SIGMAS:g} sigma "
                f"= {VELOCITY_BOUND_SIGMAS * own * 1e3:.0f} mm/s > {tolerance * 1e3:.0f} mm/s "
                f"(|v/D| = {float(np.linalg.norm(v_unit)):.2f} /s)")
        elif VELOCITY_BOUND_SIGMAS * sigma > tolerance:
            self.converging = True
            self._velocity_reason = (
                f"scale converging: velocity {VELOCITY_BOUND_SIGMAS:g} sigma = "
                f"{VELOCITY_BOUND_SIGMAS * sigma * 1e3:.0f} mm/s > {tolerance * 1e3:.0f} mm/s "
                f"(sigma_D/D = {self.filter.relative_distance_std:.3f})")

    def _interval_scale(self, distance_m: float, ok: bool) -> float | None:
        # the filter's D (clamped to its range, never NaN) refers to the end of the interval its
        # visual measurement covered; it scales the twist once the scaled twist is good enough
        # (module docstring), which need not wait for the distance's own convergence
        return distance_m if self._velocity_reason == "ok" and distance_m > 0 else None
