"""A 6-DOF inspection-class ROV (VideoRay-like) in Fossen's vectorial form.

Conventions (Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, Wiley 2011 and
2nd ed. 2021; SNAME 1950 notation), as in the rest of rovlib:

* η = [x, y, z, φ, θ, ψ]: position in NED (north, east, down; z is depth, metres) and the zyx
  Euler angles roll φ, pitch θ, yaw ψ (radians). ψ is left continuous (not wrapped); sensors wrap.
* ν = [u, v, w, p, q, r]: body-frame linear and angular velocity; body axes x forward,
  y starboard, z down, origin CO at the centre of buoyancy unless the parameters say otherwise.
* τ = [X, Y, Z, K, M, N]: body-frame forces (N) and moments about CO (N m).

Kinematics (Fossen Ch. 2, Euler angles; the paper's eqs. 17–20; ``rovlib.core.kinematics``):

    η̇ = J(η) ν,   J = diag(R_zyx(Θ), T_zyx(Θ)),

    R_zyx = R_z(ψ) R_y(θ) R_x(φ),
    T_zyx = [[1, sφ tθ, cφ tθ], [0, cφ, -sφ], [0, sφ/cθ, cφ/cθ]].

The (3,3) element of T is cφ/cθ; the paper's eq. (20) prints cθ/cφ (docs/design.md, § Errata). T
is singular at θ = ±90°, where the vehicle raises RovlibError instead of returning inf.

Kinetics (Fossen Chs. 3, 4, 6 and 7; the current enters through the relative velocity as in
Fossen's treatment of irrotational ocean currents, Ch. 8):

    M_RB ν̇ + M_A ν̇_r + C_RB(ν) ν + C_A(ν_r) ν_r + D(ν_r) ν_r + g(η) = τ,

    ν_r = ν - ν_c,  ν_c = [R_zyxᵀ v_c^n; 0],  ν̇_c = [-ω × ν_c,1 + R_zyxᵀ v̇_c^n; 0],

with M = M_RB + M_A symmetric positive definite (checked),

* M_RB = [[m I, -m S(r_g)], [m S(r_g), I_o]], I_o = I_g - m S(r_g)² (Fossen Ch. 3), I_g the
  inertia tensor about the centre of gravity r_g;
* M_A = -diag(X_u̇, Y_v̇, Z_ẇ, K_ṗ, M_q̇, N_ṙ) (SNAME signs: the derivatives are negative);
* C(ν) of any such M by the Sagatun–Fossen parametrisation (Fossen Ch. 3, used for C_RB and
  C_A alike, as PythonVehicleSimulator's ``m2c``): with M = [[M11, M12], [M21, M22]],
  C = [[0, -S(M11 ν1 + M12 ν2)], [-S(M11 ν1 + M12 ν2), -S(M21 ν1 + M22 ν2)]], skew-symmetric, so
  νᵀ C(ν) ν = 0: Coriolis forces do no work. In C_A the two off-diagonal blocks, which carry
  the ideal-fluid Munk moment, are scaled by ``munk_scale`` (0 in both parameter sets below: with
  it at 1 both vehicles pitch over at full speed; see ``VehicleParams``);
* D(ν_r) = -diag(X_u, Y_v, Z_w, K_p, M_q, N_r) - diag(X_|u|u |u_r|, ..., N_|r|r |r|), linear plus
  quadratic damping, positive semi-definite (the coefficients must be ≤ 0, checked);
* g(η) the restoring forces of weight W at r_g and buoyancy B at r_b (Fossen Ch. 4).

Numerically ν̇ = M⁻¹ (τ - C_RB(ν)ν - C_A(ν_r)ν_r - D(ν_r)ν_r - g(η) + M_A ν̇_c), integrated with a
fixed-step classical Runge–Kutta (RK4), default dt = 0.01 s, with the thrusters' propeller lag in
the same state vector (``rovlib.sim.thrusters``; the thrust law and layouts are
``rovlib.control.allocation``'s), tether drag and current from
``rovlib.sim.disturbances``.

Parameter sets (frozen dataclasses, swappable):

* ``VIDEORAY_PRO3``: the VideoRay Pro III hydrodynamic coefficients identified by W. Wang,
  "Autonomous Control of a Differential Thrust Micro ROV", thesis, University of Waterloo,
  2006 (also Wang & Clark, "Modeling and simulation of the VideoRay Pro III underwater vehicle",
  OCEANS 2006), as transcribed by K. DeMarco (SyllogismRXS/syllo-ros,
  videoray/octave/videoray_pro_3_params.m, "obtained from Wei Wang's thesis, page 19"), with the
  rigid-body mass and inertia added. Wang identifies surge, sway, heave and yaw only; roll and pitch
  terms, mass, inertia, centres and buoyancy are assumptions, labelled as such.
* ``BLUEROV2``: C.-J. Wu, "6-DoF Modelling and Control of a Remotely Operated Vehicle", PhD
  thesis, Flinders University, 2018, as used by OsloMet-OceanLab/BlueROV2 (BlueRov_m_script.m),
  with that model's BlueROV2 Heavy thruster geometry.

The paper's vehicle is a VideoRay Pro 4, for which no published coefficient set was found; the
Pro III is its smaller predecessor with the same three-thruster layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rovlib.control.allocation import BLUEROV2_HEAVY_THRUSTERS, VIDEORAY_PRO3_THRUSTERS, ThrusterLayout
from rovlib.core.errors import RovlibError, as_finite, finite_array, require_positive
from rovlib.core.kinematics import COS_THETA_MIN, attitude_transform, rotation_matrix, skew
from rovlib.sim.disturbances import TetherDrag, WaterCurrent
from rovlib.sim.thrusters import PropellerLag

DEFAULT_DT = 0.01


# ---------------------------------------------------------------------------------------------
# Coriolis and centripetal terms
# ---------------------------------------------------------------------------------------------

def coriolis_from_mass(M: np.ndarray, nu: np.ndarray, linear_scale: float = 1.0) -> np.ndarray:
    """C(ν) of a symmetric 6 x 6 mass matrix M (Sagatun–Fossen, Fossen Ch. 3); skew-symmetric.

    ``linear_scale`` multiplies the two off-diagonal blocks -S(M11 ν1 + M12 ν2) (for an added-mass
    matrix they carry the Munk moment); any value keeps C skew-symmetric.
    """
    a = M[:3, :3] @ nu[:3] + M[:3, 3:] @ nu[3:]
    b = M[3:, :3] @ nu[:3] + M[3:, 3:] @ nu[3:]
    C = np.zeros((6, 6))
    Sa = -linear_scale * skew(a)
    C[:3, 3:] = Sa
    C[3:, :3] = Sa
    C[3:, 3:] = -skew(b)
    return C


def _one_term_rows(block: np.ndarray):
    """((column, coefficient) per row) of a matrix whose rows hold one non-zero at most (column
    -1 for a zero row), else None. For such a row any BLAS kernel returns the one product
    exactly, with +0 for a zero (``Vehicle._inner_loop_constants``)."""
    rows = []
    for row in block:
        columns = np.flatnonzero(row)
        if columns.size > 1:
            return None
        rows.append((int(columns[0]), float(row[columns[0]])) if columns.size else (-1, 0.0))
    return tuple(rows)


def _cross(a, b) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _coriolis_force(M: np.ndarray, nu: np.ndarray, linear_scale: float = 1.0) -> np.ndarray:
    """C(ν) ν of :func:`coriolis_from_mass` without forming C (the integrator's inner loop)."""
    nu1, nu2 = nu[:3], nu[3:]
    a = M[:3, :3] @ nu1 + M[:3, 3:] @ nu2
    b = M[3:, :3] @ nu1 + M[3:, 3:] @ nu2
    out = np.empty(6)
    out[:3] = -linear_scale * _cross(a, nu2)
    out[3:] = -linear_scale * _cross(a, nu1) - _cross(b, nu2)
    return out


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------

def _tuple(name: str, value, length: int) -> tuple[float, ...]:
    array = finite_array(name, value)
    if array.shape != (length,):
        raise RovlibError(f"{name} must have {length} values, got shape {array.shape}")
    return tuple(float(v) for v in array)


@dataclass(frozen=True)
class VehicleParams:
    """Rigid-body, hydrodynamic and hydrostatic parameters of one vehicle, SI units.

    ``inertia`` is about the centre of gravity: three principal moments (Ixx, Iyy, Izz) or a full
    3 x 3 tensor (nested tuples). ``r_g`` and ``r_b`` are the centres of gravity and buoyancy in
    the body frame relative to the origin CO. ``added_mass``, ``linear_damping`` and
    ``quadratic_damping`` list (X, Y, Z, K, M, N) derivatives in SNAME signs (all <= 0):
    (X_u̇, Y_v̇, Z_ẇ, K_ṗ, M_q̇, N_ṙ), (X_u, ..., N_r), (X_|u|u, ..., N_|r|r).

    ``munk_scale`` in [0, 1] is the share kept of the linear-velocity (off-diagonal) blocks of the
    added-mass Coriolis matrix C_A, which carry the ideal-fluid Munk moment ν₁ × M_A11 ν₁ and the
    matching added-mass centripetal forces. 1 is Fossen's potential-flow C_A. Either way C_A stays
    skew-symmetric, so the model stays passive.
    """

    name: str
    mass: float
    inertia: tuple
    r_g: tuple[float, float, float]
    r_b: tuple[float, float, float]
    weight: float
    buoyancy: float
    added_mass: tuple[float, ...]
    linear_damping: tuple[float, ...]
    quadratic_damping: tuple[float, ...]
    thrusters: ThrusterLayout
    munk_scale: float = 1.0
    _M: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "mass", require_positive("mass", self.mass))
        set_(self, "weight", require_positive("weight", self.weight))
        set_(self, "buoyancy", require_positive("buoyancy", self.buoyancy))
        inertia = finite_array("inertia", self.inertia)
        if inertia.shape == (3,):
            for axis, value in zip(("Ixx", "Iyy", "Izz"), inertia):
                require_positive(f"inertia {axis}", value)
            inertia = np.diag(inertia)
        elif inertia.shape != (3, 3):
            raise RovlibError(f"inertia must be 3 principal moments or a 3 x 3 tensor, got "
                              f"shape {inertia.shape}")
        if not np.allclose(inertia, inertia.T):
            raise RovlibError("inertia tensor must be symmetric")
        set_(self, "inertia", tuple(tuple(float(v) for v in row) for row in inertia))
        set_(self, "r_g", _tuple("r_g", self.r_g, 3))
        set_(self, "r_b", _tuple("r_b", self.r_b, 3))
        names = {
            "added_mass": ("X_udot", "Y_vdot", "Z_wdot", "K_pdot", "M_qdot", "N_rdot"),
            "linear_damping": ("X_u", "Y_v", "Z_w", "K_p", "M_q", "N_r"),
            "quadratic_damping": ("X_uu", "Y_vv", "Z_ww", "K_pp", "M_qq", "N_rr"),
        }
        for what, labels in names.items():
            values = _tuple(what, getattr(self, what), 6)
            for label, value in zip(labels, values):
                if value > 0.0:
                    raise RovlibError(f"{what} {label} = {value!r} must be <= 0 (SNAME signs: "
                                      f"{'added mass' if what == 'added_mass' else 'damping'} "
                                      "derivatives are negative)")
            set_(self, what, values)
        scale = as_finite("munk_scale", self.munk_scale)
        if not 0.0 <= scale <= 1.0:
            raise RovlibError(f"munk_scale must be in [0, 1], got {self.munk_scale!r}")
        set_(self, "munk_scale", scale)
        if not isinstance(self.thrusters, ThrusterLayout):
            raise RovlibError(f"thrusters must be a ThrusterLayout, got "
                              f"{type(self.thrusters).__name__}")
        M = self.M_RB + self.M_A
        try:
            np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            raise RovlibError(f"mass matrix M = M_RB + M_A of {self.name!r} is not positive "
                              "definite (check mass, inertia and added_mass)") from None
        M.setflags(write=False)
        set_(self, "_M", M)

    @property
    def inertia_tensor(self) -> np.ndarray:
        return np.array(self.inertia)

    @property
    def M_RB(self) -> np.ndarray:
        """Rigid-body mass matrix about CO (Fossen Ch. 3)."""
        m = self.mass
        S = skew(self.r_g)
        M = np.zeros((6, 6))
        M[:3, :3] = m * np.eye(3)
        M[:3, 3:] = -m * S
        M[3:, :3] = m * S
        M[3:, 3:] = self.inertia_tensor - m * S @ S
        return M

    @property
    def M_A(self) -> np.ndarray:
        """Added-mass matrix, -diag(X_u̇, ..., N_ṙ)."""
        return -np.diag(self.added_mass)

    @property
    def M(self) -> np.ndarray:
        """M = M_RB + M_A, symmetric positive definite."""
        return self._M


