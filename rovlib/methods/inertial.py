"""The inertial half of the "SLAM IMU" analogue: the scale of monocular visual odometry from an IMU.

What it is. A loosely coupled visual-inertial scale filter in the style of Nützi, Weiss,
Scaramuzza & Siegwart, "Fusion of IMU and vision for absolute scale estimation in monocular
SLAM", J. Intell. Robot. Syst. 61, 2011: an EKF propagated with every accelerometer/gyro sample
and corrected once per frame with the velocity a monocular front end measured up to scale. It is
not ORB-SLAM3's tightly coupled visual-inertial bundle adjustment (Campos et al., IEEE T-RO 37(6),
2021), which the paper's "SLAM IMU" may have been: no feature is in the state, no pose graph, no
IMU pre-integration between keyframes. Over a flat bottom the scale of monocular VO is the
distance D from the left optical centre to the bottom along the optical axis, which is also the
distance the paper's controller holds, so the filter's D is the baseline's distance measurement.

State x = [v_b (3), D, b_a (3)]: body velocity (SNAME axes, m/s), axis distance (m), accelerometer
bias (m/s²). With d = Rᵀ e_z = (−sθ, sφ cθ, cφ cθ) the down direction in body axes (from AHRS roll
φ and pitch θ; yaw is not needed), c = R_bc e_z the optical axis and r the lever arm of the left
camera in body axes (``rovlib.calibration.rig.Mount``), f and ω the accelerometer and gyro readings:

    v̇_b = f + g d − b_a − ω × v_b                                 (f = v̇ + ω×v − Rᵀg_n + b_a)
    Ḋ   = −[d·(v_b + ω × r) + D d·(ω × c)] / (d·c)                (flat horizontal bottom)
    ḃ_a = random walk.

The second line is the time derivative of D = h / a_z, h the camera's height above the bottom and
a_z = d·c the NED z component of the optical axis: ḣ = −d·(v_b + ω × r) (the camera's vertical
velocity) and ȧ_z = d·(ω × c) (the axis turning with the body). Each interval between two IMU
samples is integrated by one Euler step with the earlier sample held (zero-order hold; at 100 Hz
the error is far below the noise), with Φ = I + F Δt from the Jacobian F.

Measurement, once per frame: the front end's camera twist at unit axis distance, v_unit (OpenCV
camera axes), the camera's mean velocity over the frame interval divided by D at the frame. In
body axes m = R_bc v_unit, and

    m = (v̄_b + mean(ω × r)) / D + noise,    σ_m = σ_rel |m| + σ_unit,

per component, with v̄_b the mean body velocity over the interval since the previous ``update``,
written as v_b − c_v with c_v = v̂_b − mean(v̂_b) from the filter's own propagated velocities, held
fixed in the Jacobian (over one frame interval it hardly depends on the state); this removes the
lag of a mean twist against an instantaneous velocity (a Δt / 2: 10 mm/s, 3 % of 0.3 m/s, at 0.1
m/s² and 5 Hz). The noise is put on m, where it is, rather than on the implicit form 0 = D m − v_b
− ω × r: in the implicit form a noise-only m at hover would look like information on D and pull D
towards v/m ≈ 0 (errors in variables); here ∂h/∂D = −(v̄ + ω×r)/D² vanishes at hover, as it should.
The EKF evaluates that Jacobian at its estimate v̂, which at hover is itself noise; so ∂h/∂D is
used only when the measured |m| exceeds ``min_motion_snr`` (3) times σ_unit, otherwise the update
corrects v_b (and D only through its correlation with v_b) — without this gate a hovering filter's
σ_D fell from 0.3 m to a spurious 0.06 m in 2 s while D moved by 0.2 m.

Assumptions and approximations: the bottom is flat and horizontal; the frame is taken at the time
of the last IMU sample before ``update`` (no camera-IMU delay); the IMU sits at the body origin;
gyro bias is not estimated (it enters only through ω × v, absorbed by b_a while the speed is
steady, and the lever arm, < 1 mm/s at 0.2 °/s; on the test flight it changes nothing visible); AHRS
roll/pitch errors are white (they leak g·δφ into the horizontal acceleration, modelled as process
noise); the front end's scale refers to D at the end of its frame interval (if it uses the first
frame's D, the error is Ḋ Δt / D, 1 % at 25 mm/s vertical speed, 0.5 m, 5 Hz).

Observability, the honest weakness: D is seen only through the visual velocity, so only while the
camera moves relative to the bottom, and best while it accelerates (a constant velocity separates
D from a constant bias only over time). At hover ∂h/∂D ≈ 0: the update corrects the velocity but
not D, which keeps its prior or last value while σ_D grows with the distance random walk;
``ok`` then turns False with the reason. The paper's stereo method measures D from every frame.
The other weakness is the AHRS: its white roll/pitch error δ leaks g δ into the horizontal
acceleration (0.09 m/s² per sample at 0.5°), a velocity random walk of ~9 mm/s/√s that limits how
well a few seconds of motion fix D; on the test flight (tests/test_inertial.py) removing it halves
the worst distance error. A tightly coupled VIO estimates attitude in its state instead.

Guards: non-finite samples or v_unit raise RovlibError naming the field; D is clamped to
``distance_range`` (and ``ok`` is False with the reason) so it can never reach 0 or run away; a
step that would produce a non-finite state is refused and the previous state kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rovlib.estimation import imu_noise
from rovlib.core.errors import (RovlibError, as_finite, finite_array, require_non_negative,
                           require_positive)
from rovlib.core.kinematics import skew
from rovlib.core.measurements import InertialSample
from rovlib.calibration.rig import Mount

V, D, B = slice(0, 3), 3, slice(4, 7)  # state layout
# The filter's own noise model, from datasheets, not the simulated sensor's: a filter tuned with the
# world's exact noise is flattered (notebook 07 shows what a mismatch does). The accelerometer's is
# the unit's datasheet, rovlib.estimation.imu_noise.DATASHEET (the ICM-20602 of a BlueROV2's Navigator), the
# same numbers ORB-SLAM3's monocular-inertial column is given; the loop passes the run's own
# (``LoopSettings.imu_noise``).
STANDARD_GRAVITY = imu_noise.STANDARD_GRAVITY  # m/s² (the local g differs by < 0.3 %)
ACCEL_NOISE_DENSITY = imu_noise.DATASHEET.accel_noise_density  # m/s²/√Hz: 100 µg/√Hz
ATTITUDE_NOISE_STD = math.radians(1.0)  # rad: a MEMS AHRS datasheet's dynamic roll/pitch accuracy
ACCEL_BIAS_WALK = imu_noise.DATASHEET.accel_bias_walk  # m/s²/√s (rovlib.estimation.imu_noise: assumed)
N_STATE = 7
MIN_AXIS_DOWN = 0.2  # d·c below this (axis > 78° off vertical): D = h / a_z is ill-conditioned


def down_in_body(roll: float, pitch: float) -> np.ndarray:
    """d = Rᵀ (0, 0, 1): the NED down direction in body axes (third row of R_zyx)."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    return np.array([-st, sf * ct, cf * ct])


