"""From the controllers' normalised outputs to thruster commands (paper §2.5, Fig. 11).

Each of the paper's controllers gives a normalised demand in [-1, 1]: heading -> yaw, surge ->
surge, distance from the bottom -> heave. ``normalised_mix`` scales each by what the vehicle's
thrusters can deliver in that direction (ahead and astern differ: T = k n|n| with different
forward and reverse k) and hands the forces to the layout's mixer, which keeps the yaw demand when
the horizontal thrusters saturate (``rovlib.control.allocation.ThrusterLayout.mix``). A non-finite
demand is replaced by 0 before it can reach a thruster.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from rovlib.control.allocation import ThrusterLayout

_DOF = {"surge": 0, "heave": 2, "yaw": 5}
_HUGE = 1e9


@functools.lru_cache(maxsize=16)
def capacity(layout: ThrusterLayout) -> dict[str, tuple[float, float]]:
    """(largest negative, largest positive) surge force, yaw moment and heave force (N, N m)."""
    result = {}
    for name, dof in _DOF.items():
        ends = []
        for sign in (-1.0, 1.0):
            commands = layout.mix(**{name: sign * _HUGE})
            ends.append(float(layout.tau(commands * layout.n_max)[dof]))
        result[name] = (ends[0], ends[1])
    return result


def normalised_mix(layout: ThrusterLayout, surge: float, yaw: float, heave: float) -> np.ndarray:
    """Thruster commands in [-1, 1] for normalised demands (each clipped to [-1, 1]; +heave = down)."""
    limits = capacity(layout)
    forces = {}
    for name, value in (("surge", surge), ("yaw", yaw), ("heave", heave)):
        value = float(value) if value is not None and math.isfinite(float(value)) else 0.0
        value = min(1.0, max(-1.0, value))
        low, high = limits[name]
        forces[name] = value * (high if value >= 0 else -low)
    return layout.mix(surge=forces["surge"], yaw=forces["yaw"], heave=forces["heave"])
