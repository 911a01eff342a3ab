"""Identifying a vehicle's plant model from its logged flights: what ``rovlib identify`` does
(docs/design.md, § Identification; both simulated hulls measured in ``results/identification.md``).

The model is ``rovlib.control.vehicle_model``'s, one first-order equation per controlled axis in its body
velocity x (surge u m/s, yaw rate r rad/s, heave w m/s, + down):

    M ẋ = τ(t) − D₁ x − D₂ x|x| + b                                    (1)

with τ the thrusters' force (or moment) on that axis, M the inertia (rigid body and added mass),
D₁ and D₂ the linear and quadratic damping and b a steady force (Fossen, *Handbook of Marine Craft
Hydrodynamics and Motion Control*, Wiley 2011, §6.4, one degree of freedom at a time).

What a fit reads from a run log (``rovlib.recordings.runlog``, columns ``rovlib.live.loop.LOG_COLUMNS``) is only
what a real vehicle logs — never the simulator's truth columns (``heading_deg``, ``surge_m_s``,
``distance_m``, NaN on a real vehicle):

* the loop's normalised demands ``surge_command``, ``yaw_command``, ``heave_command``: row k's is
  what the thrusters were given from t_k to t_{k+1} (``rovlib.live.loop.fly`` reads the sensors,
  decides, then applies the commands for one period). Signs (``rovlib.live.piloting.Pilot.step``,
  ``rovlib.control.mixing.normalised_mix``): heave + pushes down (w and the depth grow), yaw + turns the
  heading up (the compass clockwise, r > 0);
* surge: the vision's raw surge ``surge_raw_m_s`` (NaN where vision was not valid). Raw, not the
  Kalman filter's ``surge_filtered_m_s``: the filter's own dynamics (eqs. 21–25) would be fitted
  as the hull's — its lag read as inertia — and its smoothing correlates the errors. The raw value
  is the camera's mean twist over the frame interval (``rovlib.vision.motion``), so the model's mean of u
  over [t_{k−1}, t_k] is what it is compared with; a simulator log flown with
  ``measurement="truth"`` (its metadata says so) holds the instant u(t_k) instead;
* yaw: the heading ψ from ``compass_deg`` (unwrapped), ψ̇ = r (a level vehicle);
* heave: the depth z from ``depth_sensor_m``, ż = w.

The thrust. With the thrusters named (``thrusters``: a layout of ``rovlib.control.allocation.LAYOUTS``,
the user's datasheet) each loop's demands become force as the loop made them:
``normalised_mix`` → thruster commands → the propellers' first-order lag of the layout's time
constants (``rovlib.sim.thrusters``' law, solved exactly within a period) → F = k n|n| → τ = B F;
the file's thrust at full demand is the layout's capacity (``rovlib.control.mixing.capacity``). Without,
the thrust is unknown (``thrust_known: false``): τ is the demand itself, every term per unit of
demand, through a propeller lag of ``lag_s`` (default 0: the fitted inertia then absorbs the lag).

The method: output error (Ljung, *System Identification: Theory for the User*, 2nd ed. 1999,
§4.2 and §7.3; Klein & Morelli, *Aircraft System Identification*, AIAA 2006, ch. 6). Equation (1)
is integrated (classical RK4, ``SUBSTEPS`` steps a period) under the logged thrust and its output
(u; ψ or z) compared with the measured one; ``scipy.optimize.least_squares`` (trust region
reflective; M > 0, D₁, D₂ ≥ 0) minimises the squared differences. An equation-error fit
(regressing a differentiated measurement on the terms) is faster but biased: the noise of a
differentiated compass or depth sits in the regressors (errors in variables) and pulls the terms
towards zero. The flight is cut into segments (``SEGMENT_S``: 5 s for surge and yaw, 10 s for
heave) that restart the integration from a state of their own (the velocity, and for yaw and
heave the position: nuisance parameters fitted with the hull's terms), so that a slow disturbance
or a gap in the log cannot build up into a drift; each yaw segment also has a steady moment of its
own (``SEGMENT_BIAS``: the tether's, below; the reported b is their mean). A segment ends where
the log's clock skips, and for heave where the vision's distance from the bottom is under
``BOTTOM_CLEARANCE_M`` (the bottom stops the vehicle: a force (1) does not have). There is no
outlier rejection: vision's own checks (``rovlib.vision.pipeline``, ``rovlib.live.loop``) decide what is valid,
and the largest residuals of a clean flight are its transients, which carry the inertia.

Uncertainty. The residuals of an output-error fit are correlated in time (a model error
integrates), so the textbook covariance s²(JᵀJ)⁻¹ (J the Jacobian at the solution, s² the residual
variance) is too small. Each term's standard deviation is the larger of that and the
cluster-robust ("sandwich") covariance with the segments as the clusters, (JᵀJ)⁻¹ (Σ_g J_gᵀ r_g
r_gᵀ J_g) (JᵀJ)⁻¹ · G/(G−1) (Liang & Zeger, *Biometrika* 73, 1986; Cameron & Miller, *J. Human
Resources* 50, 2015): any correlation within a segment, segments independent — the analytic
counterpart of a bootstrap over segments. Neither says anything about a bias: what the model
leaves out (next) can move a term by more than σ.

What the fit absorbs. The tether's drag (``rovlib.sim.disturbances``: linear and quadratic in the
speed, growing with the paid-out length) adds to the surge damping; its wandering pull, at an
attachment behind the centre, makes a moment that changes with the heading (the yaw segments'
own moments take it) and a surge force left in the residual and in b; the couplings between axes
— the pitch a surge thrust makes on a vehicle whose thrusters sit below its centre, a turn's sway
— and, without the layout, the mixer's saturation and the propeller lag are read as the hull's.

Refusals (one line naming the axis and what to fly): fewer than ``MIN_SAMPLES`` valid
measurements; a demand that never moves (standard deviation under ``MIN_DEMAND_STD``); after the
fit, a model that explains less than ``MIN_EXPLAINED`` of the variation a steady speed (surge) or
rate (yaw, heave) per segment leaves — a flight that held the axis still, whose fit, precise or
not, is of the sensor's noise; the inertia, or the drag at the speed flown (the 95th percentile of
|x|), with a relative σ over ``MAX_RELATIVE_SIGMA``; a damping term that carries at least
``MIN_SHARE`` of that drag with a relative σ over ``MAX_TERM_SIGMA`` (the speeds flown too alike
to tell linear from quadratic damping). A term below that share (the yaw's linear damping, a few
per cent of the drag at any rate where the tether's moment does not drown it) is kept with its σ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from rovlib.core.errors import RovlibError, require_non_negative
from rovlib.control.vehicle_model import AXES, FITTED, AxisModel, VehicleModel

DEMANDS = {"surge": "surge_command", "yaw": "yaw_command", "heave": "heave_command"}
MEASURED = {"surge": "surge_raw_m_s", "yaw": "compass_deg", "heave": "depth_sensor_m"}
# the unit of each axis's measured output, in which its residual is reported
MEASURED_UNITS = {"surge": "m/s", "yaw": "rad", "heave": "m"}
MEASURED_NAMES = {"surge": "vision surge", "yaw": "compass heading", "heave": "depth"}
SPEED_UNITS = {"surge": "m/s", "yaw": "rad/s", "heave": "m/s"}
DOF = {"surge": 0, "yaw": 5, "heave": 2}

SUBSTEPS = 5  # RK4 steps a loop period: 0.04 s at 5 Hz, under half the fastest yaw time constant
# each segment restarts from a fitted state of its own, this long at most (s): short where a slow
# disturbance (the tether's pull) would otherwise build up, longer for the slow heave
SEGMENT_S = {"surge": 5.0, "yaw": 5.0, "heave": 10.0}
# a steady moment of its own in each yaw segment: the tether's pull at its attachment behind the
# centre makes a moment that changes with the heading and wanders, as large as the yaw drag at the
# rates the linear term shows at; surge and heave keep one b (a segment's own would take the
# place of the drag in a segment flown at one speed)
SEGMENT_BIAS = {"surge": False, "yaw": True, "heave": False}
BOTTOM_CLEARANCE_M = 0.1  # vision's distance under this: the bottom may be holding the vehicle
MIN_SAMPLES = 100  # valid measurements an axis needs
MIN_DEMAND_STD = 0.001  # the demand's standard deviation under this: nothing was asked of the axis
MAX_RELATIVE_SIGMA = 0.2  # of the inertia and of the drag at the speed flown
MIN_EXPLAINED = 0.5  # of the variation a steady speed or rate per segment leaves
MIN_SHARE = 0.2  # a damping term with this share of that drag must be pinned down itself,
MAX_TERM_SIGMA = 0.3  # to this relative σ
DIVERGED = 1e3  # the residual of an output the integration lost (far beyond any fit's)

# what to fly when an axis is refused
FLY = {"surge": "fly surge sweeps to several speeds, ahead and astern, with the camera seeing the "
                "bottom (rovlib live --scenario identification)",
       "yaw": "fly heading steps of several sizes and turns at several rates "
              "(rovlib live --scenario identification)",
       "heave": "fly distance steps and sweeps at several rates, clear of the bottom "
                "(rovlib live --scenario identification)"}
UNITS = {  # of inertia, linear, quadratic, bias, with the thrust known
    "surge": ("kg", "N s/m", "N s²/m²", "N"),
    "yaw": ("kg m²", "N m s/rad", "N m s²/rad²", "N m"),
    "heave": ("kg", "N s/m", "N s²/m²", "N"),
}


# ---------------------------------------------------------------------------------------------
# What a log gives
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Flight:
    """One run log as the fit reads it: loop times ``t`` (s), the demands held over each period
    (``demands[:, i]`` for the axis ``AXES[i]``), the measured outputs (surge m/s, yaw heading rad
    unwrapped, heave depth m; NaN where missing), where vision saw the bottom too close, and
    whether the logged surge is the instant value (a truth-fed simulator log)."""

    name: str
    t: np.ndarray
    demands: np.ndarray
    measured: dict
    near_bottom: np.ndarray
    instant_surge: bool = False
    truncated: bool = False

    @property
    def period(self) -> float:
        return float(np.median(np.diff(self.t)))


def read_flight(path) -> Flight:
    """The run log at ``path`` (``rovlib.recordings.runlog.read_log``) as a ``Flight``."""
    from rovlib.recordings import runlog

    return flight(runlog.read_log(path), str(path))


def flight(record, name: str = "", instant_surge: bool | None = None) -> Flight:
    """A run log already read (``rovlib.recordings.runlog.RunRecord`` or ``rovlib.live.loop.Log``) as a
    ``Flight``; a missing column or a clock that does not run forward is a RovlibError naming
    the log. ``instant_surge``: the logged surge is the instant value (a simulator flight with
    ``measurement="truth"``); None reads it from the log's metadata (a ``Log`` in memory has
    none: vision's interval mean)."""
    name = name or str(getattr(record, "path", "") or "the log")
    needed = ("t",) + tuple(DEMANDS.values()) + tuple(MEASURED.values())
    for column in needed:
        if column not in record:
            raise RovlibError(f"run log {name} lacks the column {column!r} (identify needs "
                              f"t, the three demands and {', '.join(MEASURED.values())})")

    def column(key):
        try:
            return np.asarray(record[key], float)
        except (TypeError, ValueError):
            raise RovlibError(f"run log {name}: column {key!r} is not numbers") from None

    t = column("t")
    if len(t) < 3:
        raise RovlibError(f"run log {name} has {len(t)} rows: a flight to identify from has "
                          "hundreds")
    if not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0):
        raise RovlibError(f"run log {name}: the times t must be finite and increasing")
    demands = np.column_stack([column(DEMANDS[a]) for a in AXES])
    heading = column(MEASURED["yaw"])
    finite = np.isfinite(heading)
    unwrapped = np.full_like(heading, math.nan)
    # unwrapped over the readings there are: the heading moves a few degrees a loop, so a jump
    # of over 180° between two readings is the wrap at 0/360
    unwrapped[finite] = np.unwrap(np.radians(heading[finite]))
    measured = {"surge": column(MEASURED["surge"]), "yaw": unwrapped,
                "heave": column(MEASURED["heave"])}
    if "distance_raw_m" in record:
        distance = column("distance_raw_m")
        near = np.isfinite(distance) & (distance < BOTTOM_CLEARANCE_M)
    else:
        near = np.zeros(len(t), bool)
    if instant_surge is None:
        metadata = getattr(record, "metadata", None) or {}
        instant_surge = metadata.get("measurement") == "truth"
    return Flight(name, t, demands, measured, near, instant_surge=bool(instant_surge),
                  truncated=bool(getattr(record, "truncated", False)))


