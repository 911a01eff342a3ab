"""The vehicle's own sensors, sampled from the true state: compass, IMU attitude, pressure depth,
and a strapdown inertial unit (accelerometer and gyro) for visual-inertial baselines.

Hożyń & Żak (2021) fly a VideoRay Pro 4 whose heading comes from a 3-axis compass, roll and pitch
from an ADXL330 accelerometer (§3), and whose built-in pressure sensor read depth with an error
"less than 20 millimetres" (§3). Each sensor here runs at its own rate: :meth:`read` is called with
the simulation time and the true state (η, ν) as often as one likes, takes a new sample only when
one is due (every 1/rate seconds on a fixed grid from the first call; a sample is taken at the first
call at or after each due time) and returns the latest sample with the time it was taken (one of
the sample types of ``rovlib.core.measurements``, which a real vehicle's adapter delivers too).

Measurement models (additive Gaussian noise from a seeded ``numpy.random.Generator``, constant
bias):

* compass: ψ_m = wrap(ψ + b_ψ + n_ψ) into [0, 2π);
* IMU: φ_m = φ + n_φ, θ_m = θ + n_θ, r_m = r + b_r + n_r (body yaw rate, rad/s);
* depth: z_m = z + b_z + n_z, with σ_z = 20 mm / 3 by default, so that 99.7 % of readings are
  within the paper's ±20 mm.

Default rates and the compass and IMU noise levels are assumptions (typical of low-cost MEMS parts
on inspection-class ROVs), stated next to each default.

Inertial unit (:class:`InertialUnit`, at the body origin CO, body axes). It needs the body
acceleration ν̇ as well as (η, ν), so its ``read`` takes ``nu_dot`` (the caller passes a finite
difference over the physics step). With R = R_zyx(φ, θ, ψ) (body to NED) and g_n = (0, 0, g):

* accelerometer (specific force): f_m = v̇ + ω × v − Rᵀ g_n + b_a + n_a (at rest f = (0, 0, −g));
* gyro: ω_m = ω + b_g + n_g;
* roll and pitch from the unit's AHRS as :class:`Imu` gives them: φ_m = φ + n_φ, θ_m = θ + n_θ.

The white noises n_a, n_g have the densities N_a, N_g (Allan convention, the Allan deviation at
τ = 1 s; per sample σ = N √rate, as Kalibr and the EuRoC data set define them: Burri et al.,
"The EuRoC micro aerial vehicle datasets", IJRR 35(10), 2016). Each bias is drawn once per run
(turn-on bias, σ_b0, from the seeded Generator) and then walks: b ← b + K √Δt n between samples
Δt apart (bias random walk K). An IMU away from CO would also feel ω̇ × r + ω × (ω × r); this one
sits at CO. Defaults (per axis):

* N_a = 280 µg/√Hz: the ADXL330 datasheet's X/Y noise density (Analog Devices, ADXL330 Rev. A,
  2007; Z is 350 µg/√Hz), the accelerometer of the paper's vehicle (§3);
* N_g = 0.03 °/s/√Hz: a typical low-cost MEMS gyro of the time, between the InvenSense
  MPU-6050 (0.005 °/s/√Hz) and the Analog Devices ADXRS610 (0.05 °/s/√Hz) datasheets;
* σ_b0 = 0.03 m/s² (3 mg) and 0.2 °/s: assumed residual turn-on biases after the usual
  calibration (the raw ADXL330 zero-g offset is up to ±150 mg; raw MEMS gyro nulls are °/s);
* K_a = 1e-3 m/s²/√s, K_g = 2e-5 rad/s/√s: assumed, of the order of the EuRoC ADIS16448 model
  (3e-3 and 1.9e-5) — a cheaper part drifts no less;
* 100 Hz; roll and pitch σ = 0.5° as :class:`Imu`.
"""

from __future__ import annotations

import math

import numpy as np

from rovlib.core.errors import (RovlibError, as_finite, finite_array, require_non_negative,
                           require_positive)
from rovlib.core.kinematics import rotation_matrix
from rovlib.core.measurements import CompassSample, DepthSample, ImuSample, InertialSample

TWO_PI = 2.0 * math.pi
GRAVITY = 9.81  # m/s², g_n = (0, 0, g) in NED