def _videoray_pro3() -> VehicleParams:
    mass = 3.6  # kg: the "eight-pound unit" of a VideoRay Pro 3 GTO (Police1, "Sub aids cops in
    #             underwater searches", quoting VideoRay). Wang's 1.94 kg "m11" is below any
    #             plausible mass, so his coefficients are read as added mass and this is added.
    # Assumed hull box L x W x H = 0.31 x 0.23 x 0.21 m, uniform density, for the inertia.
    length, width, height = 0.31, 0.23, 0.21
    inertia = (mass * (width**2 + height**2) / 12,  # Ixx, assumed box
               mass * (length**2 + height**2) / 12,  # Iyy, assumed box
               mass * (length**2 + width**2) / 12)  # Izz, assumed box
    weight = mass * 9.81
    return VehicleParams(
        name="VideoRay Pro III (Wang 2006)",
        mass=mass,
        inertia=inertia,
        # Assumed: CG 2 cm below CB (ballast in the skids, float block on top): a VideoRay is very
        # stable in roll and pitch (Hożyń & Żak §3: "hydrostatically stable ... due to its weight
        # distribution").
        r_g=(0.0, 0.0, 0.02),
        r_b=(0.0, 0.0, 0.0),  # CO at the centre of buoyancy (convention)
        weight=weight,
        # The paper, section 3: "The vehicle is neutrally buoyant and hydrostatically stable in the
        # water due to its weight distribution": B = W (stability from the CG below the CB).
        buoyancy=weight,
        added_mass=(
            -1.94,  # X_udot, Wang (2006) p. 19 via DeMarco (published as +1.94, "m11")
            -6.05,  # Y_vdot, Wang (2006)
            -3.95,  # Z_wdot, Wang (2006)
            -1.18e-2,  # K_pdot, assumed equal to N_rdot (roll not identified by Wang)
            -1.18e-2,  # M_qdot, assumed equal to N_rdot (pitch not identified by Wang)
            -1.18e-2,  # N_rdot, Wang (2006)
        ),
        linear_damping=(
            -0.95,  # X_u, Wang (2006)
            -5.87,  # Y_v, Wang (2006)
            -3.70,  # Z_w, Wang (2006)
            -0.023,  # K_p, assumed equal to N_r
            -0.023,  # M_q, assumed equal to N_r
            -0.023,  # N_r, Wang (2006)
        ),
        quadratic_damping=(
            -6.04,  # X_|u|u, Wang (2006)
            -30.73,  # Y_|v|v, Wang (2006)
            -26.36,  # Z_|w|w, Wang (2006)
            -0.45,  # K_|p|p, assumed equal to N_|r|r
            -0.45,  # M_|q|q, assumed equal to N_|r|r
            -0.45,  # N_|r|r, Wang (2006)
        ),
        thrusters=VIDEORAY_PRO3_THRUSTERS,
        # Munk moment dropped (assumption): with the ideal-fluid C_A, (m_A33 - m_A11) u^2 exceeds
        # the restoring W BG above u ~ 0.6 m/s and the vehicle pitches over at full speed, which
        # VideoRays do not; an open-frame bluff body in separated flow keeps little of the
        # potential-flow Munk moment, and Wang's identified model has no such term either.
        munk_scale=0.0,
    )