# ---------------------------------------------------------------------------------------------
# The thrust the demands made
# ---------------------------------------------------------------------------------------------

def thrust_history(f: Flight, layout=None, lag_s: float | None = None,
                   substeps: int = SUBSTEPS) -> dict:
    """Each axis's thrust (N or N m; per unit of demand without a layout) over every period of
    ``f``, at 2·``substeps``+1 evenly spaced instants of the period (the RK4 half steps): an
    array (periods, 2·substeps+1) per axis. With ``layout`` (``rovlib.control.allocation``): the loop's
    mixing and the propellers' lag of the layout (``lag_s`` overrides its time constants);
    without: the demand, through a propeller lag of ``lag_s`` (default 0) on n = sign(c)√|c|
    and F = n|n| (the thrust law of one virtual thruster per axis)."""
    from rovlib.control import mixing as control

    periods = np.diff(f.t)
    fractions = np.linspace(0.0, 1.0, 2 * substeps + 1)
    demands = np.where(np.isfinite(f.demands), np.clip(f.demands, -1.0, 1.0), 0.0)
    if layout is not None:
        count = layout.count
        n_max = layout.n_max
        constants = layout.time_constants if lag_s is None else np.full(count, lag_s)
        B = layout.allocation_matrix[[DOF[a] for a in AXES]]
        commands = np.array([control.normalised_mix(layout, *row) for row in demands[:-1]])
        target = commands * n_max
    else:
        constants = np.full(3, 0.0 if lag_s is None else lag_s)
        B = np.eye(3)
        target = np.sign(demands[:-1]) * np.sqrt(np.abs(demands[:-1]))
    n = np.zeros(target.shape[1])
    out = np.empty((3, len(periods), len(fractions)))
    for k, (goal, period) in enumerate(zip(target, periods)):
        tau = fractions[:, None] * period
        with np.errstate(divide="ignore", over="ignore"):
            decay = np.where(constants > 0, np.exp(-tau / np.where(constants > 0, constants, 1.0)),
                             0.0)
        speeds = goal + (n - goal) * decay  # (instants, thrusters): n(t) of the first-order lag
        if layout is not None:
            # F = k n|n|, the layout's own law (its array form: every instant at once)
            force = layout._thrust(speeds)
        else:
            force = speeds * np.abs(speeds)
        out[:, k, :] = (force @ B.T).T
        n = speeds[-1]
    return {a: out[i] for i, a in enumerate(AXES)}


