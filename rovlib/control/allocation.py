"""Thrusters as a mixer sees them: the layout, the thrust law, allocation and mixing.

This is the vehicle-independent part of the thrusters, shared by the controllers
(``rovlib.control.mixing``: the capacity per direction and the mixing of surge, yaw and heave demands)
and the simulator (``rovlib.sim.vehicle``: the force of the thrusters on the hull). The
propeller's dynamics — its speed as a state, the first-order lag, the integration — are the
simulator's (``rovlib.sim.thrusters``).

Model (Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2011/2021, propeller
thrust and control allocation; the shape of cybergalactic/PythonVehicleSimulator's thrusters):

* each thruster i has a propeller speed (or speed command) n_i, limited to |n_i| <= n_max,i; the
  command u_i in [-1, 1] asks for n_cmd,i = u_i n_max,i (reached after the lag of time constant
  T_i, which ``ThrusterSpec`` records and ``rovlib.sim.thrusters`` integrates);
* the thrust along the thruster's direction d_i is  F_i = k_i n_i |n_i|, with k_i = k_forward,i for
  n_i >= 0 and k_reverse,i for n_i < 0 (a propeller and duct built for one direction push less the
  other way); so a settled command u gives the thrust F(u n_max) (``thrust``), and a thrust the
  command ``commands_for_thrust`` (the inverse, within the limits);
* the generalised force on the vehicle is tau = B F, with the 6 x n allocation (configuration)
  matrix B whose column i is [d_i; r_i x d_i] for a thruster at r_i in the body frame (x forward,
  y starboard, z down; moments about the body origin, SNAME (K, M, N)).

The VideoRay layout has three thrusters: port and starboard horizontal ones at y = -l and y = +l
(equal thrust gives surge X, differential thrust the yaw moment N = l (F_port - F_stbd)) and one
vertical (heave) thruster.

Mixing (inverse allocation) turns force demands into thruster commands. Each demanded degree of
freedom k is mapped through the pseudo-inverse of B, F_k = B^+ e_k tau_k, and the demands are added
in a priority order, by default yaw, then heave, then surge (then sway, roll, pitch where a layout
can make them). Each one is scaled down by the largest factor alpha in [0, 1] that keeps every
thruster inside its thrust range [-k_reverse n_max^2, k_forward n_max^2] given what the higher
priorities already use. So a demand is reduced, never redirected: a yaw demand that the thrusters
can meet on its own is met exactly whatever surge is asked for, and surge gets what remains (for
the VideoRay the largest yaw moment with no surge is 2 l min(F_max, F_reverse_max)). On unsaturated
demands mixing is the exact inverse of allocation. A demand in a degree of freedom the layout
cannot actuate (sway for a VideoRay) is dropped.

Parameter sources are given next to each number in the layouts at the end of this module
(docs/design.md, § Simulator).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rovlib.core.errors import (RovlibError, as_finite, finite_array, require_non_negative,
                           require_positive)

DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
DEFAULT_PRIORITY = (5, 2, 0, 1, 3, 4)  # yaw, heave, surge, sway, roll, pitch


@dataclass(frozen=True)
class ThrusterSpec:
    """One thruster: where it is, which way it pushes, how hard, how fast it responds.

    ``direction`` is the body-frame unit vector of the force for n > 0 (normalised here).
    Thrust F = k_forward n|n| for n >= 0, k_reverse n|n| for n < 0, |n| <= n_max.
    """

    name: str
    position: tuple[float, float, float]
    direction: tuple[float, float, float]
    k_forward: float  # N per (unit of n)^2
    k_reverse: float  # N per (unit of n)^2
    n_max: float  # saturation of n, in the units k is given for
    time_constant: float  # s, first-order lag of n; 0 = none

    def __post_init__(self):
        position = finite_array(f"thruster {self.name!r} position", self.position, (3,))
        direction = finite_array(f"thruster {self.name!r} direction", self.direction, (3,))
        norm = float(np.linalg.norm(direction))
        if norm < 1e-9:
            raise RovlibError(f"thruster {self.name!r} direction must not be the zero vector")
        object.__setattr__(self, "position", tuple(float(v) for v in position))
        object.__setattr__(self, "direction", tuple(float(v) / norm for v in direction))
        for what in ("k_forward", "k_reverse", "n_max"):
            value = require_positive(f"thruster {self.name!r} {what}", getattr(self, what))
            object.__setattr__(self, what, value)
        object.__setattr__(self, "time_constant", require_non_negative(
            f"thruster {self.name!r} time_constant", self.time_constant))

    @property
    def max_thrust(self) -> float:
        """Largest thrust along ``direction`` (N)."""
        return self.k_forward * self.n_max**2

    @property
    def max_reverse_thrust(self) -> float:
        """Largest thrust against ``direction`` (N, positive number)."""
        return self.k_reverse * self.n_max**2


@dataclass(frozen=True)
class ThrusterLayout:
    """A set of thrusters on one vehicle, with its allocation matrix and mixer."""

    name: str
    thrusters: tuple[ThrusterSpec, ...]
    priority: tuple[int, ...] = DEFAULT_PRIORITY
    _B: np.ndarray = field(init=False, repr=False, compare=False)
    _B_pinv: np.ndarray = field(init=False, repr=False, compare=False)
    _arrays: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not self.thrusters:
            raise RovlibError(f"thruster layout {self.name!r} has no thrusters")
        if sorted(self.priority) != list(range(6)):
            raise RovlibError(f"priority must order the six DOF indices 0..5, "
                              f"got {self.priority!r}")
        B = np.zeros((6, len(self.thrusters)))
        for i, spec in enumerate(self.thrusters):
            d = np.array(spec.direction)
            B[:3, i] = d
            B[3:, i] = np.cross(np.array(spec.position), d)
        B.setflags(write=False)
        pinv = np.linalg.pinv(B)
        pinv[np.abs(pinv) < 1e-12] = 0.0
        pinv.setflags(write=False)
        object.__setattr__(self, "_B", B)
        object.__setattr__(self, "_B_pinv", pinv)
        arrays = {
            "kf": np.array([s.k_forward for s in self.thrusters]),
            "kr": np.array([s.k_reverse for s in self.thrusters]),
            "n_max": np.array([s.n_max for s in self.thrusters]),
            "T": np.array([s.time_constant for s in self.thrusters]),
        }
        arrays["lo"] = -arrays["kr"] * arrays["n_max"] ** 2
        arrays["hi"] = arrays["kf"] * arrays["n_max"] ** 2
        for value in arrays.values():
            value.setflags(write=False)
        object.__setattr__(self, "_arrays", arrays)

    # -- properties -------------------------------------------------------------------------
    @property
    def count(self) -> int:
        return len(self.thrusters)

    @property
    def allocation_matrix(self) -> np.ndarray:
        """B (6 x n): tau = B F for thrusts F along each thruster's direction."""
        return self._B

    @property
    def n_max(self) -> np.ndarray:
        return self._arrays["n_max"]

    @property
    def thrust_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) thrust of each thruster along its direction, N."""
        return self._arrays["lo"], self._arrays["hi"]

    @property
    def time_constants(self) -> np.ndarray:
        return self._arrays["T"]

    # -- the thrust law ---------------------------------------------------------------------
    def check_commands(self, commands) -> np.ndarray:
        """Commands as a finite array of length n, saturated to [-1, 1]."""
        u = finite_array("thruster commands", commands, (self.count,))
        return np.clip(u, -1.0, 1.0)

    def thrust(self, n) -> np.ndarray:
        """F_i = k_i n_i |n_i| (k_forward or k_reverse by the sign of n_i), n saturated."""
        return self._thrust(finite_array("propeller speeds n", n, (self.count,)))

    def _thrust(self, n: np.ndarray) -> np.ndarray:
        a = self._arrays
        n = np.clip(n, -a["n_max"], a["n_max"])
        return np.where(n >= 0.0, a["kf"], a["kr"]) * n * np.abs(n)

    def n_for_thrust(self, thrust) -> np.ndarray:
        """Inverse of :meth:`thrust` (thrust outside the limits is saturated)."""
        a = self._arrays
        F = np.clip(finite_array("thrusts", thrust, (self.count,)), a["lo"], a["hi"])
        return np.sign(F) * np.sqrt(np.abs(F) / np.where(F >= 0.0, a["kf"], a["kr"]))

    def tau(self, n) -> np.ndarray:
        """Generalised force (6,) of the thrusters at speeds n."""
        return self._B @ self.thrust(n)

    def _tau(self, n: np.ndarray) -> np.ndarray:
        return self._B @ self._thrust(n)

    # -- mixing -----------------------------------------------------------------------------
    def allocate(self, tau_demand) -> np.ndarray:
        """Thrusts (n,) that meet the 6-DOF demand, by priority (see the module docstring)."""
        demand = finite_array("force demand tau", tau_demand, (6,))
        lo, hi = self.thrust_limits
        F = np.zeros(self.count)
        for k in self.priority:
            if demand[k] == 0.0:
                continue
            step = self._B_pinv[:, k] * demand[k]
            alpha = 1.0
            for i in range(self.count):
                if step[i] > 1e-15:
                    alpha = min(alpha, (hi[i] - F[i]) / step[i])
                elif step[i] < -1e-15:
                    alpha = min(alpha, (lo[i] - F[i]) / step[i])
            F = F + max(alpha, 0.0) * step
        return np.clip(F, lo, hi)

    def mix(self, surge: float = 0.0, yaw: float = 0.0, heave: float = 0.0, *,
            sway: float = 0.0) -> np.ndarray:
        """Thruster commands in [-1, 1] for demands: surge X (N), yaw N (N m), heave Z (N, down).

        The commands hold once the lag has settled: ``allocation_matrix @ thrust(n)`` with
        n = command * n_max then equals the demand whenever the demand is within reach.
        """
        values = {what: as_finite(what, v) for what, v in
                  (("surge", surge), ("sway", sway), ("heave", heave), ("yaw", yaw))}
        demand = np.array([values["surge"], values["sway"], values["heave"], 0.0, 0.0,
                           values["yaw"]])
        return self.commands_for_thrust(self.allocate(demand))

    def commands_for_thrust(self, thrust) -> np.ndarray:
        """Commands in [-1, 1] whose settled thrust is ``thrust`` (saturated to the limits)."""
        return np.clip(self.n_for_thrust(thrust) / self.n_max, -1.0, 1.0)


# ---------------------------------------------------------------------------------------------
# Layouts
# ---------------------------------------------------------------------------------------------

# VideoRay Pro III (W. Wang, "Autonomous Control of a Differential Thrust Micro ROV", MASc thesis,
# University of Waterloo, 2006; as transcribed by K. DeMarco, SyllogismRXS/syllo-ros,
# videoray/octave/videoray_pro_3_params.m). Wang gives T = Ct n|n| with horizontal
# Ct_forw = 2.59e-4, Ct_back = 1.01e-4 and vertical Ct_vert_forw = 1.19e-4, Ct_vert_back = 7.53e-5,
# and an input saturation of +-150. DeMarco's file marks the unit of n as not understood ("TODO:
# understand conversion from input u to Ct"); we read n in Wang's command units with |n| <= 150,
# which gives 5.8 N ahead / 2.3 N astern per horizontal thruster and 2.7 N / 1.7 N vertically,
# plausible for a 3.6 kg micro-ROV. That reading is an assumption.
_VR_N_MAX = 150.0  # Wang (2006) via DeMarco: input saturation limits +-150
_VR_LEVER_ARM = 0.10  # m, assumed: horizontal thrusters on the flanks of a ~0.23 m wide hull
_VR_LAG = 0.10  # s, assumed: small DC thruster motor with a 2-3 inch propeller; not given by Wang

VIDEORAY_PRO3_THRUSTERS = ThrusterLayout(
    name="VideoRay Pro III (2 horizontal + 1 vertical)",
    thrusters=(
        # Port horizontal thruster: y = -l (port), pushes forward for n > 0.
        ThrusterSpec("port", (0.0, -_VR_LEVER_ARM, 0.0), (1.0, 0.0, 0.0),
                     k_forward=2.59e-4, k_reverse=1.01e-4,  # Wang (2006) Ct_forw, Ct_back
                     n_max=_VR_N_MAX, time_constant=_VR_LAG),
        ThrusterSpec("starboard", (0.0, _VR_LEVER_ARM, 0.0), (1.0, 0.0, 0.0),
                     k_forward=2.59e-4, k_reverse=1.01e-4,  # Wang (2006) Ct_forw, Ct_back
                     n_max=_VR_N_MAX, time_constant=_VR_LAG),
        # Vertical thruster on the vertical through the origin (assumed, no pitch moment); its
        # stronger ("forward") direction is assumed to push the vehicle down (+z), since a
        # positively buoyant vehicle needs more thrust to dive than to rise.
        ThrusterSpec("vertical", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0),
                     k_forward=1.19e-4, k_reverse=7.53e-5,  # Wang (2006) Ct_vert_forw/_back
                     n_max=_VR_N_MAX, time_constant=_VR_LAG),
    ),
)

# BlueROV2 Heavy (8 x Blue Robotics T200). Geometry: the thruster configuration matrix of
# OsloMet-OceanLab/BlueROV2 (BlueRov_m_script.m, a Simulink model built on Wu (2018)): four
# horizontal vectored thrusters at 45 deg at (+-0.156, +-0.111, 0.085) m and four vertical ones at
# (+-0.12, +-0.218, 0) m; the positions below reproduce that matrix exactly (see the tests),
# including its thrust directions (propeller handedness). Thrust: T200 about 50 N ahead at full
# throttle (the "T200 max thrust" used by public BlueROV2 simulators); astern about 30 % less
# (Blue Robotics forum: the cable side "has ~30% more thrust"), so 50 / 1.3 = 38.5 N. n is the
# normalised throttle, |n| <= 1. Lag 0.43 s: the value public BlueROV2 simulator code takes from
# MarineGym's T200 model; not checked against a primary source.
_T200_K_FWD = 50.0  # N at full throttle, public BlueROV2 simulators ("T200 max thrust")
_T200_K_REV = 50.0 / 1.3  # N, ~30 % less astern (Blue Robotics forum, T200 technical details)
_T200_LAG = 0.43  # s, MarineGym T200 model as quoted in public BlueROV2 simulator code
_H = 0.70710678118654752


def _t200(name, position, direction):
    return ThrusterSpec(name, position, direction, k_forward=_T200_K_FWD, k_reverse=_T200_K_REV,
                        n_max=1.0, time_constant=_T200_LAG)


BLUEROV2_HEAVY_THRUSTERS = ThrusterLayout(
    name="BlueROV2 Heavy (4 vectored horizontal + 4 vertical T200)",
    thrusters=(
        _t200("T1", (0.156, 0.111, 0.085), (_H, -_H, 0.0)),
        _t200("T2", (0.156, -0.111, 0.085), (_H, _H, 0.0)),
        _t200("T3", (-0.156, 0.111, 0.085), (-_H, -_H, 0.0)),
        _t200("T4", (-0.156, -0.111, 0.085), (-_H, _H, 0.0)),
        _t200("T5", (0.12, 0.218, 0.0), (0.0, 0.0, -1.0)),
        _t200("T6", (0.12, -0.218, 0.0), (0.0, 0.0, 1.0)),
        _t200("T7", (-0.12, 0.218, 0.0), (0.0, 0.0, 1.0)),
        _t200("T8", (-0.12, -0.218, 0.0), (0.0, 0.0, -1.0)),
    ),
)

#: The layouts by the names of the simulator's parameter sets (``rovlib.sim.vehicle.PARAMETER_SETS``
#: carries the same objects) and of ``rovlib.live.loop_settings.LoopSettings.vehicle``.
LAYOUTS = {"videoray": VIDEORAY_PRO3_THRUSTERS, "bluerov2": BLUEROV2_HEAVY_THRUSTERS}

__all__ = ["BLUEROV2_HEAVY_THRUSTERS", "DOF_NAMES", "LAYOUTS", "ThrusterLayout", "ThrusterSpec",
           "VIDEORAY_PRO3_THRUSTERS"]

