"""Run logs of a known plant for the identification tests: each axis's equation of
``rovlib.control.vehicle_model`` integrated by scipy's ``solve_ivp`` (an integrator of its own, not
rovlib's RK4: an independent truth) under random demands held for a loop period each, with the
sensors' noise added, written as ``rovlib live`` writes a run log (``rovlib.recordings.runlog``).

The thrust is per unit of demand (forward = reverse = 1, no propeller lag), so a fit without
``thrusters`` must find these numbers again.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from rovlib.recordings import runlog
from rovlib.live.loop import LOG_COLUMNS
from rovlib.control.vehicle_model import AxisModel, VehicleModel

# per unit of demand; time constants 0.3-1.5 s at the speeds flown, as small ROVs have
KNOWN = VehicleModel(
    surge=AxisModel(inertia=0.20, linear=0.05, quadratic=0.30, bias=0.002),
    yaw=AxisModel(inertia=0.03, linear=0.01, quadratic=0.08, bias=-0.001),
    heave=AxisModel(inertia=0.25, linear=0.06, quadratic=0.40, bias=0.008),
    name="known", thrust_known=False)
NOISE = {"surge": 0.005, "compass_deg": 1.0, "depth": 0.020 / 3}  # the simulator's sensors


def demands(seed: int, loops: int, quiet=()) -> np.ndarray:
    """Random demands (loops, 3: surge, yaw, heave): levels held for 1-10 loops, sized to fly
    each axis over a range of speeds; the axes in ``quiet`` get 0."""
    rng = np.random.default_rng(seed)
    out = np.zeros((loops, 3))
    for axis, size in enumerate((0.06, 0.04, 0.05)):
        k = 0
        while k < loops:
            hold = int(rng.integers(1, 11))
            out[k:k + hold, axis] = size * rng.uniform(-1.0, 1.0) * rng.choice((0.3, 1.0, 2.0))
            k += hold
    for axis in quiet:
        out[:, ("surge", "yaw", "heave").index(axis)] = 0.0
    return out


def flown(model: VehicleModel, commands: np.ndarray, period: float = 0.2):
    """(t, true states) of ``model`` under ``commands``: each row held over one period. States
    per row: surge position and u, heading ψ and r, depth z and w, at the row's time."""
    axes = (model.surge, model.yaw, model.heave)

    def rates(_, state, c):
        out = np.empty(6)
        for i, (m, demand) in enumerate(zip(axes, c)):
            x = state[2 * i + 1]
            out[2 * i] = x
            out[2 * i + 1] = (m.thrust(demand) - m.linear * x - m.quadratic * x * abs(x)
                              + m.bias) / m.inertia
        return out

    state = np.array([0.0, 0.0, 0.3, 0.0, 1.0, 0.0])
    states = [state]
    for c in commands[:-1]:
        step = solve_ivp(rates, (0.0, period), state, args=(c,), rtol=1e-10, atol=1e-12)
        state = step.y[:, -1]
        states.append(state)
    return np.arange(len(commands)) * period, np.array(states)


def write(path, model: VehicleModel = KNOWN, seed: int = 0, seconds: float = 240.0,
          quiet=(), truncate: bool = False):
    """A run log at ``path`` of ``model`` flown under ``demands(seed)``: vision's surge as the
    mean over each frame interval, the compass wrapped to [0, 360), the depth, each with its
    noise; every other column as a real vehicle's log has it (truth columns NaN). With
    ``truncate`` the last row is cut mid-line (a killed run)."""
    period = 0.2
    loops = int(round(seconds / period)) + 1
    commands = demands(seed, loops, quiet)
    t, states = flown(model, commands, period)
    rng = np.random.default_rng(seed + 1000)
    surge = np.full(loops, math.nan)
    surge[1:] = np.diff(states[:, 0]) / period + NOISE["surge"] * rng.standard_normal(loops - 1)
    compass = (np.degrees(states[:, 2]) + NOISE["compass_deg"] * rng.standard_normal(loops)) % 360
    depth = states[:, 4] + NOISE["depth"] * rng.standard_normal(loops)
    with runlog.RunLog(path, LOG_COLUMNS, {"scenario": "synthetic", "seed": seed}) as log:
        for k in range(loops):
            row = {c: math.nan for c in LOG_COLUMNS}
            row.update(t=t[k], surge_command=commands[k, 0], yaw_command=commands[k, 1],
                       heave_command=commands[k, 2], surge_raw_m_s=surge[k],
                       compass_deg=compass[k], depth_sensor_m=depth[k], distance_raw_m=0.5,
                       status="ok")
            log.write(row)
    if truncate:
        data = open(path, "rb").read()
        open(path, "wb").write(data[:-20])
    return path