def _bluerov2() -> VehicleParams:
    return VehicleParams(
        name="BlueROV2 (Wu 2018)",
        mass=11.5,  # kg, Wu (2018) via OsloMet-OceanLab/BlueROV2 BlueRov_m_script.m
        inertia=(0.16, 0.16, 0.16),  # kg m^2, Wu (2018) via OsloMet ("dyadic inertia")
        r_g=(0.0, 0.0, 0.02),  # m, Wu (2018) via OsloMet
        r_b=(0.0, 0.0, 0.0),  # m, Wu (2018) via OsloMet (CO at CB)
        weight=112.8,  # N, Wu (2018) via OsloMet
        buoyancy=114.8,  # N, Wu (2018) via OsloMet (2 N positive)
        added_mass=(-5.5, -12.7, -14.57, -0.12, -0.12, -0.12),  # Wu (2018) via OsloMet
        linear_damping=(-4.03, -6.22, -5.18, -0.07, -0.07, -0.07),  # Wu (2018) via OsloMet
        quadratic_damping=(-18.18, -21.66, -36.99, -1.55, -1.55, -1.55),  # Wu (2018) via OsloMet
        # The OsloMet model's Heavy (8-thruster) geometry; Wu's coefficients are for the
        # BlueROV2 frame, which the Heavy shares.
        thrusters=BLUEROV2_HEAVY_THRUSTERS,
        # Munk moment dropped (assumption, as for the VideoRay): with Wu's added masses the
        # ideal-fluid (m_A33 - m_A11) u^2 beats W BG = 2.3 N m above u ~ 0.5 m/s.
        munk_scale=0.0,
    )


