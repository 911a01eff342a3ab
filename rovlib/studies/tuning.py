"""Step responses of one controller for tuning its scaling factors (notebook 05).

A step of the controlled quantity — heading 0 -> 90 deg, surge 0 -> 0.2 m/s, or distance
0.4 -> 0.25 m — flown in closed loop with the other two controllers holding (true measurements, no
rendering, so a response takes a second or two), and its IAE. Sweeps go through joblib; every
response is kept in the result cache (``rovlib.studies.cache.run``), so a rerun is read back.

``least_iae`` is the floor no controller can go below on a scenario: each setpoint step chased at
the vehicle's top rate from the instant it is asked (a 90° step cannot beat the yaw-rate
limit).
"""

from __future__ import annotations

import math

from joblib import Parallel, delayed

import numpy as np

from rovlib.control import mixing as control, fuzzy
from rovlib.core import config
from rovlib.live import loop_settings, scoring
from rovlib.studies import cache
from rovlib.core.errors import RovlibError
from rovlib.sim import vehicle as simulated_hull
from rovlib.control.missions import Scenario

STEPS = {"heading": (0.0, 90.0), "surge": (0.0, 0.2), "distance": (0.4, 0.25)}
STEP_AT_S = 2.0


def step_scenario(controller: str, duration: float = 40.0) -> Scenario:
    """A scenario whose ``controller`` setpoint steps at t = 2 s; the other two hold."""
    if controller not in STEPS:
        raise RovlibError(f"unknown controller {controller!r}; known: {', '.join(STEPS)}")
    before, after = STEPS[controller]

    def profile(t):
        value = before if t < STEP_AT_S else after
        heading = value if controller == "heading" else 0.0
        surge = value if controller == "surge" else 0.1
        distance = value if controller == "distance" else 0.4
        return heading, surge, distance

    return Scenario(f"{controller}-step", None, (controller,), 0.1, duration,
                    f"{controller} step {before:g} -> {after:g} at {STEP_AT_S:g} s", profile,
                    {"step": controller, "duration_s": float(duration)})


def step_response(controller: str, factors=None, duration: float = 40.0, seed: int = 0,
                  preset: str = "paper", gains: dict | None = None,
                  period_s: float = config.LOOP_PERIOD_S):
    """(log, IAE) of a step of ``controller`` with scaling ``factors`` (ke, kd, ku) or the paper's;
    ``preset="rovlib"`` flies rovlib's controllers (``rovlib.control.preset``) with ``gains``."""
    settings = loop_settings.LoopSettings(measurement="truth", seed=seed, controller=preset,
                                 gains=dict(gains or {}), period_s=period_s,
                                 factors={} if factors is None else {controller: tuple(factors)})
    log = cache.run(step_scenario(controller, duration), duration, settings)  # flown once
    return log, scoring.iae(log, controller)


def sweep(controller: str, grid, duration: float = 40.0, n_jobs: int = 1) -> list[float]:
    """IAE of the step response for each (ke, kd, ku) in ``grid``, in parallel through joblib."""
    grid = [tuple(map(float, g)) for g in grid]
    for g in grid:
        if len(g) != 3 or not all(math.isfinite(v) and v > 0 for v in g):
            raise RovlibError(f"scaling factors must be three positive numbers, got {g!r}")
    return Parallel(n_jobs=n_jobs)(delayed(_iae)(controller, g, duration) for g in grid)


_RATES = {}  # top_rates by parameter-set name: characterising takes seconds


def top_rates(params=simulated_hull.VIDEORAY_PRO3) -> dict:
    """The fastest each controlled quantity can change on the vehicle ``params``: heading (deg/s,
    the top yaw rate), distance up and down (m/s, the top rise and dive speeds, buoyancy
    included), surge speeding up and slowing down (m/s², full thrust ahead or astern over the
    surge mass m − X_u̇, drag left out: it only slows speeding up, and slowing down is given the
    drag at the top speed). From ``rovlib.sim.vehicle.characterise``'s full-thrust steps."""
    if params.name in _RATES:
        return dict(_RATES[params.name])
    c = simulated_hull.characterise(params)
    astern, ahead = control.capacity(params.thrusters)["surge"]
    surge_mass = params.mass - params.added_mass[0]
    top = c.surge.steady
    drag = -(params.linear_damping[0] * top + params.quadratic_damping[0] * top * abs(top))
    _RATES[params.name] = {
        "heading": math.degrees(abs(c.yaw.steady)),
        "distance_up": abs(c.heave_up.steady), "distance_down": abs(c.heave_down.steady),
        "surge_up": ahead / surge_mass, "surge_down": (-astern + drag) / surge_mass}
    return dict(_RATES[params.name])


def least_iae(scenario: Scenario, quantity: str, rates: dict | None = None,
              duration: float | None = None, dt: float = 0.01) -> float:
    """The least IAE of ``quantity`` any controller could fly on ``scenario`` (the same units as
    ``rovlib.live.scoring.iae``): from the first setpoint, each step of size Δ chased at the top rate v
    (``top_rates``) from the instant it is asked, so its error falls as |Δ| − v t; a step held for
    L s contributes |Δ|²/(2v), or |Δ| L − v L²/2 when L is too short to arrive. A real vehicle
    must also accelerate and brake, so this floor cannot be reached, only approached."""
    if quantity not in STEPS:
        raise RovlibError(f"unknown quantity {quantity!r}; known: {', '.join(STEPS)}")
    rates = top_rates() if rates is None else rates
    end = scenario.duration_s if duration is None else float(duration)
    t = np.arange(0.0, end + dt / 2, dt)
    points = [scenario.setpoints(x) for x in t]
    value = np.array([math.degrees(p.heading_rad) if quantity == "heading" else
                      p.surge_m_s if quantity == "surge" else p.distance_m for p in points])
    steps = np.flatnonzero(np.abs(np.diff(value)) > 1e-12) + 1
    total = 0.0
    for k, start in enumerate(steps):
        jump = value[start] - value[start - 1]
        if quantity == "heading":  # the shortest way round
            jump = fuzzy.wrap_degrees(jump)
            rate = rates["heading"]
        else:
            rate = rates[f"{quantity}_{'up' if jump > 0 else 'down'}"]
        held = t[steps[k + 1]] - t[start] if k + 1 < len(steps) else end - t[start]
        arrive = abs(jump) / rate
        total += jump * jump / (2 * rate) if arrive <= held else \
            abs(jump) * held - rate * held * held / 2
    return float(total)


def _iae(controller, factors, duration):
    return step_response(controller, factors, duration)[1]