# ---------------------------------------------------------------------------------------------
# Segments and the output-error model
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Segments:
    """One axis's data cut into G segments of up to L periods, padded to L: the thrust over each
    period (G, L, 2S+1), the measured output at each period's end (G, L; NaN where none) and
    the period length h·S."""

    axis: str
    force: np.ndarray
    measured: np.ndarray
    period: float
    substeps: int
    instant: bool  # the output is x at the period's end (else its mean over the period)
    sources: tuple  # (flight name, first row) of each segment

    @property
    def count(self) -> int:
        return self.force.shape[0]


def segments(flights, forces, axis: str, segment_s: float | None = None,
             substeps: int = SUBSTEPS) -> Segments:
    """``axis``'s data of ``flights`` (with their ``thrust_history``) in segments (module
    docstring): each a run of periods of the nominal length, none longer than ``segment_s``, with
    at least a few measurements; for heave none where vision saw the bottom too close."""
    period = float(np.median(np.concatenate([np.diff(f.t) for f in flights])))
    segment_s = SEGMENT_S[axis] if segment_s is None else segment_s
    length = max(2, int(round(segment_s / period)))
    pieces = []
    for f, force in zip(flights, forces):
        steps = np.diff(f.t)
        usable = np.abs(steps - period) <= 0.05 * period
        if axis == "heave":  # the bottom may be holding the vehicle at either end
            usable &= ~f.near_bottom[:-1] & ~f.near_bottom[1:]
        y = f.measured[axis]
        k = 0
        while k < len(usable):
            if not usable[k]:
                k += 1
                continue
            end = k
            while end < len(usable) and usable[end] and end - k < length:
                end += 1
            observed = y[k + 1:end + 1]
            # a segment fixes its own starting state: it must see more than that
            if np.count_nonzero(np.isfinite(observed)) >= (3 if axis == "surge" else 4):
                pieces.append((f.name, k, force[axis][k:end], observed))
            k = end
    if not pieces:
        return Segments(axis, np.zeros((0, length, 2 * substeps + 1)), np.zeros((0, length)),
                        period, substeps, False, ())
    F = np.zeros((len(pieces), length, 2 * substeps + 1))
    Y = np.full((len(pieces), length), math.nan)
    for g, (_, _, force, observed) in enumerate(pieces):
        F[g, :len(force)] = force
        F[g, len(force):] = force[-1, -1]  # padding, never compared
        Y[g, :len(observed)] = observed
    instant = axis != "surge" or all(f.instant_surge for f in flights)
    return Segments(axis, F, Y, period, substeps, instant,
                    tuple((name, k) for name, k, _, _ in pieces))