VIDEORAY_PRO3 = _videoray_pro3()
BLUEROV2 = _bluerov2()
PARAMETER_SETS = {"videoray": VIDEORAY_PRO3, "bluerov2": BLUEROV2}


def plant_model(params: VehicleParams):
    """The simulated hull as the controller's axis models (``rovlib.control.vehicle_model``): the truth
    an identification is scored against, never what a controller is given. Inertia is the
    rigid-body plus added term (m − X_u̇, I_z − N_ṙ, m − Z_ẇ); the heave bias is W − B (+ sinks);
    the thrust at full demand is the layout's (``rovlib.control.mixing.capacity``). The tether and the
    couplings between axes are not in it: they are what an identified model absorbs."""
    from rovlib.control import mixing as control
    from rovlib.control.vehicle_model import AxisModel, VehicleModel

    limits = control.capacity(params.thrusters)
    # the slowest propeller that acts on the axis (an axis's column of the allocation matrix)
    acting = np.abs(params.thrusters.allocation_matrix) > 1e-9
    inertia = np.asarray(params.inertia, float)
    izz = float(inertia[2, 2] if inertia.ndim == 2 else inertia[2])
    axes = {}
    for axis, dof, rigid in (("surge", 0, params.mass), ("yaw", 5, izz), ("heave", 2, params.mass)):
        low, high = limits[axis]
        lag = float(np.max(params.thrusters.time_constants[acting[dof]], initial=0.0))
        axes[axis] = AxisModel(inertia=rigid - params.added_mass[dof],
                               linear=-params.linear_damping[dof],
                               quadratic=-params.quadratic_damping[dof],
                               bias=params.weight - params.buoyancy if axis == "heave" else 0.0,
                               forward=high, reverse=-low, lag=lag)
    return VehicleModel(**axes, name=params.name, source="the simulator's parameter set")


# ---------------------------------------------------------------------------------------------
# The vehicle
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Trajectory:
    """Time series of a run: t (k,), eta (k, 6), nu (k, 6), n (k, thrusters)."""

    t: np.ndarray
    eta: np.ndarray
    nu: np.ndarray
    n: np.ndarray


