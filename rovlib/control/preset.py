"""rovlib's controller preset, beyond the paper's three fuzzy PD controllers.

``LoopSettings(controller="rovlib")`` flies this; ``controller="paper"`` (the default) flies the
paper's controllers exactly as before (``rovlib.live.loop``). The same Table 1 and Fig. 14 map F
(``rovlib.control.fuzzy``) sits at the centre of all three controllers; what changes is what it is fed
and what is added to it:

* **Heading on a gyro-aided estimate.** The paper differences compass readings (σ = 1°) at 5 Hz,
  a derivative noise of ~7 °/s, and acts on the raw compass. Here the heading is a
  complementary filter (``HeadingEstimate``) of the gyro and the compass: the inertial unit's
  samples are integrated over each loop (``rovlib.live.piloting.gyro_heading_change``; the one
  ``ImuSample.yaw_rate`` times Δt where a vehicle gives no samples), the compass pulls the
  estimate by ``compass_gain`` of the innovation per loop (a time constant of Δt/gain), and a
  gyro-bias state integrates the innovation, so a constant gyro bias leaves no offset. The
  derivative is the gyro's rate now: ė = ṙef − ψ̇ (on the measurement, so a setpoint step gives no
  kick). A small integral removes the tether's torque, integrating only when the ramp (below)
  has arrived and the heading is within ``heading_band_deg`` of it.
* **Surge and distance: fuzzy PD + I on the filtered measurements.** The derivative is the
  backward difference of the filtered measurement, not of the error (no kick on a setpoint
  step). The Kalman filters' own rate states were tried and measured worse (lag: with perfect
  measurements at 0.2 m/s, surge oscillation 18.8 mm/s RMS and distance RMS 29 mm). An
  integral term removes the offset a PD must leave against the drag, with anti-windup: it is
  clamped to ±``integral_limit`` of the command, does not integrate while the command is
  saturated in the direction the error pushes it, nor outside a band about the setpoint
  (``distance_band_m``: conditional integration); surge's integral, beyond its band
  (``surge_band_m_s``), integrates while the error is not closing (e·ė ≥ 0), so an approach to a
  new speed winds nothing up yet an offset the PD leaves beyond the band (no feedforward, or a
  wrong one) is still removed: integrating nothing there left the VideoRay 20 mm/s slow at
  0.2 m/s without a feedforward. Given a plant model
  (``rovlib.control.vehicle_model``: the user's file, e.g. from ``rovlib identify``), surge also has a
  feedforward, the demand that holds the setpoint's speed against the model's linear and
  quadratic damping, so that the integral only trims what the model lacks (the tether) and a
  setpoint step does not wait for it; heave likewise holds the model's net buoyancy. Without a
  model there is no feedforward: the integral does it all. Its derivative factor is 1, not the
  paper's 3: with stereo vision in the loop the Kalman filter's lag at 5 Hz made 3 limit-cycle
  at ~1 Hz (docs/design.md, § Methods).
* **Ramped setpoints.** The heading setpoint the controller chases moves towards a new one at
  ``heading_ramp_deg_s`` (below the vehicle's top yaw rate), so the controller is never asked to
  stop a turn it cannot brake; the distance setpoint moves at most at ``distance_ramp_m_s`` and
  brakes at ``distance_decel_m_s2`` before the new distance (a trapezoidal velocity profile), so
  stiffer distance factors do not overshoot; each ramp's own rate enters the derivative. The IAE
  is still against the step itself.
* **Allocation.** The paper's mixer (``rovlib.control.mixing.normalised_mix``) already puts yaw first
  and cuts surge, never yaw, when the horizontal thrusters saturate, and inverts the thrust law
  exactly, so in thrust the two demands do not excite each other; what shook surge was the
  heading's limit cycle itself (with perfect surge and distance measurements, 40 s at 0.2 m/s:
  surge oscillation 4.0 mm/s RMS under the paper's controllers, 0.5 mm/s once the heading is
  quiet). ``mix`` adds an optional cap, ``yaw_share`` of the yaw capacity (default 1: none),
  that keeps surge thrust in reserve for a vehicle flown near its limits.

* **Gains from the model** (``derived_gains``). The default ``Gains`` were tuned by hand in
  the simulator on the VideoRay Pro III. With a model, each axis's gains come from its
  inertia, damping and thrust instead: the closed loop the defaults give on the VideoRay (its
  natural frequency and damping ratio, ``DESIGN``) is placed on the model's plant, so a hull
  with 60 times the yaw authority gets 60 times smaller heading gains. The bandwidths are the
  loop's (5 Hz, the Kalman filters' lag, the thrusters'), not the hull's, and stay fixed.

Units as ``rovlib.control.fuzzy``: heading in degrees, surge in m/s, distance in m; outputs are
normalised demands in [−1, 1] (heave: + = up, away from the bottom, as the paper's distance
controller; ``rovlib.live.loop`` negates it for the mixer).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rovlib.control import mixing as control, fuzzy
from rovlib.core import config
from rovlib.core.errors import RovlibError, as_finite, require_non_negative, require_positive

PRESETS = ("paper", "rovlib")


@dataclass(frozen=True)
class Gains:
    """The rovlib preset's gains (``LoopSettings.gains`` overrides any of them by name).

    ``*_scaling`` are the fuzzy map's (k_e, k_d, k_u) as ``rovlib.control.fuzzy.Preset``; ``*_ki`` the
    integral gains (command per unit error per second); ``*_integral_limit`` the integral's
    largest share of the command."""

    heading_scaling: tuple = (0.03, 0.015, 1.0)
    heading_ki: float = 0.03
    heading_integral_limit: float = 0.2
    heading_ramp_deg_s: float = 50.0
    heading_band_deg: float = 2.0  # the heading integral integrates only this close
    compass_gain: float = 0.05
    gyro_bias_gain: float = 0.015  # k_b (1/s²) of the heading estimate's gyro-bias state
    surge_scaling: tuple = (2.0, 1.0, 0.5)
    surge_ki: float = 0.5
    surge_integral_limit: float = 0.3
    surge_feedforward: bool = True
    surge_ramp_m_s2: float = 0.0  # 0: no ramp, the step itself
    surge_band_m_s: float = 0.02  # beyond this, the surge integral waits while closing
    distance_scaling: tuple = (1.75, 3.5, 1.1)
    distance_ki: float = 1.0
    distance_integral_limit: float = 0.3
    distance_ramp_m_s: float = 0.07  # 0: no ramp, the step itself
    distance_band_m: float = 0.005  # the distance integral integrates only this close
    distance_decel_m_s2: float = 0.02  # the ramp's deceleration before the setpoint
    yaw_share: float = 1.0

    def check(self) -> "Gains":
        for name in ("heading_scaling", "surge_scaling", "distance_scaling"):
            value = getattr(self, name)
            try:
                ok = len(value) == 3 and all(math.isfinite(float(v)) and float(v) > 0
                                             for v in value)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise RovlibError(f"gain {name} must be three positive factors (error, "
                                  f"derivative, output), got {value!r}")
        for name in ("heading_ki", "surge_ki", "distance_ki", "gyro_bias_gain"):
            require_non_negative(f"gain {name}", getattr(self, name))
        for name in ("heading_integral_limit", "surge_integral_limit",
                     "distance_integral_limit", "heading_ramp_deg_s", "heading_band_deg", "distance_band_m", "distance_decel_m_s2", "surge_band_m_s"):
            require_positive(f"gain {name}", getattr(self, name))
        require_non_negative("gain distance_ramp_m_s", self.distance_ramp_m_s)
        require_non_negative("gain surge_ramp_m_s2", self.surge_ramp_m_s2)
        for name in ("compass_gain", "yaw_share"):
            value = require_positive(f"gain {name}", getattr(self, name))
            if value > 1:
                raise RovlibError(f"gain {name} must be in (0, 1], got {value!r}")
        return self


def gains(overrides: dict | None) -> Gains:
    """The default ``Gains`` with ``overrides`` by name; an unknown name lists the known."""
    overrides = dict(overrides or {})
    known = Gains.__dataclass_fields__
    for name in overrides:
        if name not in known:
            raise RovlibError(f"unknown gain {name!r}; known: {', '.join(known)}")
    return replace(Gains(), **overrides).check()


#: The closed loop each axis is designed for: (natural frequency rad/s, damping ratio, third
#: term) at the loop delay ``TUNED_DELAY_S``; a slower loop (thrusters with more lag, a longer
#: period) gets ω × TUNED_DELAY_S / delay, so that the delay costs each axis the same phase at
#: its bandwidth (≈ ω·delay rad) as where the defaults were tuned. Heading and distance are PD + I on a position with the plant
#: J ẍ + D ẋ = u (J = inertia / thrust, D = damping slope / thrust, per unit demand):
#: Kp = ω² J, Kd = 2ζωJ − D, Ki = (third) · Kp. Surge is PI on a velocity with a derivative on
#: the measured rate Kd = (third) · J: Ki = ω² (J + Kd), Kp = 2ζω (J + Kd) − D, D at
#: ``DESIGN_SPEED_M_S``. The numbers are what the hand-tuned defaults give on the VideoRay Pro
#: III's parameter set, so there the rule returns the defaults (to 1 %).
DESIGN = {"heading": (4.24, 1.11, 0.77), "surge": (0.667, 1.06, 1.37),
          "distance": (0.851, 1.14, 0.40)}
DESIGN_SPEED_M_S = 0.2
#: The delay the defaults were tuned at: the VideoRay's thruster lag (0.1 s) + the 0.2 s loop.
TUNED_DELAY_S = 0.3
#: The slope of Fig. 14's map F near the origin that the conversion to scaling factors assumes
#: (F(x, 0)/x is 1.46 at 0.01, 1.21 at 0.1): only the ratio of two hulls' gains matters, as
#: long as one slope is used both ways.
FUZZY_SLOPE = 1.3
#: The fastest heading ramp the vision follows (about 10° between frames at 5 Hz).
VISION_TURN_LIMIT_DEG_S = 50.0


def derived_gains(model, dt: float = config.LOOP_PERIOD_S, overrides: dict | None = None) -> Gains:
    """The rovlib preset's gains from a plant model (``rovlib.control.vehicle_model.VehicleModel``) for
    a loop of period ``dt``: the closed loops of ``DESIGN`` placed on the model's axes (see
    ``DESIGN``), slowed for the axis's delay (thruster lag + dt), the fuzzy maps' output factors
    k_u kept, k_e, k_d and the integral gains computed; the heading ramp at 0.9 of the model's
    top yaw rate, at most ``VISION_TURN_LIMIT_DEG_S``. ``overrides`` win."""
    base = Gains()
    derived = {}
    per_degree = math.pi / 180.0
    for axis, name, unit in (("yaw", "heading", per_degree), ("heave", "distance", 1.0)):
        plant = model.axis(axis)
        thrust = 0.5 * (plant.forward + plant.reverse)
        J, D = plant.inertia / thrust, plant.slope(0.0) / thrust
        omega, zeta, integral = _design(name, plant, dt)
        # a hull damped more than the loop asks for still gets a little derivative action
        kp, kd = omega ** 2 * J, max(2 * zeta * omega * J - D, 0.1 * zeta * omega * J)
        ku = getattr(base, f"{name}_scaling")[2]
        derived[f"{name}_scaling"] = (kp * unit / (ku * FUZZY_SLOPE),
                                      kd * unit / (ku * FUZZY_SLOPE), ku)
        derived[f"{name}_ki"] = integral * kp * unit
    plant = model.surge
    J = plant.inertia / plant.forward
    D = plant.slope(DESIGN_SPEED_M_S) / plant.forward
    omega, zeta, rate = _design("surge", plant, dt)
    kd = rate * J
    kp = max(2 * zeta * omega * (J + kd) - D, 0.1 * zeta * omega * (J + kd))
    ku = base.surge_scaling[2]
    derived.update(surge_scaling=(kp / (ku * FUZZY_SLOPE), kd / (ku * FUZZY_SLOPE), ku),
                   surge_ki=omega ** 2 * (J + kd))

    derived["heading_ramp_deg_s"] = min(VISION_TURN_LIMIT_DEG_S,
                                        0.9 * math.degrees(_top_speed(model.yaw)))
    derived.update(overrides or {})
    return gains(derived)


def _design(name: str, plant, dt: float) -> tuple[float, float, float]:
    """``DESIGN[name]`` with its frequency slowed for the axis's delay (see ``DESIGN``)."""
    omega, zeta, third = DESIGN[name]
    return omega * min(1.0, TUNED_DELAY_S / (plant.lag + dt)), zeta, third