def simulate(terms, state0, data: Segments) -> np.ndarray:
    """The model output (G, L) of every segment for hull ``terms`` (M, D₁, D₂, b) from the
    segments' starting states ``state0`` (G,) velocities for surge, (G, 2) position and velocity
    for yaw and heave: RK4 on eq. (1), the thrust at the half steps as ``thrust_history`` gives
    it."""
    inertia, linear, quadratic, bias = terms
    F = data.force
    G, L, _ = F.shape
    S = data.substeps
    h = data.period / S
    positional = data.axis != "surge"
    if positional:
        p = np.array(state0[:, 0], float)
        v = np.array(state0[:, 1], float)
    else:
        v = np.array(state0, float)
        p = np.zeros(G)
    out = np.empty((G, L))
    scale = 1.0 / inertia

    def acc(x, force):
        return (force - linear * x - quadratic * x * np.abs(x) + bias) * scale

    for k in range(L):
        mean = 0.5 * v
        for j in range(S):
            f0, f1, f2 = F[:, k, 2 * j], F[:, k, 2 * j + 1], F[:, k, 2 * j + 2]
            k1 = acc(v, f0)
            v2 = v + 0.5 * h * k1
            k2 = acc(v2, f1)
            v3 = v + 0.5 * h * k2
            k3 = acc(v3, f1)
            v4 = v + h * k3
            k4 = acc(v4, f2)
            if positional:
                p = p + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
            v = v + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            mean = mean + (v if j < S - 1 else 0.5 * v)
        if positional:
            out[:, k] = p
        else:
            out[:, k] = v if data.instant else mean / S
    return out


def _initial_states(data: Segments) -> np.ndarray:
    """Each segment's starting state from its first measurements: the first velocity (surge),
    a straight line's intercept and slope through the first few positions (yaw, heave)."""
    Y = data.measured
    states = []
    for row in Y:
        k = np.flatnonzero(np.isfinite(row))
        if data.axis == "surge":
            states.append(row[k[0]])
            continue
        k = k[:5]
        times = (k + 1) * data.period
        slope, intercept = np.polyfit(times, row[k], 1)
        states.append((intercept, slope))
    return np.asarray(states, float).ravel()


def _velocity_estimates(data: Segments) -> np.ndarray:
    """A rough velocity at every period's end (G, L): the measured surge, or the slope of a
    quadratic through five consecutive positions (Savitzky–Golay) for yaw and heave; NaN where
    there is none. For the starting guess only."""
    if data.axis == "surge":
        return data.measured
    from scipy.signal import savgol_filter

    out = np.full(data.measured.shape, math.nan)
    for g, row in enumerate(data.measured):
        finite = np.isfinite(row)
        if finite.sum() >= 5 and finite[:finite.sum()].all():
            count = int(finite.sum())
            out[g, :count] = savgol_filter(row[:count], 5, 2, deriv=1, delta=data.period)
    return out