class Vehicle:
    """A simulated ROV: state η, ν (and thruster speeds n), stepped with RK4.

    ``current`` is a :class:`~rovlib.sim.disturbances.WaterCurrent`, a constant NED velocity
    (3 numbers) or None; ``tether`` a :class:`~rovlib.sim.disturbances.TetherDrag` or None.
    """

    def __init__(self, params: VehicleParams = VIDEORAY_PRO3, *, dt: float = DEFAULT_DT,
                 eta0=None, nu0=None, current=None, tether: TetherDrag | None = None,
                 t0: float = 0.0):
        if not isinstance(params, VehicleParams):
            raise RovlibError(f"params must be VehicleParams, got {type(params).__name__}")
        self.params = params
        self.dt = require_positive("dt", dt)
        self.layout = params.thrusters
        self._lag = PropellerLag(self.layout)
        M = params.M
        self.M = M
        self.M_inv = np.linalg.inv(M)
        self._M_RB = params.M_RB
        self._M_A = params.M_A
        self._munk = params.munk_scale
        self._d_lin = -np.array(params.linear_damping)
        self._d_quad = -np.array(params.quadratic_damping)
        self._W, self._B = params.weight, params.buoyancy
        self._rg, self._rb = np.array(params.r_g), np.array(params.r_b)
        if current is None or isinstance(current, WaterCurrent):
            self.current = current
        else:
            self.current = WaterCurrent(current)
        if tether is not None and not isinstance(tether, TetherDrag):
            raise RovlibError(f"tether must be TetherDrag or None, got {type(tether).__name__}")
        self.tether = tether
        self._inner_loop_constants()
        self.reset(eta0, nu0, t0=t0)

    def _inner_loop_constants(self) -> None:
        """The numbers ``step``'s inner loop reads, taken once from the model's own.

        The derivative there does the model terms' floating-point operations in their order, on
        Python floats where NumPy's per-call cost exceeds the arithmetic (docs/design.md, §
        Simulator speed). Every matrix-vector product with more than one non-zero term per row
        stays the NumPy product it was, on the same blocks: the BLAS kernel behind it fuses
        multiply-adds, so a written-out sum would differ in the last bit. The two products
        written out are exact whatever the kernel: M_RB's upper-left block is m I and M_A is
        diagonal (``VehicleParams`` builds them so), so each row holds one product, and the zero
        terms only turn a -0 into +0 (``+ 0.0`` below does the same).
        """
        M_RB, M_A = self._M_RB, self._M_A
        self._rb_m = tuple(float(M_RB[i, i]) for i in range(3))
        self._rb_12, self._rb_21, self._rb_22 = M_RB[:3, 3:], M_RB[3:, :3], M_RB[3:, 3:]
        # the other blocks of M_RB written out too where each row has one term at most (CG on
        # a body axis, principal inertia: both parameter sets), else left to NumPy
        rows = [_one_term_rows(block) for block in (self._rb_12, self._rb_21, self._rb_22)]
        self._rb_rows = None if None in rows else tuple(rows)
        self._a_diag = tuple(float(M_A[i, i]) for i in range(6))
        W, B = self._W, self._B
        xg, yg, zg = self._rg
        xb, yb, zb = self._rb
        # restoring()'s coefficients, as its expressions group them
        self._g_coeff = (W - B, -(W - B), -(yg * W - yb * B), zg * W - zb * B,
                         xg * W - xb * B, -(xg * W - xb * B), yg * W - yb * B)
        self._d_lin_t = tuple(float(v) for v in self._d_lin)
        self._d_quad_t = tuple(float(v) for v in self._d_quad)
        layout = self.layout
        self._n_max_t = tuple(float(v) for v in layout.n_max)
        self._k_fwd = tuple(float(s.k_forward) for s in layout.thrusters)
        self._k_rev = tuple(float(s.k_reverse) for s in layout.thrusters)
        self._lagged_t = tuple(bool(v) for v in self._lag.lagged)
        self._T_safe_t = tuple(float(v) for v in self._lag.T_safe)
        self._any_lagless = not all(self._lagged_t)

    # -- state ------------------------------------------------------------------------------
    def reset(self, eta0=None, nu0=None, n0=None, *, t0: float = 0.0) -> None:
        """Put the vehicle at η0, ν0 (default rest at the origin), thrusters at n0 (default 0)."""
        self._eta = np.zeros(6) if eta0 is None else finite_array("eta0", eta0, (6,)).copy()
        self._nu = np.zeros(6) if nu0 is None else finite_array("nu0", nu0, (6,)).copy()
        self._n = np.zeros(self.layout.count) if n0 is None else \
            finite_array("n0", n0, (self.layout.count,)).copy()
        self.t = as_finite("t0", t0)
        attitude_transform(self._eta[3], self._eta[4])  # singular start -> RovlibError now

    @property
    def eta(self) -> np.ndarray:
        return self._eta.copy()

    @property
    def nu(self) -> np.ndarray:
        return self._nu.copy()

    @property
    def n(self) -> np.ndarray:
        """Thruster propeller speeds (the lagged state), in each thruster's n units."""
        return self._n.copy()

    # -- model terms ------------------------------------------------------------------------
    def restoring(self, eta) -> np.ndarray:
        """g(η): restoring forces of weight and buoyancy (Fossen Ch. 4)."""
        phi, theta = eta[3], eta[4]
        cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        W, B = self._W, self._B
        xg, yg, zg = self._rg
        xb, yb, zb = self._rb
        return np.array([
            (W - B) * st,
            -(W - B) * ct * sf,
            -(W - B) * ct * cf,
            -(yg * W - yb * B) * ct * cf + (zg * W - zb * B) * ct * sf,
            (zg * W - zb * B) * st + (xg * W - xb * B) * ct * cf,
            -(xg * W - xb * B) * ct * sf - (yg * W - yb * B) * st,
        ])

    def damping(self, nu_r) -> np.ndarray:
        """D(ν_r) ν_r: linear plus quadratic damping force (6,)."""
        return (self._d_lin + self._d_quad * np.abs(nu_r)) * nu_r

    def coriolis(self, nu, nu_r=None) -> np.ndarray:
        """C_RB(ν) ν + C_A(ν_r) ν_r (6,); ν_r defaults to ν (no current)."""
        nu = np.asarray(nu, dtype=float)
        nu_r = nu if nu_r is None else np.asarray(nu_r, dtype=float)
        return _coriolis_force(self._M_RB, nu) + _coriolis_force(self._M_A, nu_r, self._munk)

    def dynamics(self, eta, nu, tau, current=None, current_rate=None):
        """(η̇, ν̇) at a state under the total generalised force τ (6,) (thrust, tether, ...).

        ``current`` is the NED current velocity (3,) (default none), ``current_rate`` its NED
        time derivative (default 0, a constant current).
        """
        eta = finite_array("eta", eta, (6,))
        nu = finite_array("nu", nu, (6,))
        tau = finite_array("tau", tau, (6,))
        vc = None if current is None else finite_array("current", current, (3,))
        vc_dot = None if current_rate is None else finite_array("current_rate", current_rate, (3,))
        return self._dynamics(eta, nu, tau, vc, vc_dot)

    def _dynamics(self, eta, nu, tau, vc, vc_dot, R=None):
        R = rotation_matrix(eta[3], eta[4], eta[5]) if R is None else R
        T = attitude_transform(eta[3], eta[4])
        eta_dot = np.concatenate([R @ nu[:3], T @ nu[3:]])
        forcing = tau - self.restoring(eta) - _coriolis_force(self._M_RB, nu)
        if vc is None:
            nu_r = nu
        else:
            nu_c = np.zeros(6)
            nu_c[:3] = R.T @ vc
            nu_r = nu - nu_c
            nu_c_dot = np.zeros(6)
            nu_c_dot[:3] = -_cross(nu[3:], nu_c[:3])
            if vc_dot is not None:
                nu_c_dot[:3] += R.T @ vc_dot
            forcing = forcing + self._M_A @ nu_c_dot
        forcing = forcing - _coriolis_force(self._M_A, nu_r, self._munk) - self.damping(nu_r)
        return eta_dot, self.M_inv @ forcing

    def kinetic_energy(self, nu=None) -> float:
        """½ νᵀ M ν (J)."""
        nu = self._nu if nu is None else finite_array("nu", nu, (6,))
        return 0.5 * float(nu @ self.M @ nu)

    # -- stepping ---------------------------------------------------------------------------
    def _input_kind(self, u: np.ndarray, kind: str | None) -> str:
        if kind is not None:
            if kind not in ("tau", "commands"):
                raise RovlibError(f"kind must be 'tau' or 'commands', got {kind!r}")
            return kind
        count = self.layout.count
        if u.shape == (6,) and count != 6:
            return "tau"
        if u.shape == (count,) and count != 6:
            return "commands"
        if u.shape == (6,):
            raise RovlibError("input has 6 values and the vehicle has 6 thrusters: pass "
                              "kind='tau' or kind='commands'")
        raise RovlibError(f"input must be tau (6 values) or {count} thruster commands, got "
                          f"shape {u.shape}")

    def step(self, u, dt: float | None = None, kind: str | None = None):
        """Advance one RK4 step under ``u`` held for dt; returns (η, ν) after it.

        ``u`` is either τ (6 values, N and N m, replacing the thrusters' force) or one command
        in [-1, 1] per thruster (saturated), told apart by length or by ``kind``
        ('tau' / 'commands'). Tether drag and current act in both cases.
        """
        dt = self.dt if dt is None else require_positive("dt", dt)
        u = finite_array("step input u", u)
        kind = self._input_kind(u, kind)
        layout = self.layout
        vc = None if self.current is None else self.current.velocity()
        tether = self.tether
        if kind == "tau":
            if u.shape != (6,):  # given kind='tau' explicitly
                raise RovlibError(f"tau must have 6 values, got shape {u.shape}")
            tau_in, target = u.tolist(), None
        else:
            if u.shape == (layout.count,):  # check_commands: u is finite already, clip it
                commands = [-1.0 if x < -1.0 else 1.0 if x > 1.0 else x for x in u.tolist()]
            else:
                commands = layout.check_commands(u).tolist()  # raises on the wrong length
            if self._any_lagless:
                lagless = layout.time_constants <= 0.0
                self._n[lagless] = (np.array(commands) * layout.n_max)[lagless]
            # the lag's n_cmd = u n_max (PropellerLag.n_dot), the same for the four stages
            target = [c * m for c, m in zip(commands, self._n_max_t)]
            tau_in = None
        derivative = self._derivative
        R, T = np.empty((3, 3)), np.empty((3, 3))  # filled by each stage (cheaper than np.array)
        matrices = (R, R.reshape(9), R.T, T, T.reshape(9))
        h = 0.5 * dt
        eta, nu, n = self._eta.tolist(), self._nu.tolist(), self._n.tolist()
        e1, v1, n1 = derivative(eta, nu, n, tau_in, target, vc, matrices)
        e2, v2, n2 = derivative([x + h * k for x, k in zip(eta, e1)],
                                [x + h * k for x, k in zip(nu, v1)],
                                [x + h * k for x, k in zip(n, n1)], tau_in, target, vc, matrices)
        e3, v3, n3 = derivative([x + h * k for x, k in zip(eta, e2)],
                                [x + h * k for x, k in zip(nu, v2)],
                                [x + h * k for x, k in zip(n, n2)], tau_in, target, vc, matrices)
        e4, v4, n4 = derivative([x + dt * k for x, k in zip(eta, e3)],
                                [x + dt * k for x, k in zip(nu, v3)],
                                [x + dt * k for x, k in zip(n, n3)], tau_in, target, vc, matrices)
        sixth = dt / 6.0
        new = [[x + sixth * (((a + 2.0 * b) + 2.0 * c) + d) for x, a, b, c, d in zip(*parts)]
               for parts in ((eta, e1, e2, e3, e4), (nu, v1, v2, v3, v4), (n, n1, n2, n3, n4))]
        isfinite = math.isfinite
        if not all(isfinite(x) for part in new for x in part):
            raise RovlibError(f"simulation diverged at t = {self.t:.3f} s; reduce dt "
                              f"(now {dt!r} s)")
        self._eta, self._nu = np.array(new[0]), np.array(new[1])
        # np.clip(n, -n_max, n_max): max(n, -n_max), then min(., n_max), element by element
        self._n = np.array([-m if x < -m else m if x > m else x
                            for x, m in zip(new[2], self._n_max_t)])
        if self.current is not None:
            self.current.advance(dt)
        if tether is not None:
            tether.advance(dt)
        self.t += dt
        return self.eta, self.nu

    def _derivative(self, eta: list, nu: list, n: list, tau_in, target, vc, matrices):
        """(η̇, ν̇, ṅ) of ``step``'s RK4 as lists: ``_dynamics`` with the thrust, the tether and
        the lag, operation for operation (see ``_inner_loop_constants``). ``tau_in`` is τ (a
        list) or None for the thrusters' own; ``target`` the lag's n_cmd (a list) or None."""
        cos, sin = math.cos, math.sin
        phi, theta, psi = eta[3], eta[4], eta[5]
        cf, sf = cos(phi), sin(phi)
        ct, st = cos(theta), sin(theta)
        cp, sp = cos(psi), sin(psi)
        # rotation_matrix(φ, θ, ψ) and attitude_transform(φ, θ), as written there
        R, R_flat, R_T, T, T_flat = matrices  # step's 3 x 3 arrays and views of them
        R_flat[:] = (cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st,
                           sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf,
                           -st, ct * sf, ct * cf)
        u, v, w, p, q, r = nu
        state = np.array(nu)
        linear, angular = state[:3], state[3:]  # as _dynamics's nu[:3], nu[3:]
        velocity_ned = R.dot(linear)
        if target is None:
            tau = tau_in
            n_dot = [0.0] * len(n)
        else:
            # allocation._thrust: n clipped to ±n_max, F = k n |n| (k forward or reverse)
            thrust = []
            for x, m, kf, kr in zip(n, self._n_max_t, self._k_fwd, self._k_rev):
                x = -m if x < -m else m if x > m else x  # np.clip's max(x, -m), then min
                thrust.append((kf if x >= 0.0 else kr) * x * abs(x))
            tau = self.layout.allocation_matrix.dot(np.array(thrust)).tolist()
            # PropellerLag.n_dot
            n_dot = [(c - x) / lag if lagged else 0.0
                     for c, x, lag, lagged in zip(target, n, self._T_safe_t, self._lagged_t)]
        tether = self.tether
        if tether is not None:
            pull = tether._tau_terms(eta, velocity_ned if vc is None else velocity_ned - vc, R_T)
            tau = [a + b for a, b in zip(tau, pull)]
        ct_check = cos(theta)
        if abs(ct_check) < COS_THETA_MIN:
            attitude_transform(phi, theta)  # raises the singular-pitch RovlibError
        tt = math.tan(theta)
        T_flat[:] = (1.0, sf * tt, cf * tt, 0.0, cf, -sf, 0.0, sf / ct_check, cf / ct_check)
        eta_dot = velocity_ned.tolist() + T.dot(angular).tolist()
        # restoring(η)
        c0, c1, c2, c3, c4, c5, c6 = self._g_coeff
        g = (c0 * st, c1 * ct * sf, c1 * ct * cf, c2 * ct * cf + c3 * ct * sf,
             c3 * st + c4 * ct * cf, c5 * ct * sf - c6 * st)
        # _coriolis_force(M_RB, ν): a = M11 ν1 + M12 ν2, b = M21 ν1 + M22 ν2
        m0, m1, m2 = self._rb_m
        if self._rb_rows is None:
            a12 = self._rb_12.dot(angular).tolist()
            b1, b2 = self._rb_21.dot(linear).tolist(), self._rb_22.dot(angular).tolist()
        else:
            rows12, rows21, rows22 = self._rb_rows
            a12 = [0.0 if j < 0 else c * nu[3 + j] + 0.0 for j, c in rows12]
            b1 = [0.0 if j < 0 else c * nu[j] + 0.0 for j, c in rows21]
            b2 = [0.0 if j < 0 else c * nu[3 + j] + 0.0 for j, c in rows22]
        a0, a1, a2 = (m0 * u + 0.0) + a12[0], (m1 * v + 0.0) + a12[1], (m2 * w + 0.0) + a12[2]
        b0, b1, b2 = b1[0] + b2[0], b1[1] + b2[1], b1[2] + b2[2]
        coriolis = (-(a1 * r - a2 * q), -(a2 * p - a0 * r), -(a0 * q - a1 * p),
                    -(a1 * w - a2 * v) - (b1 * r - b2 * q),
                    -(a2 * u - a0 * w) - (b2 * p - b0 * r),
                    -(a0 * v - a1 * u) - (b0 * q - b1 * p))
        forcing = [(x - y) - z for x, y, z in zip(tau, g, coriolis)]
        d = self._a_diag
        if vc is None:
            ur, vr, wr = u, v, w
        else:
            c = R_T.dot(vc).tolist()  # ν_c,1 = Rᵀ v_c^n
            ur, vr, wr = u - c[0], v - c[1], w - c[2]
            # + M_A ν̇_c, ν̇_c,1 = -ω × ν_c,1 (a constant current): M_A is diagonal
            rate = (-(q * c[2] - r * c[1]), -(r * c[0] - p * c[2]), -(p * c[1] - q * c[0]))
            forcing = [forcing[0] + (d[0] * rate[0] + 0.0), forcing[1] + (d[1] * rate[1] + 0.0),
                       forcing[2] + (d[2] * rate[2] + 0.0), forcing[3] + (d[3] * 0.0 + 0.0),
                       forcing[4] + (d[4] * 0.0 + 0.0), forcing[5] + (d[5] * 0.0 + 0.0)]
        # _coriolis_force(M_A, ν_r, munk) - D(ν_r) ν_r; ν_r,2 = ν_2
        a0, a1, a2 = d[0] * ur + 0.0, d[1] * vr + 0.0, d[2] * wr + 0.0
        b0, b1, b2 = d[3] * p + 0.0, d[4] * q + 0.0, d[5] * r + 0.0
        s = -self._munk
        added = (s * (a1 * r - a2 * q), s * (a2 * p - a0 * r), s * (a0 * q - a1 * p),
                 s * (a1 * wr - a2 * vr) - (b1 * r - b2 * q),
                 s * (a2 * ur - a0 * wr) - (b2 * p - b0 * r),
                 s * (a0 * vr - a1 * ur) - (b0 * q - b1 * p))
        relative = (ur, vr, wr, p, q, r)
        forcing = [(f - c) - (dl + dq * abs(x)) * x for f, c, dl, dq, x in
                   zip(forcing, added, self._d_lin_t, self._d_quad_t, relative)]
        return eta_dot, self.M_inv.dot(np.array(forcing)).tolist(), n_dot

    def run(self, u, duration: float, dt: float | None = None,
            kind: str | None = None) -> Trajectory:
        """Hold ``u`` for ``duration`` seconds; the trajectory includes the starting state."""
        duration = require_positive("duration", duration)
        dt = self.dt if dt is None else require_positive("dt", dt)
        steps = int(round(duration / dt))
        if steps < 1:
            raise RovlibError(f"duration {duration!r} s is shorter than one step of {dt!r} s")
        t = np.empty(steps + 1)
        etas = np.empty((steps + 1, 6))
        nus = np.empty((steps + 1, 6))
        ns = np.empty((steps + 1, self.layout.count))
        t[0], etas[0], nus[0], ns[0] = self.t, self._eta, self._nu, self._n
        for k in range(1, steps + 1):
            self.step(u, dt, kind)
            t[k], etas[k], nus[k], ns[k] = self.t, self._eta, self._nu, self._n
        return Trajectory(t, etas, nus, ns)


