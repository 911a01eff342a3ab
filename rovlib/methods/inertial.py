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

State x = [u (3), ℓ, b_a (3)]: the body velocity at unit axis distance u = v_b / D (SNAME axes,
1/s), the log distance ℓ = ln(D / 1 m), the accelerometer bias (m/s²). What the camera measures,
u, is in the state itself, so the measurement is linear in it (below) and the scale's uncertainty
σ_ℓ is σ_D / D, the convergence test, directly; D = e^ℓ is never 0 or negative. With d = Rᵀ e_z =
(−sθ, sφ cθ, cφ cθ) the down direction in body axes (from AHRS roll φ and pitch θ; yaw is not
needed), c = R_bc e_z the optical axis and r the lever arm of the left camera in body axes
(``rovlib.calibration.rig.Mount``), f and ω the accelerometer and gyro readings, a = f + g d − b_a
the body acceleration the accelerometer measures (f = v̇ + ω×v − Rᵀg_n + b_a) and ρ = 1/D:

    u̇ = ρ a − ω × u − u ℓ̇
    ℓ̇ = −[d·u + ρ d·(ω × r) + d·(ω × c)] / (d·c)                  (flat horizontal bottom)
    ḃ_a = random walk.

The first line is v̇_b = a − ω × v_b divided by D; the second is Ḋ / D with D = h / a_z, h the
camera's height above the bottom and a_z = d·c the NED z component of the optical axis: ḣ =
−d·(v_b + ω × r) (the camera's vertical velocity) and ȧ_z = d·(ω × c) (the axis turning with the
body). Each interval between two IMU samples is integrated by one Euler step with the earlier
sample held (zero-order hold; at 100 Hz the error is far below the noise), with Φ = I + F Δt from
the Jacobian F.

Measurement, once per frame: the front end's camera twist at unit axis distance, v_unit (OpenCV
camera axes), the camera's mean velocity over the frame interval divided by D at the frame. In
body axes m = R_bc v_unit, and

    m = ū + ρ mean(ω × r) + n,    ū = u − c_u,

with c_u = û − mean(û) over the interval since the previous ``update``, from the filter's own
propagated u, held fixed in the Jacobian: this removes the lag of a mean twist against an
instantaneous velocity (a Δt / 2: 10 mm/s, 3 % of 0.3 m/s, at 0.1 m/s² and 5 Hz). The visual
noise n is the monocular front end's as measured against the simulator's truth (rendered pool
flights; ``VISUAL_NOISE``): σ = ``relative_velocity_std`` |m| along the motion (2.6–3.4 %
measured: the scale of the twist is its least certain part), ``cross_velocity_std`` |m| across
it (1.6 % measured sideways, 0.4 % along the optical axis), both growing beyond
``velocity_range`` (1/s, where the front end starts to fail), and ``unit_velocity_std`` (1/s at
unit distance) in every direction (0.004 measured at rest). A measurement whose NIS exceeds
``innovation_gate`` (χ²₃ at 0.999) is refused as the front end's gross failure (``rejected``).