def _starting_terms(data: Segments, scale: float) -> list[np.ndarray]:
    """Starting guesses for (M, D₁, D₂, b), best first: equation (1) integrated over two periods
    and solved by linear least squares on rough velocities (biased, module docstring, but in the
    right valley), then a generic one — the drag that the RMS thrust makes at the RMS speed,
    shared between the terms, and a time constant of 1 s."""
    velocity = _velocity_estimates(data)
    T = data.period
    force = data.force.mean(axis=2)  # each period's mean thrust
    rows, rhs = [], []
    for v, f in zip(velocity, force):
        for k in range(1, len(v) - 1):
            if np.isfinite(v[k - 1]) and np.isfinite(v[k]) and np.isfinite(v[k + 1]):
                x = v[k]
                rows.append([v[k + 1] - v[k - 1], 2 * T * x, 2 * T * x * abs(x), -2 * T])
                rhs.append(T * (f[k] + f[k + 1]))
    speeds = velocity[np.isfinite(velocity)]
    rms_v = float(np.sqrt(np.mean(speeds ** 2))) if speeds.size else 0.0
    rms_f = float(np.sqrt(np.mean(force ** 2)))
    damping = rms_f / rms_v if rms_v > 0 and rms_f > 0 else scale
    generic = np.array([damping * 1.0, 0.5 * damping, 0.5 * damping / max(rms_v, 1e-3), 0.0])
    starts = []
    if len(rows) >= 8:
        solution, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
        inertia, linear, quadratic, bias = solution
        if inertia > 0 and linear + quadratic > 0:
            starts.append(np.array([inertia, max(linear, 1e-3 * damping),
                                    max(quadratic, 1e-3 * damping), bias]))
    return starts + [generic]


# ---------------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class AxisFit:
    """One axis's identification: the model (with σ and the residual RMS), what it rests on, and
    the fit's own numbers for a report."""

    axis: str
    model: AxisModel
    samples: int
    segments: int
    top_speed: float  # the 95th percentile of |x| the fitted model flew, m/s or rad/s
    correlation: float  # between the linear and the quadratic term's estimates
    sigma_classical: dict = field(default_factory=dict)
    sigma_clustered: dict = field(default_factory=dict)
    refusal: str | None = None  # why it would be refused (set with ``refuse=False``)


@dataclass(frozen=True)
class Identification:
    """The identified model and each axis's fit; ``notes`` for the user (a torn log, ...)."""

    model: VehicleModel
    fits: dict
    notes: tuple = ()


@dataclass(frozen=True)
class _Unknowns:
    """Where each number sits in the fit's parameter vector: the hull's terms first (M, D₁, D₂,
    and b unless each segment has its own), then per segment its starting state (velocity; for
    yaw and heave position and velocity) and, with ``segment_bias``, its own steady force."""

    axis: str
    count: int
    segment_bias: bool

    @property
    def hull(self) -> int:
        return 3 if self.segment_bias else 4

    @property
    def per(self) -> int:
        return (1 if self.axis == "surge" else 2) + self.segment_bias

    def unpack(self, hull, own):
        """(M, D₁, D₂, b) with b a number or one per segment, and the states (G,) or (G, 2)."""
        own = np.asarray(own).reshape(self.count, self.per)
        states = own[:, :self.per - self.segment_bias]
        bias = own[:, -1] if self.segment_bias else hull[3]
        return (hull[0], hull[1], hull[2], bias), states[:, 0] if self.axis == "surge" else states

    def reported(self) -> np.ndarray:
        """The matrix (4, parameters) from the parameters to the reported (M, D₁, D₂, b): with
        segment biases b is their mean."""
        T = np.zeros((4, self.hull + self.count * self.per))
        T[0, 0] = T[1, 1] = T[2, 2] = 1.0
        if self.segment_bias:
            T[3, self.hull + self.per - 1::self.per] = 1.0 / self.count
        else:
            T[3, 3] = 1.0
        return T

    def jacobian(self, fun, x, length: int, hull: bool = True) -> np.ndarray:
        """∂fun/∂x by forward differences (step √ε · max(1, |x|), as scipy's "2-point"), every
        segment's same state perturbed in one evaluation: a segment's own numbers move only its
        own residuals, so 4 + ``per`` evaluations give the whole matrix. Dense, for the exact
        trust-region solver: with a few hundred segment states, many barely determined (a yaw
        segment's rate and moment while the vehicle holds its heading), the iterative one crawls
        (200 evaluations where this takes a dozen, to a lower cost)."""
        G, first = self.count, self.hull if hull else 0
        f0 = fun(x)
        J = np.zeros((f0.size, x.size))
        step = np.sqrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(x))
        for column in range(first):
            moved = x.copy()
            moved[column] += step[column]
            J[:, column] = (fun(moved) - f0) / step[column]
        rows = np.arange(G * length).reshape(G, length)
        for slot in range(self.per):
            columns = first + slot + self.per * np.arange(G)
            moved = x.copy()
            moved[columns] += step[columns]
            change = (fun(moved) - f0).reshape(G, length) / step[columns][:, None]
            J[rows, columns[:, None]] = change
        return J


def _starting_states(data: Segments, segment_bias: bool) -> np.ndarray:
    states = _initial_states(data).reshape(data.count, -1)
    if segment_bias:
        states = np.column_stack([states, np.zeros(data.count)])
    return states.ravel()


def _residuals(data: Segments, terms, states, mask) -> np.ndarray:
    with np.errstate(all="ignore"):  # a trial step may make the integration blow up
        difference = data.measured - simulate(terms, states, data)
    # a blown-up integration is a very bad fit, never a perfect one
    difference = np.clip(np.where(np.isfinite(difference), difference, DIVERGED), -DIVERGED,
                         DIVERGED)
    return np.where(mask, difference, 0.0).ravel()