@dataclass(frozen=True, eq=False)
class ScaleEstimate:
    """The filter's output after a frame: distance and body velocity with their σ, the bias."""

    time: float | None  # s, of the last IMU sample used (None before the first)
    distance: float  # m, along the left optical axis
    distance_std: float  # m
    velocity: np.ndarray  # m/s, body axes (3,)
    velocity_std: np.ndarray  # m/s (3,)
    accel_bias: np.ndarray  # m/s² (3,)
    ok: bool
    reason: str


class ScaleFilter:
    """EKF for the axis distance D (the monocular scale) and the body velocity; module docstring.

    Feed every :class:`~rovlib.core.measurements.InertialSample` to :meth:`propagate` (or a frame's worth
    to :meth:`step`), then call :meth:`update` once per frame with the front end's v_unit, or
    with None when the frame gave no visual measurement (the filter then only predicts).

    Prior: D = ``distance0`` ± ``distance_std0`` (the vehicle starts near its first distance
    setpoint), v_b = ``velocity0`` ± ``velocity_std0``, b_a = 0 ± ``accel_bias_std0``. Process
    noise: the IMU's ``accel_noise_density`` and ``accel_bias_walk`` and the AHRS's
    ``attitude_noise_std`` (defaults: the datasheet values above, not the simulator's), and a
    ``distance_walk`` (m/√s) for a bottom that is not quite flat. Visual noise per component of m:
    ``relative_velocity_std`` |m| + ``unit_velocity_std`` (1/s at unit distance: 2 mm/s at 1 m).
    ``ok`` needs σ_D / D < ``converged_ratio`` and no guard having fired in the last interval.
    """

    def __init__(self, mount: Mount = Mount(), *, distance0: float = 0.5,
                 distance_std0: float = 0.3, velocity0=(0.0, 0.0, 0.0),
                 velocity_std0: float = 0.05, accel_bias_std0: float = 0.05,
                 accel_noise_density: float = ACCEL_NOISE_DENSITY,
                 attitude_noise_std: float = ATTITUDE_NOISE_STD,
                 accel_bias_walk: float = ACCEL_BIAS_WALK, distance_walk: float = 0.005,
                 unit_velocity_std: float = 0.002, relative_velocity_std: float = 0.02,
                 distance_range: tuple[float, float] = (0.05, 5.0),
                 converged_ratio: float = 0.05, min_motion_snr: float = 3.0,
                 gravity: float = STANDARD_GRAVITY):
        if not isinstance(mount, Mount):
            raise RovlibError("mount must be a rovlib.calibration.rig.Mount, got "
                              f"{type(mount).__name__}")
        self.R_bc = mount.rotation
        self.lever = mount.position
        self.axis = self.R_bc[:, 2]
        lo, hi = (require_positive("distance_range", v) for v in distance_range)
        if not lo < hi:
            raise RovlibError(f"distance_range must be (low, high) with low < high, "
                              f"got {distance_range!r}")
        self.distance_range = (lo, hi)
        d0 = require_positive("distance0", distance0)
        self.gravity = require_positive("gravity", gravity)
        self.accel_noise_density = require_non_negative("accel_noise_density", accel_noise_density)
        self.attitude_noise_std = require_non_negative("attitude_noise_std", attitude_noise_std)
        self.accel_bias_walk = require_non_negative("accel_bias_walk", accel_bias_walk)
        self.distance_walk = require_non_negative("distance_walk", distance_walk)
        self.unit_velocity_std = require_positive("unit_velocity_std", unit_velocity_std)
        self.relative_velocity_std = require_non_negative("relative_velocity_std",
                                                          relative_velocity_std)
        self.converged_ratio = require_positive("converged_ratio", converged_ratio)
        self.min_motion_snr = require_non_negative("min_motion_snr", min_motion_snr)
        self.x = np.zeros(N_STATE)
        self.x[V] = finite_array("velocity0", velocity0, (3,))
        self.x[D] = d0
        self.P = np.diag([require_positive("velocity_std0", velocity_std0) ** 2] * 3
                         + [require_positive("distance_std0", distance_std0) ** 2]
                         + [require_positive("accel_bias_std0", accel_bias_std0) ** 2] * 3)
        self._last: InertialSample | None = None
        self._flag = ""  # a guard's reason, kept through the frame interval it happened in
        self._new_interval = False
        self._reset_interval()

    # -- outputs ----------------------------------------------------------------------------
    @property
    def time(self) -> float | None:
        return None if self._last is None else self._last.time

    @property
    def distance(self) -> float:
        return float(self.x[D])

    @property
    def distance_std(self) -> float:
        return math.sqrt(max(self.P[D, D], 0.0))

    @property
    def velocity(self) -> np.ndarray:
        return self.x[V].copy()

    @property
    def velocity_std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.P)[V], 0.0))

    @property
    def accel_bias(self) -> np.ndarray:
        return self.x[B].copy()

    @property
    def reason(self) -> str:
        """Why the estimate is not ``ok`` ("ok" when it is)."""
        if self._last is None:
            return "no inertial samples yet"
        if self._flag:
            return self._flag
        ratio = self.distance_std / self.distance
        if ratio >= self.converged_ratio:
            return (f"distance not observable yet: sigma_D/D = {ratio:.3f} >= "
                    f"{self.converged_ratio:g} (D is seen only while the camera moves)")
        return "ok"

    @property
    def ok(self) -> bool:
        return self.reason == "ok"

    converged = ok

    def estimate(self) -> ScaleEstimate:
        return ScaleEstimate(time=self.time,
                             distance=self.distance, distance_std=self.distance_std,
                             velocity=self.velocity, velocity_std=self.velocity_std,
                             accel_bias=self.accel_bias, ok=self.ok, reason=self.reason)

    # -- prediction -------------------------------------------------------------------------
    def propagate(self, sample: InertialSample) -> None:
        """Integrate the state from the previous sample's time to this one's (see the model)."""
        sample = _checked(sample)
        if self._new_interval:
            self._flag, self._new_interval = "", False
        last = self._last
        if last is not None and sample.time < last.time:
            raise RovlibError(f"inertial sample time {sample.time!r} s is before the previous "
                              f"sample at {last.time!r} s")
        self._last = sample
        if last is None or sample.time == last.time:
            return
        dt = sample.time - last.time
        f, w = last.specific_force, last.angular_rate  # zero-order hold of the earlier sample
        d = down_in_body(last.roll, last.pitch)
        v, dist, bias = self.x[V], self.x[D], self.x[B]
        F = np.zeros((N_STATE, N_STATE))
        F[V, V] = -skew(w)
        F[V, B] = -np.eye(3)
        xdot = np.zeros(N_STATE)
        xdot[V] = f + self.gravity * d - bias - np.cross(w, v)
        axis_down = float(d @ self.axis)
        if axis_down >= MIN_AXIS_DOWN:
            turning = float(d @ np.cross(w, self.axis))
            xdot[D] = -(float(d @ (v + np.cross(w, self.lever))) + dist * turning) / axis_down
            F[D, V] = -d / axis_down
            F[D, D] = -turning / axis_down
        else:
            self._flag = (f"optical axis {math.degrees(math.acos(min(axis_down, 1.0))):.0f} deg "
                          "off vertical: distance held")
        Phi = np.eye(N_STATE) + F * dt
        # accelerometer white noise, plus the AHRS error leaking gravity (white per sample)
        q_v = (self.accel_noise_density ** 2 * dt
               + (self.gravity * self.attitude_noise_std * dt) ** 2)
        Q = np.diag([q_v] * 3 + [self.distance_walk ** 2 * dt]
                    + [self.accel_bias_walk ** 2 * dt] * 3)
        x_new = self.x + xdot * dt
        P_new = Phi @ self.P @ Phi.T + Q
        if not self._accept(x_new, P_new):
            return
        # trapezoidal means over the frame interval, for the mean-velocity correction
        self._sum_t += dt
        self._sum_v += 0.5 * (v + x_new[V]) * dt
        self._sum_lever += np.cross(w, self.lever) * dt
        self._clamp()

    # -- correction -------------------------------------------------------------------------
    def update(self, v_unit=None) -> ScaleEstimate:
        """Close a frame: correct with v_unit (3,), the camera's mean velocity over the interval
        since the previous update at unit axis distance (OpenCV camera axes, 1/s), or only
        predict when it is None."""
        if v_unit is not None and self._last is not None:
            self._correct(self.R_bc @ finite_array("v_unit", v_unit, (3,)))
        elif v_unit is not None:
            finite_array("v_unit", v_unit, (3,))
        self._reset_interval()
        self._clamp()
        self._new_interval = True  # the next sample starts a new interval and clears the flags
        return self.estimate()

    def step(self, samples, v_unit=None) -> ScaleEstimate:
        """Propagate with a frame's inertial ``samples`` (oldest first), then :meth:`update`."""
        for sample in samples:
            self.propagate(sample)
        return self.update(v_unit)

    def _correct(self, m: np.ndarray) -> None:
        v, dist = self.x[V], self.x[D]
        if self._sum_t > 0.0:
            offset = v - self._sum_v / self._sum_t
            lever = self._sum_lever / self._sum_t
        else:
            offset = np.zeros(3)
            lever = np.cross(self._last.angular_rate, self.lever)
        camera = v - offset + lever  # mean camera velocity in body axes, m/s
        sigma = self.relative_velocity_std * float(np.linalg.norm(m)) + self.unit_velocity_std
        H = np.zeros((3, N_STATE))
        H[:, V] = np.eye(3) / dist
        if float(np.linalg.norm(m)) >= self.min_motion_snr * self.unit_velocity_std:
            # only a visible motion says anything about D: below, v̂ (the linearisation point
            # of ∂h/∂D) is noise and the EKF would gain a confidence in D it does not have
            H[:, D] = -camera / dist ** 2
        S = H @ self.P @ H.T + sigma ** 2 * np.eye(3)
        K = np.linalg.solve(S, H @ self.P).T  # P Hᵀ S⁻¹ (S and P symmetric)
        x_new = self.x + K @ (m - camera / dist)
        A = np.eye(N_STATE) - K @ H
        P_new = A @ self.P @ A.T + sigma ** 2 * K @ K.T  # Joseph form: stays symmetric PSD
        self._accept(x_new, 0.5 * (P_new + P_new.T))

    # -- guards -----------------------------------------------------------------------------
    def _accept(self, x_new: np.ndarray, P_new: np.ndarray) -> bool:
        if not (np.all(np.isfinite(x_new)) and np.all(np.isfinite(P_new))):
            self._flag = "numerical failure: step refused, previous state kept"
            return False
        self.x, self.P = x_new, P_new
        return True

    def _clamp(self) -> None:
        lo, hi = self.distance_range
        if not lo <= self.x[D] <= hi:
            self._flag = (f"distance {self.x[D]:.3f} m outside [{lo:g}, {hi:g}] m: clamped")
            self.x[D] = min(max(self.x[D], lo), hi)

    def _reset_interval(self) -> None:
        self._sum_t = 0.0
        self._sum_v = np.zeros(3)
        self._sum_lever = np.zeros(3)


def _checked(sample) -> InertialSample:
    if not isinstance(sample, InertialSample):
        raise RovlibError(f"inertial sample must be an InertialSample, got {type(sample).__name__}")
    as_finite("inertial sample time", sample.time)
    finite_array("inertial sample specific_force", sample.specific_force, (3,))
    finite_array("inertial sample angular_rate", sample.angular_rate, (3,))
    as_finite("inertial sample roll", sample.roll)
    as_finite("inertial sample pitch", sample.pitch)
    return sample


__all__ = ["ScaleEstimate", "ScaleFilter", "down_in_body"]