Why this form, and the scale's gate (``min_accel_snr``). D is seen only through accelerations:
the vision measures u, the accelerometer a, and u̇ = a / D. The information on D enters through
the Jacobian ∂u̇/∂ℓ = −ρ a, evaluated at the *measured* a. That is the errors-in-variables trap of
monocular scale estimation: the noise ε of the accelerometer's velocity change A = ∫a dt over a
frame interval is in the regressor −ρA and in the next innovation (−ρε) alike, so every interval
moves ℓ by about ρ² P_ℓℓ ε²/S > 0 on average, and at constant speed, where A is all noise, D only
drifts upwards while P_ℓℓ shrinks. Measured by Monte Carlo (tests/test_inertial.py, 10 flights
told the simulated unit's noise): with that coupling always on, the average NEES of ℓ is 11.7
over the last 5 s of 20 s of constant surge (its 95 % upper bound 2.05), ℓ 0.21 high on average
at the end. The cure is the one the earlier hover gate applied to motion: only a
measured velocity change above its own noise informs the scale. Per frame interval and axis, A_i
enters the coupling only when |A_i| > ``min_accel_snr`` σ_A, σ_A the filter's own model of that
noise (the accelerometer and the AHRS below, over the interval); below it the interval changes u
but not what the filter knows of ℓ. The drift that remains where the gate passes is at most
ε²/A² of a kept interval: 1/16 at the gate with the noise model exact, less with the datasheet
model (larger than the simulated unit's). The coupling of an interval, G = I − ρ A e_u e_ℓᵀ,
is applied to P once the interval closes (to first order what the per-sample Jacobian does).

Consistency, against the truth (tests/test_inertial.py: Monte Carlo over 10 seeded flights of
20 s, 95 % chi-square bounds [0.32, 2.05]): told the simulated unit's own noise, the average NEES
of ℓ is 1.03 at constant speed, 1.19 swinging the speed and 1.35 turning while heaving, within
its bounds at 99, 99 and 100 % of the frames. Told the datasheet noise (the default; the AHRS's
1° is twice the simulated 0.5°), 0.62 swinging the speed: σ_D covers the error with room to
spare, and this margin is what the datasheet's AHRS costs. At constant speed the scale is hardly
observable (told the unit's noise, σ_D / D 6.9 % median; 2.7 % swinging). Swinging the speed
(the loop's ``Excitation``, ``rovlib.live.piloting``) with the datasheet model brings it to
3.9 % (median from 10 s on). Told the unit's noise, the NIS of the update is under its 3 dof,
2.3–2.4: the mean velocity over an interval varies less than its end, which the update takes as
its variance.

Assumptions and approximations: the bottom is flat and horizontal (the distance's random walk,
``distance_walk``, is the allowance for one that is not quite); the frame is taken at the time of
the last IMU sample before ``update`` (no camera-IMU delay); the IMU sits at the body origin; gyro
bias is not estimated (it enters only through ω × u and the lever arm, < 1 mm/s at 0.2 °/s); AHRS
roll/pitch errors are white (they leak g·δφ into the horizontal acceleration, modelled as process
noise); the front end's scale refers to D at the end of its frame interval (measured: the ratio
of its twist to the truth over D at the end is 1.000 ± 0.001).

Observability, the honest weakness: D is seen only while the camera accelerates relative to the
bottom; at hover or constant speed the gate keeps the interval from informing it and σ_D grows
with the distance random walk; ``ok`` then turns False with the reason. The paper's stereo method
measures D from every frame. The other weakness is the AHRS: its white roll/pitch error δ leaks
g δ into the horizontal acceleration (0.17 m/s² per sample at 1°), a velocity random walk of
17 mm/s/√s, which limits how well a few seconds of motion fix D. A tightly coupled VIO estimates
attitude in its state instead.

Guards: non-finite samples or v_unit raise RovlibError naming the field; D is clamped to
``distance_range`` (and ``ok`` is False with the reason) so it can never reach 0 or run away; a
step that would produce a non-finite state is refused and the previous state kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from rovlib.estimation import imu_noise
from rovlib.core.errors import (RovlibError, as_finite, finite_array, require_non_negative,
                           require_positive)
from rovlib.core.kinematics import skew
from rovlib.core.measurements import InertialSample
from rovlib.calibration.rig import Mount

U, L, B = slice(0, 3), 3, slice(4, 7)  # state layout: unit velocity, log distance, bias
# The filter's own noise model, from datasheets, not the simulated sensor's: a filter tuned with the
# world's exact noise is flattered (notebook 07 shows what a mismatch does). The accelerometer's is
# the unit's datasheet, rovlib.estimation.imu_noise.DATASHEET (the ICM-20602 of a BlueROV2's Navigator), the
# same numbers ORB-SLAM3's monocular-inertial column is given; the loop passes the run's own
# (``LoopSettings.imu_noise``).
STANDARD_GRAVITY = imu_noise.STANDARD_GRAVITY  # m/s² (the local g differs by < 0.3 %)
ACCEL_NOISE_DENSITY = imu_noise.DATASHEET.accel_noise_density  # m/s²/√Hz: 100 µg/√Hz
ATTITUDE_NOISE_STD = math.radians(1.0)  # rad: a MEMS AHRS datasheet's dynamic roll/pitch accuracy
ACCEL_BIAS_WALK = imu_noise.DATASHEET.accel_bias_walk  # m/s²/√s (rovlib.estimation.imu_noise: assumed)
# The monocular front end's noise on v_unit (module docstring): along the motion, across it (both
# relative to |v_unit|) and a floor (1/s). Measured on four rendered 60 s pool flights at 0.2 m/s,
# 0.4 m (1200 intervals of rovlib.methods.mono on the descriptor front end against the rendered
# truth): along 2.6-3.4 %, across 1.6 % (sideways) and 0.4 % (the optical axis), 0.004-0.005 1/s
# below 0.05 1/s; the model's numbers cover each.
VISUAL_NOISE = {"relative_velocity_std": 0.028, "cross_velocity_std": 0.012,
                "unit_velocity_std": 0.004, "velocity_range": 1.0}
# Beyond about 1 /s (0.2 m/s at 0.2 m) the front end fails by degrees: along-track 2.8 % of |v_unit|
# up to 0.9 /s, 4.8 % at 1.0, 9 % at 1.25 (18 % of the twists gross failures), 14 % at 1.7 (44 %);
# measured on 28 rendered flights (8400 intervals). The relative terms grow by (1 + (|m| / range)⁴),
# which covers the core of each (the gross failures are the innovation gate's).
# D's random walk: how fast the distance may change beyond what the vertical velocity explains (a
# bottom not quite flat: 15 mm over a minute). The mono front end assumes a flat bottom too.
DISTANCE_WALK = 0.002  # m/√s
# Only an interval's velocity change above this many of its own σ informs the scale (docstring)
MIN_ACCEL_SNR = 4.0
# A visual measurement whose NIS (3 dof) exceeds this is refused as an outlier: 1 in 1000 of the
# consistent ones. The mono front end's gross failures (a twist pointing backwards at 0.45 m/s,
# matches across a repeat of the texture) are NIS in the thousands.
INNOVATION_GATE = float(stats.chi2.ppf(0.999, 3))
# "converged": σ_D / D below this. 5 % of D is 20 mm at the envelope's 0.4 m, the paper's own
# bound on the error of the pressure sensor (§3), which holds the depth while the distance is
# not valid (rovlib.live.loop): a distance reported from here on is no worse than that fallback.
CONVERGED_RATIO = 0.05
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
    distance_std: float  # m (first order: D σ_ℓ)
    velocity: np.ndarray  # m/s, body axes (3,)
    velocity_std: np.ndarray  # m/s (3,)
    accel_bias: np.ndarray  # m/s² (3,)
    ok: bool
    reason: str


class ScaleFilter:
    """EKF for the axis distance D (the monocular scale) and the body velocity at unit distance;
    module docstring.

    Feed every :class:`~rovlib.core.measurements.InertialSample` to :meth:`propagate` (or a frame's worth
    to :meth:`step`), then call :meth:`update` once per frame with the front end's v_unit, or
    with None when the frame gave no visual measurement (the filter then only predicts).

    Prior: D = ``distance0`` ± ``distance_std0``, v_b = ``velocity0`` ± ``velocity_std0``,
    b_a = 0 ± ``accel_bias_std0``. Process noise: the IMU's ``accel_noise_density`` and
    ``accel_bias_walk`` and the AHRS's ``attitude_noise_std`` (defaults: the datasheet values
    above, not the simulator's), and a ``distance_walk`` (m/√s) for a bottom that is not quite
    flat. Visual noise on m (1/s): ``relative_velocity_std`` |m| along the motion,
    ``cross_velocity_std`` |m| across it (both growing beyond ``velocity_range``, 1/s: where the
    front end fails), ``unit_velocity_std`` in every direction. An interval's velocity change
    informs the scale only above ``min_accel_snr`` of its noise; a visual measurement whose NIS
    exceeds ``innovation_gate`` is refused (``rejected`` says so). ``ok`` needs σ_D / D <
    ``converged_ratio`` and no guard having fired in the last interval.
    """

    def __init__(self, mount: Mount = Mount(), *, distance0: float = 0.5,
                 distance_std0: float = 0.3, velocity0=(0.0, 0.0, 0.0),
                 velocity_std0: float = 0.05, accel_bias_std0: float = 0.05,
                 accel_noise_density: float = ACCEL_NOISE_DENSITY,
                 attitude_noise_std: float = ATTITUDE_NOISE_STD,
                 accel_bias_walk: float = ACCEL_BIAS_WALK, distance_walk: float = DISTANCE_WALK,
                 unit_velocity_std: float = VISUAL_NOISE["unit_velocity_std"],
                 relative_velocity_std: float = VISUAL_NOISE["relative_velocity_std"],
                 cross_velocity_std: float = VISUAL_NOISE["cross_velocity_std"],
                 velocity_range: float = VISUAL_NOISE["velocity_range"],
                 distance_range: tuple[float, float] = (0.05, 5.0),
                 converged_ratio: float = CONVERGED_RATIO, min_accel_snr: float = MIN_ACCEL_SNR,
                 innovation_gate: float = INNOVATION_GATE, gravity: float = STANDARD_GRAVITY):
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
        self.cross_velocity_std = require_non_negative("cross_velocity_std", cross_velocity_std)
        self.velocity_range = require_positive("velocity_range", velocity_range)
        self.converged_ratio = require_positive("converged_ratio", converged_ratio)
        self.min_accel_snr = require_non_negative("min_accel_snr", min_accel_snr)
        self.innovation_gate = require_positive("innovation_gate", innovation_gate)
        v0 = finite_array("velocity0", velocity0, (3,))
        sv, sd = (require_positive("velocity_std0", velocity_std0),
                  require_positive("distance_std0", distance_std0))
        self.x = np.zeros(N_STATE)
        self.x[U], self.x[L] = v0 / d0, math.log(d0)
        # the prior on (v, D) carried to (u, ℓ) by the Jacobian of u = v / D, ℓ = ln D
        J = np.zeros((4, 4))
        J[U, U], J[U, L], J[L, L] = np.eye(3) / d0, -v0 / d0 ** 2, 1.0 / d0
        self.P = np.zeros((N_STATE, N_STATE))
        self.P[:4, :4] = J @ np.diag([sv ** 2] * 3 + [sd ** 2]) @ J.T
        self.P[B, B] = np.eye(3) * require_positive("accel_bias_std0", accel_bias_std0) ** 2
        self._last: InertialSample | None = None
        self._flag = ""  # a guard's reason, kept through the frame interval it happened in
        self._new_interval = False
        self.innovation: tuple[np.ndarray, np.ndarray] | None = None  # (r, S) of the last update
        self.rejected = ""  # why the last update's visual measurement was refused, or ""
        self._reset_interval()

    # -- outputs ----------------------------------------------------------------------------
    @property
    def time(self) -> float | None:
        return None if self._last is None else self._last.time

    @property
    def distance(self) -> float:
        return math.exp(self.x[L])

    @property
    def relative_distance_std(self) -> float:
        """σ_ℓ = σ_D / D (to first order): the convergence test's ratio."""
        return math.sqrt(max(self.P[L, L], 0.0))

    @property
    def distance_std(self) -> float:
        return self.distance * self.relative_distance_std

    @property
    def velocity(self) -> np.ndarray:
        return self.distance * self.x[U]

    def velocity_covariance(self) -> np.ndarray:
        """Of v_b = D u (m/s)², to first order in (u, ℓ)."""
        J = np.zeros((3, N_STATE))
        J[:, U], J[:, L] = self.distance * np.eye(3), self.velocity
        return J @ self.P @ J.T

    @property
    def velocity_std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.velocity_covariance()), 0.0))

    @property
    def accel_bias(self) -> np.ndarray:
        return self.x[B].copy()

    @property
    def guard(self) -> str:
        """The reason a guard fired in the last interval (clamped, refused, axis off vertical),
        or "": a fault, unlike a scale that has not converged yet."""
        return self._flag

    @property
    def reason(self) -> str:
        """Why the estimate is not ``ok`` ("ok" when it is)."""
        if self._last is None:
            return "no inertial samples yet"
        if self._flag:
            return self._flag
        ratio = self.relative_distance_std
        if ratio >= self.converged_ratio:
            return (f"distance not observable yet: sigma_D/D = {ratio:.3f} >= "
                    f"{self.converged_ratio:g} (D is seen only while the camera accelerates)")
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

    def visual_noise(self, m: np.ndarray) -> np.ndarray:
        """The covariance (1/s)² of the front end's noise on a unit-distance velocity ``m`` (any
        axes: the model is along and across m): the measurement noise R of the update."""
        m = np.asarray(m, float)
        speed = float(np.linalg.norm(m))
        along = np.outer(m, m) / speed ** 2 if speed > 0 else np.zeros((3, 3))
        relative = speed * (1.0 + (speed / self.velocity_range) ** 4)  # (VISUAL_NOISE)
        return ((self.relative_velocity_std * relative) ** 2 * along
                + (self.cross_velocity_std * relative) ** 2 * (np.eye(3) - along)
                + self.unit_velocity_std ** 2 * np.eye(3))

    def scaled_velocity_covariance(self, v_unit) -> np.ndarray:
        """The covariance (m/s)² of D v_unit, the front end's twist scaled by the filter's D (in
        v_unit's own axes): D² (v_unit v_unitᵀ σ_ℓ² + R(v_unit)), the scale's error and the
        front end's own (the two are independent to first order)."""
        v = finite_array("v_unit", v_unit, (3,))
        return self.distance ** 2 * (np.outer(v, v) * self.P[L, L] + self.visual_noise(v))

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
        u, bias = self.x[U], self.x[B]
        rho = math.exp(-self.x[L])
        accel = f + self.gravity * d - bias  # a: the body acceleration before ω × v
        W = skew(w)  # ω × (np.cross costs some ten times as much, 100 times a second)
        lever = W @ self.lever
        F = np.zeros((N_STATE, N_STATE))
        F[U, U] = -W
        F[U, B] = -rho * np.eye(3)
        xdot = np.zeros(N_STATE)
        xdot[U] = rho * accel - W @ u
        axis_down = float(d @ self.axis)
        if axis_down >= MIN_AXIS_DOWN:
            ldot = -(float(d @ u) + rho * float(d @ lever) + float(d @ (W @ self.axis))) \
                / axis_down
            dldot_dl = rho * float(d @ lever) / axis_down
            xdot[U] -= u * ldot
            xdot[L] = ldot
            F[U, U] += -ldot * np.eye(3) + np.outer(u, d) / axis_down
            F[U, L] = -u * dldot_dl  # the −ρ a part is the interval's gated coupling (update)
            F[L, U] = -d / axis_down
            F[L, L] = dldot_dl
        else:
            self._flag = (f"optical axis {math.degrees(math.acos(min(axis_down, 1.0))):.0f} deg "
                          "off vertical: distance held")
        Phi = np.eye(N_STATE) + F * dt
        # accelerometer white noise, plus the AHRS error leaking gravity (white per sample), in
        # metric velocity; u = v / D carries it divided by D
        q_v = (self.accel_noise_density ** 2 * dt
               + (self.gravity * self.attitude_noise_std * dt) ** 2)
        Q = np.diag([q_v * rho ** 2] * 3 + [(self.distance_walk * rho) ** 2 * dt]
                    + [self.accel_bias_walk ** 2 * dt] * 3)
        x_new = self.x + xdot * dt
        P_new = Phi @ self.P @ Phi.T + Q
        if not self._accept(x_new, P_new):
            return
        # over the frame interval: trapezoidal means for the mean-velocity correction, and the
        # accelerometer's velocity change with its modelled noise for the scale's coupling
        self._sum_t += dt
        self._sum_u += 0.5 * (u + x_new[U]) * dt
        self._sum_lever += lever * dt
        self._velocity_change += accel * dt
        self._velocity_change_var += q_v
        self._clamp()

    # -- correction -------------------------------------------------------------------------
    def update(self, v_unit=None) -> ScaleEstimate:
        """Close a frame: correct with v_unit (3,), the camera's mean velocity over the interval
        since the previous update at unit axis distance (OpenCV camera axes, 1/s), or only
        predict when it is None."""
        m = None if v_unit is None else finite_array("v_unit", v_unit, (3,))
        self._couple_scale()
        self.innovation, self.rejected = None, ""
        if m is not None and self._last is not None:
            self._correct(self.R_bc @ m)
        self._reset_interval()
        self._clamp()
        self._new_interval = True  # the next sample starts a new interval and clears the flags
        return self.estimate()

    def step(self, samples, v_unit=None) -> ScaleEstimate:
        """Propagate with a frame's inertial ``samples`` (oldest first), then :meth:`update`."""
        for sample in samples:
            self.propagate(sample)
        return self.update(v_unit)

    def _couple_scale(self) -> None:
        """The interval's ∂u/∂ℓ = −ρ A, on the axes where the accelerometer's velocity change A
        stands above ``min_accel_snr`` of its own noise (module docstring: below it, A is noise,
        and noise in the regressor would drift D upwards)."""
        if self._sum_t <= 0.0 or self._flag:
            return
        change = self._velocity_change
        noise = math.sqrt(self._velocity_change_var)
        kept = np.where(np.abs(change) > self.min_accel_snr * noise, change, 0.0)
        if not kept.any():
            return
        G = np.eye(N_STATE)
        G[U, L] = -math.exp(-self.x[L]) * kept
        self._accept(self.x, G @ self.P @ G.T)

    def _correct(self, m: np.ndarray) -> None:
        u, rho = self.x[U], math.exp(-self.x[L])
        if self._sum_t > 0.0:
            mean_u = self._sum_u / self._sum_t
            lever = self._sum_lever / self._sum_t
        else:
            mean_u = u
            lever = skew(self._last.angular_rate) @ self.lever
        H = np.zeros((3, N_STATE))
        H[:, U] = np.eye(3)  # ū = u − c_u, c_u held fixed
        H[:, L] = -rho * lever
        R = self.visual_noise(m)
        S = H @ self.P @ H.T + R
        K = np.linalg.solve(S, H @ self.P).T  # P Hᵀ S⁻¹ (S and P symmetric)
        residual = m - (mean_u + rho * lever)
        nis = float(residual @ np.linalg.solve(S, residual))
        self.innovation = (residual, S)
        if not nis <= self.innovation_gate:
            self.rejected = (f"visual velocity refused: NIS {nis:.0f} > {self.innovation_gate:.1f}"
                             " (inconsistent with the inertial prediction)")
            return
        x_new = self.x + K @ residual
        A = np.eye(N_STATE) - K @ H
        P_new = A @ self.P @ A.T + K @ R @ K.T  # Joseph form: stays symmetric PSD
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
        if not math.log(lo) <= self.x[L] <= math.log(hi):
            self._flag = (f"distance {self.distance:.3f} m outside [{lo:g}, {hi:g}] m: clamped")
            clamped = min(max(self.x[L], math.log(lo)), math.log(hi))
            # the velocity v = D u is kept: u rescaled with D (else u, carrying the whole of
            # v / D, grows without bound while D stays at its limit)
            factor = math.exp(self.x[L] - clamped)
            J = np.eye(N_STATE)
            J[U, U] = factor * np.eye(3)
            J[U, L] = factor * self.x[U]
            self.x[U] *= factor
            self.x[L] = clamped
            self.P = J @ self.P @ J.T

    def _reset_interval(self) -> None:
        self._sum_t = 0.0
        self._sum_u = np.zeros(3)
        self._sum_lever = np.zeros(3)
        self._velocity_change = np.zeros(3)
        self._velocity_change_var = 0.0


def _checked(sample) -> InertialSample:
    if not isinstance(sample, InertialSample):
        raise RovlibError(f"inertial sample must be an InertialSample, got {type(sample).__name__}")
    as_finite("inertial sample time", sample.time)
    finite_array("inertial sample specific_force", sample.specific_force, (3,))
    finite_array("inertial sample angular_rate", sample.angular_rate, (3,))
    as_finite("inertial sample roll", sample.roll)
    as_finite("inertial sample pitch", sample.pitch)
    return sample


__all__ = ["CONVERGED_RATIO", "ScaleEstimate", "ScaleFilter", "VISUAL_NOISE", "down_in_body"]