def _top_speed(plant) -> float:
    """The steady velocity at full forward demand: forward + bias = linear x + quadratic x²."""
    a, b, c = plant.quadratic, plant.linear, -(plant.forward + plant.bias)
    if a <= 0:
        return -c / b
    return (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)


class FuzzyPDI:
    """u = clip(ff + k_u·F(k_e·e, k_d·ė) + k_i·∫e dt, ±1), ė given (a measured rate).

    A missing measurement (None/NaN/inf) holds the last command for ``hold_limit`` seconds,
    then 0, as ``rovlib.control.fuzzy.FuzzyPD``; the integral is frozen meanwhile. Anti-windup: the
    integral is clamped to ±limit/k_i and does not grow while the output is saturated in the
    direction the error pushes it."""

    def __init__(self, name: str, scaling, ki: float, integral_limit: float, dt: float,
                 setpoint_range=None, hold_limit: float = fuzzy.HOLD_LIMIT_S):
        self.name = name
        self.ke, self.kd, self.ku = (float(v) for v in scaling)
        self.ki = float(ki)
        self.integral_limit = float(integral_limit)
        self.dt = require_positive(f"{name} dt", dt)
        self.setpoint_range = setpoint_range
        self.hold_limit = hold_limit
        self.surface = fuzzy.lookup_surface()
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self._previous = None  # the last measurement and how many loops ago
        self._age = 0
        self._held = 0.0
        self._missed = 0
        self.last_command = 0.0

    def measured_rate(self, measurement: float | None) -> float | None:
        """ė = −dy/dt by the backward difference of the measurement (not of the error: a
        setpoint step gives no derivative kick); None on the first or a missing one."""
        if measurement is None or not math.isfinite(measurement):
            self._age += 1
            return None
        previous, age = self._previous, self._age + 1
        self._previous, self._age = measurement, 0
        if previous is None or age * self.dt > self.hold_limit + 1e-9:
            return None
        return -(measurement - previous) / (age * self.dt)

    def command(self, setpoint: float, error: float | None, rate: float | None,
                feedforward: float = 0.0, integrate: bool = True,
                band: float = math.inf, beyond: bool = False) -> float:
        """``error`` = setpoint − measurement (None when there is none), ``rate`` its time
        derivative (None: 0); ``integrate=False`` holds the integral this loop; beyond ±``band``
        the integral waits (or, with ``beyond``, integrates while the error is not closing,
        e·ė ≥ 0)."""
        target = as_finite(f"{self.name} setpoint", setpoint)
        limits = self.setpoint_range
        if limits is not None and not limits[0] <= target <= limits[1]:
            raise RovlibError(f"{self.name} setpoint {target:g} is outside "
                              f"[{limits[0]:g}, {limits[1]:g}]")
        if error is None or not math.isfinite(error):
            self._missed += 1
            self.last_command = self._held if self._missed * self.dt <= self.hold_limit + 1e-9 \
                else 0.0
            return self.last_command
        self._missed = 0
        rate = 0.0 if rate is None or not math.isfinite(rate) else rate
        feedforward = feedforward if math.isfinite(feedforward) else 0.0
        pd = self.ku * self.surface(self.ke * error, self.kd * rate)
        if self.ki > 0 and integrate:
            bound = self.integral_limit / self.ki
            trial = feedforward + pd + self.ki * self.integral
            saturated = (trial >= 1.0 and error > 0) or (trial <= -1.0 and error < 0)
            # outside the band: never (conditional integration), or with ``beyond`` while the
            # error is not closing
            outside = abs(error) > band and (not beyond or error * rate < 0)
            if not saturated and not outside:
                self.integral = min(bound, max(-bound, self.integral + error * self.dt))
        u = feedforward + pd + self.ki * self.integral
        u = min(1.0, max(-1.0, u)) if math.isfinite(u) else 0.0
        self._held = self.last_command = u
        return u