# ---------------------------------------------------------------------------------------------
# Characteristics measured from simulation
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class StepResponse:
    """Steady value of a velocity under a full-thrust step and its 63 % rise time."""

    steady: float  # m/s or rad/s
    rise_time_63: float  # s, from the command step (includes the thruster lag)
    predicted: float  # steady value from the damping equation alone (root, brentq)


@dataclass(frozen=True)
class VehicleCharacteristics:
    """What :func:`characterise` measures, SI units."""

    name: str
    surge: StepResponse  # full ahead
    surge_reverse: StepResponse  # full astern (negative)
    heave_down: StepResponse  # full dive (positive w), buoyancy included
    heave_up: StepResponse  # full rise (negative w), buoyancy included
    yaw: StepResponse  # largest pure-yaw demand the mixer meets, rad/s


def _rise_time(t: np.ndarray, x: np.ndarray, steady: float) -> float:
    target = 0.632 * steady
    reached = np.nonzero(np.abs(x) >= abs(target))[0]
    if reached.size == 0:
        return math.nan
    k = int(reached[0])
    if k == 0:
        return float(t[0])
    # linear interpolation between the samples either side
    x0, x1 = abs(x[k - 1]), abs(x[k])
    frac = (abs(target) - x0) / (x1 - x0) if x1 != x0 else 0.0
    return float(t[k - 1] + frac * (t[k] - t[k - 1]) - t[0])