def _inverse_normal_matrix(J: np.ndarray) -> np.ndarray:
    """(JᵀJ)⁻¹, its columns scaled to unit length first (the parameters' units differ by orders of
    magnitude). Not a pseudo-inverse: one would drop the directions the flight does not determine
    and call them certain; here they come out with an enormous (or infinite) variance, and the
    refusal sees them."""
    norms = np.linalg.norm(J, axis=0)
    if not np.all(norms > 0):
        return np.full((J.shape[1], J.shape[1]), np.inf)
    scaled = J / norms
    try:
        inverse = np.linalg.inv(scaled.T @ scaled)
    except np.linalg.LinAlgError:
        return np.full((J.shape[1], J.shape[1]), np.inf)
    return inverse / np.outer(norms, norms)


def fit_axis(data: Segments, force_scale: float, segment_bias: bool = False) -> tuple:
    """Fit (M, D₁, D₂, b) and the segments' states to ``data`` (module docstring); returns the
    reported terms (M, D₁, D₂, b) and a dict of what the report needs. ``force_scale`` is a
    typical thrust (N, N m, or 1 per unit of demand) for the lower bound on M; with
    ``segment_bias`` every segment has a steady force of its own and b is their mean."""
    from scipy.optimize import least_squares

    unknowns = _Unknowns(data.axis, data.count, segment_bias)
    mask = np.isfinite(data.measured)
    states = _starting_states(data, segment_bias)
    hull = unknowns.hull
    lower = np.full(hull + states.size, -np.inf)
    lower[:3] = (1e-6 * force_scale, 0.0, 0.0)

    def residuals(x):
        return _residuals(data, *unknowns.unpack(x[:hull], x[hull:]), mask)

    # the first start whose integration does not blow up (a stiff guess can, at the RK4 step)
    for start in _starting_terms(data, force_scale):
        start = start[:hull].copy()
        start[:3] = np.maximum(start[:3], 10 * lower[:3])
        x0 = np.concatenate([start, states])
        if np.all(np.abs(residuals(x0)) < DIVERGED):
            break
    length = mask.shape[1]
    result = least_squares(residuals, x0, jac=lambda x: unknowns.jacobian(residuals, x, length),
                           bounds=(lower, np.inf), x_scale="jac", method="trf",
                           tr_solver="exact", xtol=1e-10, ftol=1e-10, max_nfev=100)
    x = result.x
    rows = mask.ravel()
    J = result.jac[rows]
    r = result.fun[rows]
    n, p = J.shape
    bread = _inverse_normal_matrix(J)
    classical = bread * (r @ r) / max(n - p, 1)
    G, L = mask.shape
    scores = np.zeros((G, p))  # each segment's J_gᵀ r_g
    np.add.at(scores, np.repeat(np.arange(G), L)[rows], J * r[:, None])
    clustered = bread @ (scores.T @ scores) @ bread * (G / max(G - 1, 1))
    T = unknowns.reported()
    classical, clustered = T @ classical @ T.T, T @ clustered @ T.T
    sigma_classical = np.sqrt(np.clip(np.diag(classical), 0, None))
    sigma_clustered = np.sqrt(np.clip(np.diag(clustered), 0, None))
    # the larger of the two, and for the derived checks (drag, share) the covariance of the
    # larger damping σ
    sigma = np.maximum(sigma_classical, sigma_clustered)
    cov = clustered if sigma_clustered[1:3].sum() >= sigma_classical[1:3].sum() else classical
    terms, own = unknowns.unpack(x[:hull], x[hull:])
    instant = replace(data, instant=True, axis="surge")  # the model's velocity at each reading
    velocity = simulate(terms, own[:, 1] if data.axis != "surge" else own, instant)[mask]
    top = float(np.percentile(np.abs(velocity), 95)) if velocity.size else 0.0
    corr = cov[1, 2] / math.sqrt(cov[1, 1] * cov[2, 2]) if cov[1, 1] > 0 and cov[2, 2] > 0 \
        else math.nan
    info = dict(samples=int(rows.sum()), segments=G,
                residual_rms=float(np.sqrt(np.mean(r ** 2))), sigma=sigma, covariance=cov,
                explained=1.0 - float(r @ r) / _still_rss(data),
                sigma_classical=sigma_classical, sigma_clustered=sigma_clustered,
                top_speed=top, correlation=float(corr))
    return T @ x, info


def _still_rss(data: Segments) -> float:
    """The squared residuals a vehicle that did nothing the demands asked would leave: a constant
    per segment (surge) or a straight line per segment (yaw, heave: a steady rate)."""
    total = 0.0
    for row in data.measured:
        k = np.flatnonzero(np.isfinite(row))
        y = row[k]
        line = np.polyval(np.polyfit(k, y, 1), k) if data.axis != "surge" else y.mean()
        total += float(np.sum((y - line) ** 2))
    return total


