"""Step responses of one controller for tuning its scaling factors (notebook 05).

A step of the controlled quantity — heading 0 -> 90 deg, surge 0 -> 0.2 m/s, or distance
0.4 -> 0.25 m — flown in closed loop with the other two controllers holding (true measurements, no
rendering, so a response takes a second or two), and its IAE. Sweeps go through joblib.
"""

from __future__ import annotations

import math

from joblib import Parallel, delayed

from rovlib import loop
from rovlib.errors import RovlibError
from rovlib.sim.scenarios import Scenario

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
                    f"{controller} step {before:g} -> {after:g} at {STEP_AT_S:g} s", profile)


def step_response(controller: str, factors=None, duration: float = 40.0, seed: int = 0,
                  preset: str = "paper", gains: dict | None = None, period_s: float = 0.2):
    """(log, IAE) of a step of ``controller`` with scaling ``factors`` (ke, kd, ku) or the paper's;
    ``preset="rovlib"`` flies rovlib's controllers (``rovlib.rovlib_control``) with ``gains``."""
    settings = loop.LoopSettings(measurement="truth", seed=seed, controller=preset,
                                 gains=dict(gains or {}), period_s=period_s,
                                 factors={} if factors is None else {controller: tuple(factors)})
    log = loop.run(step_scenario(controller, duration), duration, settings)
    return log, loop.iae(log, controller)


def sweep(controller: str, grid, duration: float = 40.0, n_jobs: int = 1) -> list[float]:
    """IAE of the step response for each (ke, kd, ku) in ``grid``, in parallel through joblib."""
    grid = [tuple(map(float, g)) for g in grid]
    for g in grid:
        if len(g) != 3 or not all(math.isfinite(v) and v > 0 for v in g):
            raise RovlibError(f"scaling factors must be three positive numbers, got {g!r}")
    return Parallel(n_jobs=n_jobs)(delayed(_iae)(controller, g, duration) for g in grid)


def _iae(controller, factors, duration):
    return step_response(controller, factors, duration)[1]