# InertialUnit defaults (module docstring for the sources)
ACCEL_NOISE_DENSITY = 280e-6 * GRAVITY  # m/s²/√Hz, ADXL330 X/Y
GYRO_NOISE_DENSITY = math.radians(0.03)  # rad/s/√Hz
ACCEL_TURN_ON_BIAS_STD = 0.03  # m/s²
GYRO_TURN_ON_BIAS_STD = math.radians(0.2)  # rad/s
ACCEL_BIAS_WALK = 1e-3  # m/s²/√s
GYRO_BIAS_WALK = 2e-5  # rad/s/√s
ATTITUDE_NOISE_STD = math.radians(0.5)  # rad, AHRS roll and pitch, as Imu


def wrap_2pi(angle: float) -> float:
    """``angle`` wrapped into [0, 2π)."""
    wrapped = math.fmod(angle, TWO_PI)
    if wrapped < 0.0:
        wrapped += TWO_PI
    return 0.0 if wrapped >= TWO_PI else wrapped


class PeriodicSensor:
    """Base of the sensors: sampling on a fixed grid of period 1/rate from the first read."""

    def __init__(self, rate_hz: float, seed=None):
        self.rate_hz = require_positive("rate_hz", rate_hz)
        self.period = 1.0 / self.rate_hz
        self._rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self._latest = None
        self._next_due = None

    @property
    def latest(self):
        """The latest sample, or None before the first read."""
        return self._latest

    def read(self, t: float, eta, nu):
        """The latest sample at simulation time t, taking a new one from (η, ν) if it is due."""
        t = as_finite("t", t)
        if self._latest is not None and t < self._latest.time:
            raise RovlibError(f"time t = {t!r} s is before the last sample at "
                              f"{self._latest.time!r} s")
        tolerance = 1e-9 * self.period
        if self._next_due is None or t >= self._next_due - tolerance:
            eta = finite_array("eta", eta, (6,))
            nu = finite_array("nu", nu, (6,))
            self._latest = self._measure(t, eta, nu)
            due = t if self._next_due is None else self._next_due
            # the next due time on the grid strictly after t
            skipped = math.floor((t - due + tolerance) / self.period) + 1
            self._next_due = due + skipped * self.period
        return self._latest

    def _measure(self, t, eta, nu):  # pragma: no cover - abstract
        raise NotImplementedError


class Compass(PeriodicSensor):
    """Magnetic heading. Defaults (assumed): 10 Hz, σ = 1°, no bias."""

    def __init__(self, rate_hz: float = 10.0, noise_std: float = math.radians(1.0),
                 bias: float = 0.0, seed=None):
        super().__init__(rate_hz, seed)
        self.noise_std = require_non_negative("compass noise_std", noise_std)
        self.bias = as_finite("compass bias", bias)

    def _measure(self, t, eta, nu) -> CompassSample:
        psi = eta[5] + self.bias + self.noise_std * self._rng.standard_normal()
        return CompassSample(time=t, heading=wrap_2pi(psi))


class Imu(PeriodicSensor):
    """Roll, pitch and body yaw rate. Defaults (assumed): 50 Hz, σ = 0.5° on the angles,
    σ = 0.5°/s on the rate, no gyro bias."""

    def __init__(self, rate_hz: float = 50.0, angle_noise_std: float = math.radians(0.5),
                 rate_noise_std: float = math.radians(0.5), rate_bias: float = 0.0, seed=None):
        super().__init__(rate_hz, seed)
        self.angle_noise_std = require_non_negative("imu angle_noise_std", angle_noise_std)
        self.rate_noise_std = require_non_negative("imu rate_noise_std", rate_noise_std)
        self.rate_bias = as_finite("imu rate_bias", rate_bias)

    def _measure(self, t, eta, nu) -> ImuSample:
        noise = self._rng.standard_normal(3)
        return ImuSample(time=t,
                         roll=float(eta[3] + self.angle_noise_std * noise[0]),
                         pitch=float(eta[4] + self.angle_noise_std * noise[1]),
                         yaw_rate=float(nu[5] + self.rate_bias + self.rate_noise_std * noise[2]))