def _refusal(axis: str, terms, info) -> str | None:
    """Why ``axis``'s fit does not pin the hull down, or None (module docstring)."""
    inertia, linear, quadratic, _ = terms
    sigma, cov, speed = info["sigma"], info["covariance"], info["top_speed"]
    unit = SPEED_UNITS[axis]
    if not info["explained"] >= MIN_EXPLAINED:
        return (f"{axis}: the flight hardly moved it beyond the sensor's noise (the model explains "
                f"{max(info['explained'], 0.0):.0%} of what a steady "
                f"{'speed' if axis == 'surge' else 'rate'} per segment leaves, "
                f"{MIN_EXPLAINED:.0%} needed): {FLY[axis]}")
    if sigma[0] > MAX_RELATIVE_SIGMA * inertia:
        return (f"{axis}: the inertia is not pinned down ({inertia:.3g} ± {sigma[0]:.2g}, over "
                f"{MAX_RELATIVE_SIGMA:.0%}): {FLY[axis]}")
    drag = linear * speed + quadratic * speed ** 2
    gradient = np.array([speed, speed ** 2])
    sigma_drag = math.sqrt(max(gradient @ cov[1:3, 1:3] @ gradient, 0.0))
    if not drag > 0 or sigma_drag > MAX_RELATIVE_SIGMA * drag:
        return (f"{axis}: the damping is not pinned down (the drag at {speed:.2g} {unit} is "
                f"{drag:.3g} ± {sigma_drag:.2g}): {FLY[axis]}")
    # each damping term that carries a fair share of that drag must be pinned down itself: the
    # two part only over a range of speeds
    for term, value, spread, part in (("linear", linear, sigma[1], linear * speed),
                                      ("quadratic", quadratic, sigma[2], quadratic * speed ** 2)):
        if part >= MIN_SHARE * drag and spread > MAX_TERM_SIGMA * value:
            return (f"{axis}: linear and quadratic damping cannot be told apart ({term} "
                    f"{value:.3g} ± {spread:.2g} from speeds up to {speed:.2g} {unit}): "
                    f"{FLY[axis]}")
    return None


def identify(flights, thrusters: str | None = None, name: str = "vehicle", *,
             lag_s: float | None = None, axes=AXES, refuse: bool = True) -> Identification:
    """Fit the axes ``axes`` of a vehicle model to ``flights`` (run-log paths, logs already
    read, or ``Flight``s); ``thrusters`` names the layout of ``rovlib.control.allocation.LAYOUTS`` whose
    datasheet gives the thrust (None: unknown, every term per unit of demand), ``lag_s`` the
    propellers' time constant (default the layout's; 0 without one). An axis the flights do not
    excite is a one-line RovlibError naming it and what to fly; ``refuse=False`` returns the fit
    anyway, the reason in ``AxisFit.refusal`` (a study's look at what would be refused). Axes
    not in ``axes`` get a placeholder (inertia 1, linear 1), said in the model's ``source``."""
    from rovlib.control import mixing as control
    from rovlib.control.allocation import LAYOUTS

    flights = [_as_flight(f) for f in (flights if isinstance(flights, (list, tuple))
                                       else [flights])]
    if not flights:
        raise RovlibError("identify needs at least one run log")
    layout = None
    if thrusters is not None:
        if thrusters not in LAYOUTS:
            raise RovlibError(f"unknown thrusters {thrusters!r}; known: {', '.join(LAYOUTS)}")
        layout = LAYOUTS[thrusters]
    if lag_s is not None:
        lag_s = require_non_negative("thruster lag", lag_s)
    unknown = [a for a in axes if a not in AXES]
    if unknown:
        raise RovlibError(f"unknown axis {unknown[0]!r}; known: {', '.join(AXES)}")
    periods = sorted({round(f.period, 6) for f in flights})
    if len(periods) > 1:
        raise RovlibError(f"the logs have different loop periods ({', '.join(map(str, periods))} "
                          "s): identify the logs of one period at a time")
    forces = [thrust_history(f, layout, lag_s) for f in flights]
    capacity = control.capacity(layout) if layout is not None else None
    notes = tuple(f"note: {f.name}: its last row was torn (a killed run?) and is left out"
                  for f in flights if f.truncated)
    prepared = {}
    for axis in axes:  # every axis's cheap checks before any fit
        data = segments(flights, forces, axis)
        samples = int(np.isfinite(data.measured).sum())
        if samples < MIN_SAMPLES:
            raise RovlibError(f"{axis}: {samples} usable {MEASURED_NAMES[axis]} readings, at "
                              f"least {MIN_SAMPLES} needed: {FLY[axis]}")
        demand = np.concatenate([f.demands[:-1, AXES.index(axis)] for f in flights])
        spread = float(np.std(demand[np.isfinite(demand)]))
        if not spread >= MIN_DEMAND_STD:
            raise RovlibError(f"{axis}: the demand hardly varies (standard deviation "
                              f"{spread:.2g}, under {MIN_DEMAND_STD:g}): {FLY[axis]}")
        prepared[axis] = data
    fitted, fits = {}, {}
    for axis, data in prepared.items():
        if capacity is not None:
            low, high = capacity[axis]
            forward, reverse = high, -low
        else:
            forward = reverse = 1.0
        terms, info = fit_axis(data, 0.5 * (forward + reverse), SEGMENT_BIAS[axis])
        why = _refusal(axis, terms, info)
        if why and refuse:
            raise RovlibError(why)
        sigma = {k: float(s) for k, s in zip(FITTED, info["sigma"])}
        fitted[axis] = AxisModel(*(float(v) for v in terms), forward=float(forward),
                                 reverse=float(reverse), lag=_axis_lag(layout, axis, lag_s),
                                 uncertainty=sigma, residual_rms=info["residual_rms"])
        fits[axis] = AxisFit(axis, fitted[axis], info["samples"], info["segments"],
                             info["top_speed"], info["correlation"],
                             {k: float(s) for k, s in zip(FITTED, info["sigma_classical"])},
                             {k: float(s) for k, s in zip(FITTED, info["sigma_clustered"])},
                             why)
    missing = [a for a in AXES if a not in fitted]
    for axis in missing:
        fitted[axis] = AxisModel(1.0, 1.0, 0.0)
    source = "rovlib identify from " + ", ".join(Path(f.name).name for f in flights) + (
        f" ({', '.join(missing)}: placeholder, not identified)" if missing else "")
    model = VehicleModel(**fitted, name=name, thrust_known=layout is not None, source=source)
    return Identification(model.check(), fits, notes)


