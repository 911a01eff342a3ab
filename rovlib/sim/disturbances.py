"""Environmental disturbances on a small ROV: water current and tether drag.

Water current (Fossen 2011/2021, Ch. 8, ocean currents): an irrotational current with NED
velocity v_c^n, constant or slowly varying. Each component may wander as a first-order Gauss–Markov
process about its mean (Fossen's V̇_c + μ V_c = w), discretised exactly over a step:

    x_{k+1} = x_k e^{-dt/T} + σ sqrt(1 - e^{-2 dt/T}) ξ_k,   ξ_k ~ N(0, 1),

so x has standard deviation σ and correlation time T. The vehicle sees it in the body frame as
ν_c = [R(Θ)ᵀ v_c^n; 0] and the hydrodynamic terms use the relative velocity ν_r = ν - ν_c.

Tether drag. Hożyń & Żak (2021, §3.2) observed that "even a small movement of the tether behind the
vehicle affected its velocity considerably". We model the tether's pull as a force opposite the
vehicle's velocity through the water, growing with the paid-out length L (the straight-line
distance from the deployment point plus a slack allowance), plus a slowly varying random pull:

    F^n = -L (c_1 v_r^n + c_2 |v_r^n| v_r^n) + L σ_t x_t(t),

with x_t a horizontal unit-variance Gauss–Markov process of correlation time T_t (seeded). The force
acts at the tether's attachment point r_t on the vehicle, so it also makes a moment r_t × F^b.
This is a lumped, assumed model, not a cable simulation (no catenary, no tether dynamics); its
coefficients are chosen so that 20 m of tether at 0.2 m/s costs roughly a fifth of a VideoRay's own
drag at that speed, the size of effect the paper reports, and are labelled as assumptions below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rovlib.core.errors import RovlibError, finite_array, require_non_negative, require_positive


def _rng(seed) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


def _gauss_markov_step(x: np.ndarray, dt: float, std: float, time_constant: float,
                       rng: np.random.Generator) -> np.ndarray:
    phi = math.exp(-dt / time_constant)
    return x * phi + std * math.sqrt(1.0 - phi * phi) * rng.standard_normal(x.shape)


class WaterCurrent:
    """An irrotational water current, NED velocity (m/s), constant or slowly wandering.

    ``variation_std`` (m/s) and ``time_constant`` (s) make each NED component a Gauss–Markov
    process about ``velocity_ned``; with the default 0 the current is constant and no random
    numbers are drawn. ``seed`` is an int or a ``numpy.random.Generator``.
    """

    def __init__(self, velocity_ned=(0.0, 0.0, 0.0), variation_std: float = 0.0,
                 time_constant: float = 60.0, seed=None):
        self.mean = finite_array("current velocity_ned", velocity_ned, (3,)).copy()
        self.variation_std = require_non_negative("current variation_std", variation_std)
        self.time_constant = require_positive("current time_constant", time_constant)
        self._rng = _rng(seed)
        self._x = np.zeros(3)

    def velocity(self) -> np.ndarray:
        """The current's NED velocity now (m/s)."""
        return self.mean + self._x

    def advance(self, dt: float) -> None:
        """Move the slow variation on by dt seconds (no-op for a constant current)."""
        if self.variation_std > 0.0:
            self._x = _gauss_markov_step(self._x, require_positive("dt", dt), self.variation_std,
                                         self.time_constant, self._rng)


@dataclass(frozen=True)
class TetherParams:
    """Coefficients of the lumped tether-drag model (see the module docstring)."""

    # N s/m per metre of paid-out tether. Assumed: skin-friction-like term, small.
    linear_per_m: float = 0.005
    # N s^2/m^2 per metre. Assumed: a 7.5 mm neutral tether dragged broadside has
    # 0.5 rho Cd d ~ 4.5 N s^2/m^2 per metre; only a few per cent of the paid-out length moves with
    # the vehicle, hence 0.1. With 20 m at 0.2 m/s this is ~0.08 N + 0.02 N, about a fifth of the
    # VideoRay's own drag at that speed (0.43 N).
    quadratic_per_m: float = 0.1
    # N per metre, standard deviation of the slow random pull. Assumed: 0.004 N/m -> 0.08 N at 20 m.
    random_std_per_m: float = 0.004
    # s, correlation time of the random pull. Assumed: tether loops drift over tens of seconds.
    random_time_constant: float = 10.0
    # m beyond the straight-line distance to the deployment point. Assumed.
    slack: float = 5.0
    # Body-frame attachment point, m. Assumed: top rear of a ~0.3 m long VideoRay.
    attach_point: tuple[float, float, float] = (-0.15, 0.0, -0.05)

    def __post_init__(self):
        for what in ("linear_per_m", "quadratic_per_m", "random_std_per_m", "slack"):
            object.__setattr__(self, what, require_non_negative(f"tether {what}",
                                                                getattr(self, what)))
        object.__setattr__(self, "random_time_constant",
                           require_positive("tether random_time_constant",
                                            self.random_time_constant))
        point = finite_array("tether attach_point", self.attach_point, (3,))
        object.__setattr__(self, "attach_point", tuple(float(v) for v in point))