class HeadingEstimate:
    """Complementary filter of gyro and compass with a gyro-bias state, in degrees (unwrapped).

    Each loop the estimate moves by the gyro's heading increment (``delta_deg``: the inertial
    unit's samples integrated over the loop, or the one rate sample times Δt), less the
    estimated bias times Δt, and is pulled towards the compass by ``compass_gain`` of the
    innovation ν = compass − estimate. The bias integrates the innovation (b ← b − k_b Δt ν), a
    second-order (PI) complementary filter as AHRS filters do (Mahony et al., "Nonlinear
    complementary filters on the special orthogonal group", IEEE TAC 53(5), 2008): a constant
    gyro bias then leaves no heading offset, where a first-order filter leaves b Δt / gain."""

    def __init__(self, dt: float, compass_gain: float, bias_gain: float = 0.0):
        self.dt = dt
        self.gain = compass_gain
        self.bias_gain = bias_gain  # k_b, 1/s²
        self.reset()

    def reset(self) -> None:
        self.value = self.rate = None  # degrees (continuous), the last rate deg/s (bias removed)
        self.bias = 0.0  # deg/s

    def update(self, compass_deg: float, yaw_rate_deg_s: float | None,
               delta_deg: float | None = None) -> float | None:
        """``yaw_rate_deg_s``: the heading rate now (the controller's derivative); ``delta_deg``:
        the gyro's heading change since the last loop, if the unit gives its samples (else the
        estimate integrates the rate, trapezoidal). The mean rate over the loop lags the rate
        now by half a loop, enough to make the heading limit-cycle if the derivative used it."""
        rate_ok = yaw_rate_deg_s is not None and math.isfinite(yaw_rate_deg_s)
        delta_ok = delta_deg is not None and math.isfinite(delta_deg)
        compass_ok = math.isfinite(compass_deg)
        if self.value is None:
            if not compass_ok:
                return None
            self.value = compass_deg
            self.rate = yaw_rate_deg_s - self.bias if rate_ok else None
            return self.value
        moved = delta_ok or rate_ok
        if delta_ok:
            self.value += delta_deg - self.bias * self.dt
        elif rate_ok:
            rate = yaw_rate_deg_s - self.bias
            previous = self.rate if self.rate is not None else rate
            self.value += 0.5 * (previous + rate) * self.dt
        self.rate = yaw_rate_deg_s - self.bias if rate_ok else None
        if compass_ok:
            innovation = fuzzy.wrap_degrees(compass_deg - self.value)
            gain = self.gain if moved else 1.0  # no gyro: the compass alone
            self.value += gain * innovation
            if moved:
                self.bias -= self.bias_gain * self.dt * innovation
        return self.value