class InertialUnit(PeriodicSensor):
    """Accelerometer, gyro and AHRS roll/pitch at the body origin (module docstring for the model
    and the sources of the defaults).

    ``read(t, eta, nu, nu_dot)`` returns the latest sample like the other sensors; :meth:`drain`
    returns every sample taken since the previous drain (a filter needs all of them).
    ``accel_bias`` and ``gyro_bias`` are the true current biases (for tests and plots).
    """

    def __init__(self, rate_hz: float = 100.0, *,
                 accel_noise_density: float = ACCEL_NOISE_DENSITY,
                 gyro_noise_density: float = GYRO_NOISE_DENSITY,
                 accel_bias_std: float = ACCEL_TURN_ON_BIAS_STD,
                 gyro_bias_std: float = GYRO_TURN_ON_BIAS_STD,
                 accel_bias_walk: float = ACCEL_BIAS_WALK,
                 gyro_bias_walk: float = GYRO_BIAS_WALK,
                 attitude_noise_std: float = ATTITUDE_NOISE_STD,
                 gravity: float = GRAVITY, seed=None):
        super().__init__(rate_hz, seed)
        self.accel_noise_density = require_non_negative("accel_noise_density", accel_noise_density)
        self.gyro_noise_density = require_non_negative("gyro_noise_density", gyro_noise_density)
        self.accel_bias_walk = require_non_negative("accel_bias_walk", accel_bias_walk)
        self.gyro_bias_walk = require_non_negative("gyro_bias_walk", gyro_bias_walk)
        self.attitude_noise_std = require_non_negative("attitude_noise_std", attitude_noise_std)
        self.gravity = require_positive("gravity", gravity)
        # turn-on biases: one draw per run, first from the Generator so a seed fixes them
        self.accel_bias = require_non_negative("accel_bias_std", accel_bias_std) * \
            self._rng.standard_normal(3)
        self.gyro_bias = require_non_negative("gyro_bias_std", gyro_bias_std) * \
            self._rng.standard_normal(3)
        self._nu_dot = np.zeros(6)
        self._pending: list[InertialSample] = []

    @property
    def accel_noise_std(self) -> float:
        """Per-sample accelerometer noise σ = N_a √rate (m/s²)."""
        return self.accel_noise_density * math.sqrt(self.rate_hz)

    @property
    def gyro_noise_std(self) -> float:
        """Per-sample gyro noise σ = N_g √rate (rad/s)."""
        return self.gyro_noise_density * math.sqrt(self.rate_hz)

    def read(self, t: float, eta, nu, nu_dot) -> InertialSample:
        """The latest sample at time t, taking a new one from (η, ν, ν̇) if it is due."""
        self._nu_dot = finite_array("nu_dot", nu_dot, (6,))
        before = self._latest
        sample = super().read(t, eta, nu)
        if sample is not before:
            self._pending.append(sample)
        return sample

    def drain(self) -> list[InertialSample]:
        """Every sample taken since the previous call (oldest first), and forget them."""
        pending, self._pending = self._pending, []
        return pending

    def _measure(self, t, eta, nu) -> InertialSample:
        if self._latest is not None:
            # the biases walk over the time since the previous sample
            root_dt = math.sqrt(t - self._latest.time)
            self.accel_bias = self.accel_bias + \
                self.accel_bias_walk * root_dt * self._rng.standard_normal(3)
            self.gyro_bias = self.gyro_bias + \
                self.gyro_bias_walk * root_dt * self._rng.standard_normal(3)
        v, omega = nu[:3], nu[3:]
        R = rotation_matrix(eta[3], eta[4], eta[5])
        force = self._nu_dot[:3] + np.cross(omega, v) - R.T @ np.array([0.0, 0.0, self.gravity])
        noise = self._rng.standard_normal(8)
        return InertialSample(
            time=t,
            specific_force=force + self.accel_bias + self.accel_noise_std * noise[:3],
            angular_rate=omega + self.gyro_bias + self.gyro_noise_std * noise[3:6],
            roll=float(eta[3] + self.attitude_noise_std * noise[6]),
            pitch=float(eta[4] + self.attitude_noise_std * noise[7]))


class DepthSensor(PeriodicSensor):
    """Pressure depth. Defaults: 10 Hz (assumed), σ = 20 mm / 3 (the paper's "less than 20 mm"
    error read as a 3σ bound), no bias."""

    def __init__(self, rate_hz: float = 10.0, noise_std: float = 0.020 / 3.0, bias: float = 0.0,
                 seed=None):
        super().__init__(rate_hz, seed)
        self.noise_std = require_non_negative("depth noise_std", noise_std)
        self.bias = as_finite("depth bias", bias)

    def _measure(self, t, eta, nu) -> DepthSample:
        return DepthSample(time=t, depth=float(eta[2] + self.bias
                                               + self.noise_std * self._rng.standard_normal()))


__all__ = ["Compass", "DepthSensor", "GRAVITY", "Imu", "InertialUnit", "PeriodicSensor", "wrap_2pi"]