def _damping_root(force: float, lin: float, quad: float) -> float:
    """The speed s with force + lin s + quad s|s| = 0 (SNAME coefficients <= 0), by brentq."""
    from scipy.optimize import brentq

    if force == 0.0:
        return 0.0
    if lin == 0.0 and quad == 0.0:
        raise RovlibError("no steady speed: no damping in this degree of freedom")

    def f(s):
        return force + lin * s + quad * s * abs(s)

    bound = 1.0
    while math.copysign(1.0, f(math.copysign(bound, force))) == math.copysign(1.0, force):
        bound *= 2.0
    lo, hi = sorted((0.0, math.copysign(bound, force)))
    return float(brentq(f, lo, hi, xtol=1e-12))


def characterise(params: VehicleParams = VIDEORAY_PRO3, *, dt: float = DEFAULT_DT,
                 duration: float = 20.0) -> VehicleCharacteristics:
    """Top speeds, yaw rate and 63 % rise times of a vehicle from simulated step responses.

    Each response starts at rest, upright, and holds the mixer's commands for the largest demand
    in one degree of freedom (``ThrusterLayout.mix`` with a demand far beyond reach), so the
    thrusters saturate; the steady value is the velocity at the end of ``duration`` seconds, the
    rise time the first time the velocity reaches 63.2 % of it (thruster lag included).
    ``predicted`` solves the one-DOF damping equation for the settled thrust (and, in heave, the
    net buoyancy) independently of the simulation.
    """
    if not isinstance(params, VehicleParams):
        raise RovlibError(f"params must be VehicleParams, got {type(params).__name__}")
    layout = params.thrusters
    big = 1e9
    lin = params.linear_damping
    quad = params.quadratic_damping
    net_down = params.weight - params.buoyancy

    def response(demand: dict, dof: int, extra_force: float = 0.0) -> StepResponse:
        commands = layout.mix(**demand)
        vehicle = Vehicle(params, dt=dt)
        run = vehicle.run(commands, duration)
        x = run.nu[:, dof]
        steady = float(x[-1])
        settled_force = float(layout.tau(commands * layout.n_max)[dof]) + extra_force
        return StepResponse(steady=steady, rise_time_63=_rise_time(run.t, x, steady),
                            predicted=_damping_root(settled_force, lin[dof], quad[dof]))

    return VehicleCharacteristics(
        name=params.name,
        surge=response({"surge": big}, 0),
        surge_reverse=response({"surge": -big}, 0),
        heave_down=response({"heave": big}, 2, net_down),
        heave_up=response({"heave": -big}, 2, net_down),
        yaw=response({"yaw": big}, 5),
    )


KNOT = 1852.0 / 3600.0  # m/s

__all__ = ["BLUEROV2", "DEFAULT_DT", "KNOT", "PARAMETER_SETS", "StepResponse", "Trajectory",
           "VIDEORAY_PRO3", "Vehicle", "VehicleCharacteristics", "VehicleParams", "characterise",
           "coriolis_from_mass", "plant_model"]