class TetherDrag:
    """The pull of the tether on the vehicle, deployed from ``anchor_ned`` (m, NED).

    Call :meth:`tau` for the generalised force (6,) in the body frame at a state and
    :meth:`advance` once per simulation step for the random part. ``seed`` is an int or a
    ``numpy.random.Generator``.
    """

    def __init__(self, anchor_ned=(0.0, 0.0, 0.0), params: TetherParams = TetherParams(),
                 seed=None):
        self.anchor = finite_array("tether anchor_ned", anchor_ned, (3,)).copy()
        if not isinstance(params, TetherParams):
            raise RovlibError(f"tether params must be TetherParams, got {type(params).__name__}")
        self.params = params
        self._rng = _rng(seed)
        self._x = np.zeros(2)
        self._r = np.array(params.attach_point)
        self._r_t = tuple(float(v) for v in self._r)

    def length(self, eta) -> float:
        """Paid-out tether length L (m): distance from the deployment point plus slack."""
        return float(np.linalg.norm(np.asarray(eta[:3]) - self.anchor)) + self.params.slack

    def force_ned(self, eta, velocity_rel_ned) -> np.ndarray:
        """Tether force (3,) in NED for the vehicle at ``eta`` moving at ``velocity_rel_ned``
        through the water."""
        p = self.params
        L = self.length(eta)
        v = np.asarray(velocity_rel_ned, dtype=float)
        force = -L * (p.linear_per_m * v + p.quadratic_per_m * np.linalg.norm(v) * v)
        force[:2] += L * p.random_std_per_m * self._x
        return force

    def tau(self, eta, nu, R: np.ndarray, current_ned=None) -> np.ndarray:
        """Generalised force (6,) in the body frame; R is the body-to-NED rotation R(Θ)."""
        v_ned = R @ np.asarray(nu[:3], dtype=float)
        if current_ned is not None:
            v_ned = v_ned - np.asarray(current_ned, dtype=float)
        f_body = R.T @ self.force_ned(eta, v_ned)
        r = self._r  # r × f written out: np.cross costs more than the rest of this call
        return np.array([f_body[0], f_body[1], f_body[2],
                         r[1] * f_body[2] - r[2] * f_body[1],
                         r[2] * f_body[0] - r[0] * f_body[2],
                         r[0] * f_body[1] - r[1] * f_body[0]])

    def _tau_terms(self, eta, v_ned: np.ndarray, R_T: np.ndarray) -> list:
        """:meth:`tau` as a list, for the vehicle's integrator (``rovlib.sim.vehicle``): the same
        operations in the same order, given the NED velocity through the water ``v_ned`` (an
        array, R ν₁ minus the current) the integrator has already formed, and Rᵀ. The two norms are
        ``np.linalg.norm``'s own sqrt(x·x) and the products with R stay NumPy's, so the numbers
        are tau's to the last bit (docs/design.md, § Simulator speed)."""
        p = self.params
        offset = np.array((eta[0], eta[1], eta[2])) - self.anchor
        L = math.sqrt(offset.dot(offset)) + p.slack
        speed = math.sqrt(v_ned.dot(v_ned))
        lin, quad_speed, gain = p.linear_per_m, p.quadratic_per_m * speed, -L
        v0, v1, v2 = v_ned.tolist()
        pull = L * p.random_std_per_m
        x0, x1 = self._x.tolist()
        force = np.array((gain * (lin * v0 + quad_speed * v0) + pull * x0,
                          gain * (lin * v1 + quad_speed * v1) + pull * x1,
                          gain * (lin * v2 + quad_speed * v2)))
        f0, f1, f2 = R_T.dot(force).tolist()
        r0, r1, r2 = self._r_t
        return [f0, f1, f2, r1 * f2 - r2 * f1, r2 * f0 - r0 * f2, r0 * f1 - r1 * f0]

    def advance(self, dt: float) -> None:
        """Move the random pull on by dt seconds."""
        p = self.params
        if p.random_std_per_m > 0.0:
            self._x = _gauss_markov_step(self._x, require_positive("dt", dt), 1.0,
                                         p.random_time_constant, self._rng)


__all__ = ["TetherDrag", "TetherParams", "WaterCurrent"]