@dataclass
class Output:
    yaw: float
    surge: float
    up: float  # distance controller: + = away from the bottom


class RovlibController:
    """The three controllers of the rovlib preset and their state (module docstring)."""

    def __init__(self, dt: float, overrides: dict | None = None, *, model=None):
        """``model`` (a ``rovlib.control.vehicle_model.VehicleModel``, the user's file) gives the gains
        (``derived_gains``) and the surge and heave feedforwards; without one the default gains
        and no feedforward. ``overrides`` win over either."""
        self.gains = g = derived_gains(model, dt, overrides) if model is not None else \
            gains(overrides)
        self.dt = dt
        self.heading = FuzzyPDI("heading", g.heading_scaling, g.heading_ki,
                                g.heading_integral_limit, dt)
        self.surge = FuzzyPDI("surge", g.surge_scaling, g.surge_ki, g.surge_integral_limit, dt,
                              fuzzy.SURGE.setpoint_range)
        self.distance = FuzzyPDI("distance", g.distance_scaling, g.distance_ki,
                                 g.distance_integral_limit, dt, fuzzy.DISTANCE.setpoint_range)
        self.estimate = HeadingEstimate(dt, g.compass_gain, g.gyro_bias_gain)
        self._reference = None  # the ramped heading setpoint, degrees
        self._distance_reference = None  # the ramped distance setpoint, m
        self._surge_reference = None  # the ramped surge setpoint, m/s
        self._drag = model.surge.holding_demand if model is not None else (lambda speed: 0.0)
        # the up demand (+ away from the bottom) that holds the model's net buoyancy at rest
        self._buoyancy = -model.heave.holding_demand(0.0) if model is not None else 0.0

    def reset_surge_distance(self) -> None:
        self.surge.reset()
        self.distance.reset()
        self._distance_reference = None
        self._surge_reference = None

    def heading_estimate(self, compass_rad: float, yaw_rate_rad_s: float | None,
                         delta_rad: float | None = None) -> float | None:
        rate = None if yaw_rate_rad_s is None else math.degrees(yaw_rate_rad_s)
        delta = None if delta_rad is None else math.degrees(delta_rad)
        return self.estimate.update(math.degrees(compass_rad), rate, delta)

    def yaw(self, setpoint_rad: float, compass_rad: float, yaw_rate_rad_s: float | None,
            delta_rad: float | None = None) -> float:
        """The yaw demand; the heading estimate is updated here once per loop (``delta_rad``:
        the gyro's heading change since the last loop, when the vehicle's inertial unit gives
        its samples; else the one ``yaw_rate_rad_s``)."""
        target = math.degrees(as_finite("heading setpoint", setpoint_rad))
        heading = self.heading_estimate(compass_rad, yaw_rate_rad_s, delta_rad)
        if self._reference is None:
            self._reference = target if heading is None else \
                heading + fuzzy.wrap_degrees(target - heading)
        # the ramped reference moves towards the setpoint at the ramp rate (shortest way)
        gap = fuzzy.wrap_degrees(target - self._reference)
        limit = self.gains.heading_ramp_deg_s * self.dt
        self._reference += max(-limit, min(limit, gap))
        if heading is None:
            return self.heading.command(target, None, None)
        error = fuzzy.wrap_degrees(self._reference - heading)
        rate = self.estimate.rate
        # ė = ṙef − ψ̇: the reference's own rate is known exactly (the ramp), no kick
        ramp_rate = max(-limit, min(limit, gap)) / self.dt
        derivative = None if rate is None else ramp_rate - rate
        # the integral waits until the reference has arrived and the heading is near it: no
        # windup through a turn (conditional integration)
        arrived = abs(fuzzy.wrap_degrees(target - self._reference)) < 1e-9
        return self.heading.command(target, error, derivative,
                                    integrate=arrived and abs(error) < self.gains.heading_band_deg)

    def surge_command(self, setpoint: float, speed: float | None) -> float:
        measured_rate = self.surge.measured_rate(speed)
        g = self.gains
        target = as_finite("surge setpoint", setpoint)
        if g.surge_ramp_m_s2 <= 0:
            ff = self._drag(target) if g.surge_feedforward else 0.0
            error = None if speed is None else target - speed
            return self.surge.command(target, error, measured_rate, ff, band=g.surge_band_m_s,
                                      beyond=True)
        if self._surge_reference is None:
            self._surge_reference = target if speed is None else float(speed)
        # the speed the controller chases changes at most at the ramp's acceleration, and the
        # feedforward holds that speed: no step for the PD and the integral to overshoot from
        limit = g.surge_ramp_m_s2 * self.dt
        move = max(-limit, min(limit, target - self._surge_reference))
        self._surge_reference += move
        ff = self._drag(self._surge_reference) if g.surge_feedforward else 0.0
        if speed is None:
            return self.surge.command(target, None, None, ff)
        error = self._surge_reference - speed
        rate = move / self.dt + (0.0 if measured_rate is None else measured_rate)
        return self.surge.command(target, error, rate, ff, integrate=abs(move) < 1e-12,
                                  band=g.surge_band_m_s, beyond=True)

    def up_command(self, setpoint: float, distance: float | None) -> float:
        measured_rate = self.distance.measured_rate(distance)
        ramp = self.gains.distance_ramp_m_s
        if ramp <= 0:
            error = None if distance is None else setpoint - distance
            return self.distance.command(setpoint, error, measured_rate, self._buoyancy)
        target = as_finite("distance setpoint", setpoint)
        if self._distance_reference is None:
            self._distance_reference = target if distance is None else float(distance)
        # as the heading's: the reference moves towards the setpoint at the ramp rate, its rate
        # is known exactly, and the integral waits until it has arrived (no windup on a step)
        gap = target - self._distance_reference
        # a trapezoidal velocity profile: at most the ramp rate, and slow enough to stop at the
        # setpoint with the deceleration the vehicle can brake (no overshoot from momentum)
        speed = min(ramp, math.sqrt(2.0 * self.gains.distance_decel_m_s2 * abs(gap)))
        limit = max(speed * self.dt, 1e-4 * self.dt)
        move = max(-limit, min(limit, gap))
        self._distance_reference += move
        if distance is None:
            return self.distance.command(target, None, None)
        rate = move / self.dt + (0.0 if measured_rate is None else measured_rate)
        error = self._distance_reference - distance
        return self.distance.command(target, error, rate, self._buoyancy,
                                     integrate=abs(move) < 1e-12,
                                     band=self.gains.distance_band_m)


def mix(layout, surge: float, yaw: float, heave: float, yaw_share: float = 1.0) -> np.ndarray:
    """Thruster commands for normalised demands, yaw limited to ``yaw_share`` of its capacity
    (``rovlib.control.mixing.normalised_mix`` does the rest: yaw first, then heave, then surge)."""
    yaw = float(yaw) if yaw is not None and math.isfinite(float(yaw)) else 0.0
    return control.normalised_mix(layout, surge, max(-yaw_share, min(yaw_share, yaw)), heave)


__all__ = ["DESIGN", "FuzzyPDI", "Gains", "HeadingEstimate", "PRESETS", "RovlibController",
           "derived_gains", "gains", "mix"]