def _axis_lag(layout, axis: str, lag_s: float | None) -> float:
    """The propeller lag the fit assumed for ``axis`` (the model file's ``lag``, which the
    controller's design reads): ``lag_s`` if given, else the slowest time constant of the
    layout's thrusters acting on the axis, else 0 (unknown)."""
    if lag_s is not None:
        return float(lag_s)
    if layout is None:
        return 0.0
    acting = np.abs(layout.allocation_matrix[DOF[axis]]) > 1e-9
    return float(np.max(layout.time_constants[acting], initial=0.0))


def _as_flight(item) -> Flight:
    if isinstance(item, Flight):
        return item
    if isinstance(item, (str, Path)):
        return read_flight(item)
    return flight(item)


# ---------------------------------------------------------------------------------------------
# Prediction (validation) and the report
# ---------------------------------------------------------------------------------------------

def prediction_residual(model: VehicleModel, flights, axis: str, thrusters: str | None = None,
                        *, lag_s: float | None = None) -> float:
    """The RMS output error (in ``MEASURED_UNITS``) of ``model``'s ``axis`` predicting
    ``flights`` — for validation, flights it was not fitted to: the hull's terms fixed, only each
    segment's starting state (and for yaw its own steady moment) fitted, as in the
    identification. ``thrusters`` and ``lag_s`` as for ``identify``."""
    from scipy.optimize import least_squares

    from rovlib.control.allocation import LAYOUTS

    flights = [_as_flight(f) for f in (flights if isinstance(flights, (list, tuple))
                                       else [flights])]
    if thrusters is not None and thrusters not in LAYOUTS:
        raise RovlibError(f"unknown thrusters {thrusters!r}; known: {', '.join(LAYOUTS)}")
    layout = LAYOUTS[thrusters] if thrusters is not None else None
    data = segments(flights, [thrust_history(f, layout, lag_s) for f in flights], axis)
    if data.count == 0:
        raise RovlibError(f"{axis}: no usable {MEASURED_NAMES[axis]} readings to predict")
    m = model.axis(axis)
    segment_bias = SEGMENT_BIAS[axis]
    unknowns = _Unknowns(axis, data.count, segment_bias)
    hull = np.array([m.inertia, m.linear, m.quadratic, m.bias])
    mask = np.isfinite(data.measured)
    def residuals(own):
        return _residuals(data, *unknowns.unpack(hull, own), mask)

    length = mask.shape[1]
    result = least_squares(residuals, _starting_states(data, segment_bias),
                           jac=lambda own: unknowns.jacobian(residuals, own, length, hull=False),
                           x_scale="jac", method="trf", tr_solver="exact", max_nfev=100)
    r = result.fun[mask.ravel()]
    return float(np.sqrt(np.mean(r ** 2)))


def describe(identification: Identification) -> list[str]:
    """Lines for the command line: each axis's terms ± σ, the residual, what it rests on."""
    model = identification.model
    lines = [f"{model.name}: " + ("thrust from the thrusters' datasheet" if model.thrust_known
                                  else "thrust unknown: every term per unit of demand")]
    for axis in AXES:
        fit = identification.fits.get(axis)
        if fit is None:
            continue
        m = fit.model
        lines.append(f"{axis}: {fit.samples} {MEASURED_NAMES[axis]} readings in {fit.segments} "
                     f"segments, flown up to {fit.top_speed:.2g} {SPEED_UNITS[axis]}; residual "
                     f"RMS {m.residual_rms:.3g} {MEASURED_UNITS[axis]}")
        units = UNITS[axis] if model.thrust_known else ("",) * 4
        for key, unit in zip(FITTED, units):
            lines.append(f"  {key:9s} {getattr(m, key):10.4g} ± {m.uncertainty[key]:<8.2g} "
                         f"{unit}".rstrip())
        if model.thrust_known:
            ways = {"surge": ("ahead", "astern"), "yaw": ("to starboard", "to port"),
                    "heave": ("down", "up")}[axis]
            lines.append(f"  thrust at full demand {m.forward:.4g} {ways[0]}, {m.reverse:.4g} "
                         f"{ways[1]} ({units[3]}, the datasheet's)")
    lines.extend(identification.notes)
    return lines


__all__ = ["AxisFit", "Flight", "Identification", "Segments", "describe", "fit_axis", "flight",
           "identify", "prediction_residual", "read_flight", "segments", "simulate",
           "thrust_history"]
