"""The thrusters' dynamics in the simulator: the propeller speed as a state, its first-order lag and
saturation.

What the thrusters are — where each sits, which way it pushes, the thrust law F = k n|n| with its
limits, the allocation matrix and the mixing — is ``rovlib.control.allocation``, shared with the
controllers. The simulator adds how a propeller responds to a command (Fossen, *Handbook of Marine
Craft Hydrodynamics and Motion Control*, 2011/2021; the shape of cybergalactic/
PythonVehicleSimulator's thrusters):

* the command u_i in [-1, 1] (saturated) asks for n_cmd,i = u_i n_max,i, and the propeller follows
  with a first-order lag  T_i dn_i/dt = n_cmd,i - n_i  (time constant T_i of the layout's
  ``ThrusterSpec``; T_i = 0 means no lag: n_i is set to the command at once);
* n_i stays within |n_i| <= n_max,i, and the thrust is the layout's F_i(n_i).

``PropellerLag`` gives dn/dt inside an integrator (``rovlib.sim.vehicle`` integrates it in the
vehicle's state vector); ``Thrusters`` steps a layout's propellers on their own, exactly.
"""

from __future__ import annotations

import numpy as np

from rovlib.control.allocation import ThrusterLayout
from rovlib.core.errors import finite_array, require_positive


class PropellerLag:
    """The first-order lag of a layout's propellers: dn/dt = (u n_max - n) / T per thruster."""

    def __init__(self, layout: ThrusterLayout):
        self.n_max = layout.n_max
        self.lagged = layout.time_constants > 0.0
        self.T_safe = np.where(self.lagged, layout.time_constants, 1.0)
        for value in (self.lagged, self.T_safe):
            value.setflags(write=False)

    def n_dot(self, n: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """dn/dt of the lag towards n_cmd = u n_max (inside an integrator).

        A thruster without lag (time constant 0) gets 0 here: the caller (``Thrusters``,
        ``Vehicle``) sets its n to the command directly.
        """
        return np.where(self.lagged, (commands * self.n_max - n) / self.T_safe, 0.0)

    def decay(self, dt: float) -> np.ndarray:
        """exp(-dt / T) per thruster (0 without lag): n(t + dt) = n_cmd + (n(t) - n_cmd) decay."""
        return np.where(self.lagged, np.exp(-dt / self.T_safe), 0.0)


class Thrusters:
    """The thrusters of a layout with their propeller state, stepped on their own.

    The lag is integrated exactly over a step with the command held:
    n(t + dt) = n_cmd + (n(t) - n_cmd) exp(-dt / T).
    """

    def __init__(self, layout: ThrusterLayout, n0=None):
        self.layout = layout
        self.lag = PropellerLag(layout)
        self.n = np.zeros(layout.count) if n0 is None else \
            finite_array("initial propeller speeds n0", n0, (layout.count,)).copy()

    def step(self, commands, dt: float) -> np.ndarray:
        """Advance the lag by dt seconds under ``commands``; returns the thrusts (N)."""
        dt = require_positive("dt", dt)
        u = self.layout.check_commands(commands)
        target = u * self.layout.n_max
        self.n = target + (self.n - target) * self.lag.decay(dt)
        return self.thrust

    @property
    def thrust(self) -> np.ndarray:
        return self.layout.thrust(self.n)

    @property
    def tau(self) -> np.ndarray:
        return self.layout.tau(self.n)


__all__ = ["PropellerLag", "Thrusters"]
