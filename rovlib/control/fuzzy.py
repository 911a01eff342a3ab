"""The paper's fuzzy PD controllers: heading, surge speed, distance from the bottom (§2.5, §3.1–3.3).

Model
-----
Three Mamdani–Zadeh fuzzy PD controllers (§3.1, "fuzzy logic PD controller using Mamdani-Zadeh
inference") share one rule base (Table 1) and one set of membership functions (Fig. 14); each has
its own input and output scaling factors (k_e, k_d, k_u)::

    e(t)   = r(t) − y(t)                    (setpoint minus measurement; heading wrapped, below)
    ė(t)   ≈ (e_k − e_{k−1}) / Δt           (backward difference over the loop period)
    u(t)   = k_u · F(sat(k_e·e), sat(k_d·ė)),   sat(x) = min(max(x, −1), 1)

F is the normalised Mamdani map on [−1, 1]²: fuzzify both inputs with the five terms below, fire
the 25 rules of Table 1 with min for AND, cut each consequent term at its rule's strength, aggregate
the cut terms with max, and take the centroid of the aggregate (Mamdani & Assilian 1975; Lee 1990).

Scaling factors and units (§3.1–3.3; the paper gives no units, these are rovlib's reading):

========  ===============  ===============  ====  ==================================
preset    k_e              k_d              k_u   universe edge (|k·x| = 1) reached at
========  ===============  ===============  ====  ==================================
HEADING   0.02 per degree  0.01 per deg/s   1     e = 50°, ė = 100 °/s
SURGE     2 per m/s        3 per m/s²       1     e = 0.5 m/s, ė = 0.33 m/s²
DISTANCE  1 per m          3 per m/s        1.25  e = 1 m, ė = 0.33 m/s
========  ===============  ===============  ====  ==================================

(0.02 × 50° = 1 saturates the error universe; a heading factor per radian would saturate at 2900°,
which is why the heading controller works in degrees although rovlib works in radians elsewhere.)
The output is a normalised thruster demand (fraction of full thrust); ``output_limit`` (default 1)
clips k_u·F, so DISTANCE's k_u = 1.25 only matters below the limit.

Terms (Fig. 14; the figure is not reproduced in the text, so their shape is an ASSUMPTION)
-----------------------------------------------------------------------------------------
Five terms per variable, in this order, for e, ė and the output alike::

    UD  negative big    peak −1    (Polish "ujemne duże")   shouldered: 1 for x ≤ −1
    US  negative small  peak −0.5  ("ujemne średnie")       triangle (−1, −0.5, 0)
    Z   zero            peak 0                              triangle (−0.5, 0, 0.5)
    DS  positive small  peak +0.5  ("dodatnie średnie")     triangle (0, 0.5, 1)
    DD  positive big    peak +1    ("dodatnie duże")        shouldered: 1 for x ≥ 1

evenly spaced triangles forming a partition of unity, outer terms shouldered so that inputs beyond
±1 saturate (implemented by clipping the scaled inputs to [−1, 1]). The U/D letters read as the
Polish "ujemne"/"dodatnie" (negative/positive), and this reading makes Table 1 a negative-feedback
PD law: positive error (setpoint above the measurement) and a growing error give a positive output
(e = DD, ė = DD → DD), so the plant must be wired so that a positive output raises the measurement
(heading: positive = turn to increase ψ, i.e. to starboard in NED; surge: forward thrust; distance:
UP, away from the bottom — the opposite of body-z-down heave). Because Table 1 is odd (below),
reading the letters the other way round for all three variables gives the very same controller:
the convention that matters is e = r − y with a positive output raising y.

Rule base (Table 1, exactly as printed; rows ė, columns e)::

              e:  UD  US  Z   DS  DD
    ė = UD        UD  UD  US  US  Z
    ė = US        UD  UD  US  Z   DS
    ė = Z         US  US  Z   DS  DS
    ė = DS        US  Z   DS  DD  DD
    ė = DD        Z   DS  DS  DD  DD

Table 1 is odd about its centre (negating both inputs negates the output term) and symmetric in
e ↔ ė, so with the symmetric terms above F(−e, −ė) = −F(e, ė) and F(e, ė) = F(ė, e). It is NOT the
"diagonal" table of output = e + ė (Lee 1990, Part II) found in most fuzzy PD designs: four cells,
(e = DD, ė = Z), (e = Z, ė = DD) and their negatives, give DS/US where the diagonal rule gives
DD/UD, so F(1, 0) = 0.5 while F(0.5, 0.5) = 5/6: a large error alone, or a large rate alone, asks
for only half thrust. rovlib uses the table as printed.

F is monotone in the large but not strictly: min–max inference sags between term peaks where two
rules with the same consequent share the firing (e.g. at ė = 0.43, F falls from 0.709 at e = 0.5 to
0.682 at e = 0.75 and recovers to 0.709 at e = 1; the largest such dip is 0.045). It is a property
of the method, reproduced by skfuzzy, not of the lookup.

Two consequences for closed loops, found with the tests' plants:

- PD has no integral action. On a plant that needs a steady command to hold its output (surge
  against drag, x' = −x/T + g·u) the loop settles at the fixed point x = gT·k_u·F(k_e(r − x), 0),
  short of the setpoint (r = 0.2 m/s, T = 5 s, g = 0.2: 0.14 m/s). Integrating plants (heading;
  heave of a neutrally buoyant vehicle) settle on the setpoint.
- The sampled derivative path has loop gain ≈ k_u·k_d·g·∂F/∂ė (∂F/∂ė ≈ 1 near the origin) on an
  integrating plant x' = g·u, independent of Δt: above 1 the loop settles into a period-2
  oscillation of ±k_u/2. For DISTANCE (k_u·k_d = 3.75) that means g must stay below ~0.27 m/s per
  unit command, unless the vehicle's own inertia filters the command (a first-order velocity lag of
  1 s with g = 0.4 settles cleanly).

Defuzzification and its ceiling
-------------------------------
Centroid defuzzification never reaches the universe edges: with only DD firing, the centroid of the
half triangle (0.5, 1] is 1 − 0.5/3 = 5/6, so |F| ≤ 5/6 ≈ 0.833 — the output reaches 83.3 % of k_u,
16.7 % short of the edge (MATLAB's Fuzzy Logic Toolbox, which the paper used, behaves the same way).

Implementations
---------------
``reference_controller()`` builds the same system with ``skfuzzy.control`` (ControlSystem /
ControlSystemSimulation) on a 201-point universe: the reference, but 5–25 ms per ``compute()``.
``mamdani()`` is the same inference vectorised in NumPy and computed exactly: on each interval
between adjacent term peaks the aggregate is the maximum of two cut ramps, piecewise linear with at
most seven breakpoints, whose area and first moment are summed in closed form. ``lookup_surface()``
tabulates ``mamdani`` once on an n x n grid (default 401 x 401, cached) and interpolates bilinearly
in plain Python scalars; ``FuzzyPD`` uses it (a few microseconds per call). Agreement with skfuzzy
is tested (tests/test_fuzzy.py) and measured (benchmarks/fuzzy.py).

Safety
------
A measurement that is None, NaN or ±inf holds the last valid command for up to ``hold_limit``
seconds (counted as missed calls × Δt), then returns the safe command 0 until a valid measurement
arrives; the derivative restarts after such a timeout. A setpoint outside the controller's declared
range raises ``RovlibError`` naming the setpoint and the range. The output is never NaN.

References
----------
- Hożyń, S.; Żak, B. (2021). Stereo Vision System for Vision-Based Control of Inspection-Class
  ROVs. Remote Sensing 13, 5075. §2.5, §3.1–3.3, Table 1, Fig. 14.
- Mamdani, E. H.; Assilian, S. (1975). An experiment in linguistic synthesis with a fuzzy logic
  controller. International Journal of Man-Machine Studies 7(1), 1–13.
- Lee, C. C. (1990). Fuzzy logic in control systems: fuzzy logic controller, Parts I and II.
  IEEE Transactions on Systems, Man, and Cybernetics 20(2), 404–418 and 419–435.
- scikit-fuzzy documentation, skfuzzy.control and "Fuzzy Control Systems: Advanced Example",
  https://pythonhosted.org/scikit-fuzzy/ (version 0.5.0 used as the reference here).
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np

from rovlib.core.config import LOOP_PERIOD_S
from rovlib.core.errors import RovlibError, as_finite, require_non_negative, require_positive

TERMS = ("UD", "US", "Z", "DS", "DD")
"""Term names in order of their peaks, negative big to positive big."""

PEAKS = (-1.0, -0.5, 0.0, 0.5, 1.0)
"""Peak of each term on the normalised universe (rovlib's assumption for Fig. 14)."""

HALF_WIDTH = 0.5  # distance between adjacent peaks = half base of each triangle

TABLE_1 = (
    ("UD", "UD", "US", "US", "Z"),   # ė = UD
    ("UD", "UD", "US", "Z", "DS"),   # ė = US
    ("US", "US", "Z", "DS", "DS"),   # ė = Z
    ("US", "Z", "DS", "DD", "DD"),   # ė = DS
    ("Z", "DS", "DS", "DD", "DD"),   # ė = DD
)
"""Table 1 as printed: ``TABLE_1[i_de][i_e]`` is the output term for ė term i_de, e term i_e."""

RULE_INDEX = np.array([[TERMS.index(t) for t in row] for row in TABLE_1], dtype=np.intp)
RULE_INDEX.setflags(write=False)

OUTPUT_CEILING = 1.0 - HALF_WIDTH / 3.0
"""Largest |F| centroid defuzzification can give: the centroid of the half triangle DD, 5/6."""

HOLD_LIMIT_S = 1.0
"""Default time a held command survives without a valid measurement (5 loops of 0.2 s)."""

REFERENCE_POINTS = 201  # skfuzzy universe resolution: every breakpoint (multiples of 0.5) on it
LOOKUP_POINTS = 401


# --- membership and exact Mamdani inference --------------------------------------------------

def membership(x) -> np.ndarray:
    """Degrees of ``x`` (normalised, any shape) in the five terms: shape ``x.shape + (5,)``.

    Inputs beyond ±1 are clipped, which makes UD and DD shoulders (degree 1 out to infinity).
    """
    x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)[..., None]
    return np.clip(1.0 - np.abs(x - np.asarray(PEAKS)) / HALF_WIDTH, 0.0, 1.0)


def activations(e, de) -> np.ndarray:
    """Strength of each output term after min-AND and max aggregation: shape ``(..., 5)``."""
    mu_e = membership(e)
    mu_d = membership(de)
    mu_e, mu_d = np.broadcast_arrays(mu_e, mu_d)
    firing = np.minimum(mu_d[..., :, None], mu_e[..., None, :])  # (..., ė term, e term)
    firing = firing.reshape(firing.shape[:-2] + (25,))
    out = np.zeros(firing.shape[:-1] + (5,))
    flat = RULE_INDEX.ravel()
    for k in range(5):
        out[..., k] = firing[..., flat == k].max(axis=-1)
    return out


def _segment_area_moment(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area and first moment (in t) on t ∈ [0, 1] of f(t) = max(min(a, 1 − t), min(b, t)).

    f is piecewise linear with kinks only at t = 1 − a, b (where the cuts start), a, 1 − b (where a
    cut level meets the other ramp) and 1/2 (where the ramps cross), so the trapezoid rule on those
    nodes is exact.
    """
    half = np.full_like(a, 0.5)
    nodes = np.stack([np.zeros_like(a), np.ones_like(a), 1.0 - a, b, a, 1.0 - b, half], axis=-1)
    nodes = np.sort(np.clip(nodes, 0.0, 1.0), axis=-1)
    f = np.maximum(np.minimum(a[..., None], 1.0 - nodes), np.minimum(b[..., None], nodes))
    t0, t1 = nodes[..., :-1], nodes[..., 1:]
    f0, f1 = f[..., :-1], f[..., 1:]
    width = t1 - t0
    area = np.sum(width * (f0 + f1), axis=-1) / 2.0
    moment = np.sum(width * (f0 * (2.0 * t0 + t1) + f1 * (t0 + 2.0 * t1)), axis=-1) / 6.0
    return area, moment


def centroid(strength) -> np.ndarray:
    """Exact centroid of the max-aggregate of the five output terms cut at ``strength`` (..., 5)."""
    strength = np.asarray(strength, dtype=float)
    area = np.zeros(strength.shape[:-1])
    moment = np.zeros(strength.shape[:-1])
    for m in range(4):  # interval between peaks m and m + 1: only terms m (falling), m + 1 (rising)
        a_t, m_t = _segment_area_moment(strength[..., m], strength[..., m + 1])
        area += HALF_WIDTH * a_t
        moment += HALF_WIDTH * (PEAKS[m] * a_t + HALF_WIDTH * m_t)
    # the five input terms are a partition of unity, so some rule always fires with strength ≥ 1/2
    return moment / np.maximum(area, np.finfo(float).tiny)


def mamdani(e, de) -> np.ndarray | float:
    """The normalised control map F(e, ė) of Table 1 and the terms above, computed exactly.

    ``e`` and ``de`` are the scaled inputs (k_e·e, k_d·ė), any broadcastable shapes; a float for
    scalar inputs.
    """
    u = centroid(activations(e, de))
    return float(u) if u.ndim == 0 else u


# --- the skfuzzy reference -------------------------------------------------------------------

@functools.lru_cache(maxsize=4)
def _reference_system(points: int):
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    universe = np.linspace(-1.0, 1.0, points)
    error = ctrl.Antecedent(universe, "e")
    rate = ctrl.Antecedent(universe, "de")
    output = ctrl.Consequent(universe, "u", defuzzify_method="centroid")
    for var in (error, rate, output):
        var["UD"] = fuzz.trapmf(var.universe, [-1.0, -1.0, -1.0, -0.5])
        var["US"] = fuzz.trimf(var.universe, [-1.0, -0.5, 0.0])
        var["Z"] = fuzz.trimf(var.universe, [-0.5, 0.0, 0.5])
        var["DS"] = fuzz.trimf(var.universe, [0.0, 0.5, 1.0])
        var["DD"] = fuzz.trapmf(var.universe, [0.5, 1.0, 1.0, 1.0])
    rules = [ctrl.Rule(error[e_term] & rate[d_term], output[TABLE_1[i][j]])  # & is fmin
             for i, d_term in enumerate(TERMS) for j, e_term in enumerate(TERMS)]
    return ctrl.ControlSystem(rules)


def reference_controller(points: int = REFERENCE_POINTS):
    """The same controller in ``skfuzzy.control``: a fresh ``ControlSystemSimulation``.

    Inputs are ``e`` and ``de`` (normalised; skfuzzy clips them to [−1, 1]), the output ``u``.
    Its results cache is off, so repeated inputs are really recomputed (and timed).
    """
    from skfuzzy import control as ctrl

    if int(points) != points or points < 5 or (points - 1) % 4:
        raise RovlibError(f"reference points must be 4k + 1 >= 5 (terms break at multiples of "
                          f"0.5), got {points!r}")
    return ctrl.ControlSystemSimulation(_reference_system(int(points)), cache=False)


def reference_output(e, de, simulation=None):
    """skfuzzy's F(e, ė) for scalars or arrays (arrays are evaluated point by point by skfuzzy).

    ``simulation`` (from ``reference_controller``) is reused for scalar inputs; array inputs run
    on a fresh simulation of the same system, because skfuzzy 0.5.0 refuses scalar inputs on a
    simulation that has once taken arrays.

    Silences skfuzzy 0.5.0's DeprecationWarning about ``np.maximum``'s positional ``out`` on
    NumPy ≥ 2.4 (docs/design.md, § Dependencies).
    """
    from skfuzzy import control as ctrl

    scalar = np.ndim(e) == 0 and np.ndim(de) == 0
    if simulation is None:
        sim = reference_controller()
    elif scalar:
        sim = simulation
    else:  # a simulation that has seen arrays refuses scalars afterwards: arrays get a fresh one
        sim = ctrl.ControlSystemSimulation(simulation.ctrl, cache=False)
    e, de = np.broadcast_arrays(np.asarray(e, dtype=float), np.asarray(de, dtype=float))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        if scalar:
            sim.input["e"] = float(e)
            sim.input["de"] = float(de)
        else:
            sim.input["e"] = e.copy()
            sim.input["de"] = de.copy()
        sim.compute()
    u = sim.output["u"]
    return float(u) if scalar else np.asarray(u, dtype=float).reshape(e.shape)


# --- the lookup surface ----------------------------------------------------------------------

class LookupSurface:
    """F tabulated on an n x n grid over [−1, 1]², evaluated by bilinear interpolation.

    ``values[i_de, j_e]`` is F(axis[j_e], axis[i_de]) (rows ė, columns e, as Table 1 and
    ``numpy.meshgrid``). Calling it with two Python floats costs a few microseconds.
    """

    __slots__ = ("n", "axis", "values", "_flat", "_scale", "_last")

    def __init__(self, values: np.ndarray):
        values = np.array(values, dtype=float)
        if values.ndim != 2 or values.shape[0] != values.shape[1] or values.shape[0] < 2:
            raise RovlibError(f"lookup values must be an n x n array, got shape {values.shape}")
        if not np.all(np.isfinite(values)):
            raise RovlibError("lookup values must be finite")
        values.setflags(write=False)
        self.n = values.shape[0]
        self.axis = np.linspace(-1.0, 1.0, self.n)
        self.values = values
        self._flat = values.ravel().tolist()  # Python floats: indexing them beats NumPy scalars
        self._scale = (self.n - 1) / 2.0
        self._last = self.n - 2

    def __call__(self, e: float, de: float) -> float:
        """F at one normalised point; inputs beyond ±1 saturate; NaN raises."""
        if e != e or de != de:
            raise RovlibError("normalised error and derivative must not be NaN")
        x = ((1.0 if e > 1.0 else -1.0 if e < -1.0 else e) + 1.0) * self._scale
        y = ((1.0 if de > 1.0 else -1.0 if de < -1.0 else de) + 1.0) * self._scale
        i = int(x)
        j = int(y)
        if i > self._last:
            i = self._last
        if j > self._last:
            j = self._last
        fx = x - i
        fy = y - j
        flat = self._flat
        k = j * self.n + i
        v00 = flat[k]
        v01 = flat[k + 1]
        k += self.n
        v10 = flat[k]
        v11 = flat[k + 1]
        return (v00 + (v01 - v00) * fx) * (1.0 - fy) + (v10 + (v11 - v10) * fx) * fy

    def evaluate(self, e, de) -> np.ndarray:
        """Vectorised bilinear interpolation at arrays of normalised points (same result)."""
        e, de = np.broadcast_arrays(np.asarray(e, dtype=float), np.asarray(de, dtype=float))
        if np.isnan(e).any() or np.isnan(de).any():
            raise RovlibError("normalised error and derivative must not be NaN")
        x = (np.clip(e, -1.0, 1.0) + 1.0) * self._scale
        y = (np.clip(de, -1.0, 1.0) + 1.0) * self._scale
        i = np.minimum(x.astype(np.intp), self._last)
        j = np.minimum(y.astype(np.intp), self._last)
        fx = x - i
        fy = y - j
        v = self.values
        low = v[j, i] + (v[j, i + 1] - v[j, i]) * fx
        high = v[j + 1, i] + (v[j + 1, i + 1] - v[j + 1, i]) * fx
        return low * (1.0 - fy) + high * fy


@functools.lru_cache(maxsize=4)
def lookup_surface(n: int = LOOKUP_POINTS) -> LookupSurface:
    """The cached n x n lookup of ``mamdani`` (401 x 401 by default, built in under a second)."""
    if int(n) != n or n < 5 or (n - 1) % 4:
        raise RovlibError(f"lookup grid size n must be 4k + 1 >= 5 so every term breakpoint is a "
                          f"node, got {n!r}")
    axis = np.linspace(-1.0, 1.0, int(n))
    e, de = np.meshgrid(axis, axis)  # rows ė, columns e
    return LookupSurface(mamdani(e, de))


# --- the controller --------------------------------------------------------------------------

_ERROR_ONLY = object()  # sentinel: command(error) rather than command(setpoint, measurement)


def wrap_degrees(angle: float) -> float:
    """``angle`` wrapped to (−180, 180] degrees."""
    return -((180.0 - angle) % 360.0 - 180.0)


@dataclass(frozen=True)
class ControlSurface:
    """A controller's output over a grid of error and error rate, in physical units.

    ``output[i, j]`` belongs to ``derivative[i]`` and ``error[j]`` (rows ė, as ``meshgrid``).
    """

    error: np.ndarray
    derivative: np.ndarray
    output: np.ndarray
    error_unit: str
    derivative_unit: str


@dataclass(frozen=True)
class Preset:
    """One of the paper's three controllers: scaling factors, units, setpoint range, wrapping."""

    name: str
    scaling: tuple[float, float, float]  # (k_e, k_d, k_u)
    error_unit: str
    derivative_unit: str
    setpoint_range: tuple[float, float] | None  # None: any finite setpoint
    wrap: bool = False  # heading: wrap errors to (−180, 180] degrees
    source: str = ""

    def controller(self, dt: float = LOOP_PERIOD_S, **overrides) -> "FuzzyPD":
        """A new ``FuzzyPD`` with this preset's settings; keyword arguments override them."""
        settings = dict(scaling=self.scaling, setpoint_range=self.setpoint_range, wrap=self.wrap,
                        name=self.name, error_unit=self.error_unit,
                        derivative_unit=self.derivative_unit)
        settings.update(overrides)
        return FuzzyPD(dt=dt, **settings)


HEADING = Preset("heading", (0.02, 0.01, 1.0), "deg", "deg/s", None, wrap=True,
                 source="§3.1: error 0.02, derivative 0.01, output 1")
SURGE = Preset("surge", (2.0, 3.0, 1.0), "m/s", "m/s^2", (-0.5, 0.5),
               source="§3.2: error 2, derivative 3, output 1")
DISTANCE = Preset("distance", (1.0, 3.0, 1.25), "m", "m/s", (0.1, 2.0),
                  source="§3.3: error 1, derivative 3, output 1.25")
PRESETS = {p.name: p for p in (HEADING, SURGE, DISTANCE)}


class FuzzyPD:
    """A fuzzy PD controller: Table 1 with Fig. 14's terms (see the module docstring).

    ``command(setpoint, measurement)`` or ``command(error)`` once per loop period ``dt`` returns
    k_u·F(k_e·e, k_d·ė) clipped to ±``output_limit``; ė is the backward difference of the error
    (0 on the first call). With ``wrap=True`` errors and their increments are wrapped to
    (−180, 180] degrees. ``evaluate`` is the normalised map (default: the cached lookup surface;
    pass ``reference_output`` to run skfuzzy itself).
    """

    def __init__(self, scaling=(1.0, 1.0, 1.0), dt: float = LOOP_PERIOD_S,
                 output_limit: float = 1.0, *, setpoint_range=None, wrap: bool = False,
                 hold_limit: float = HOLD_LIMIT_S, name: str = "fuzzy PD", error_unit: str = "",
                 derivative_unit: str = "", evaluate=None):
        try:
            ke, kd, ku = scaling
        except (TypeError, ValueError):
            raise RovlibError(f"{name} scaling must be three factors (error, derivative, "
                              f"output), got {scaling!r}") from None
        self.name = str(name)
        self.ke = require_positive(f"{name} error scaling factor", ke)
        self.kd = require_positive(f"{name} derivative scaling factor", kd)
        self.ku = require_positive(f"{name} output scaling factor", ku)
        self.dt = require_positive(f"{name} dt", dt)
        self.output_limit = require_positive(f"{name} output_limit", output_limit)
        self.hold_limit = require_non_negative(f"{name} hold_limit", hold_limit)
        self.setpoint_range = self._check_range(setpoint_range)
        self.wrap = bool(wrap)
        self.error_unit = error_unit
        self.derivative_unit = derivative_unit
        if evaluate is not None and not callable(evaluate):
            raise RovlibError(f"{name} evaluate must be callable (e, de) -> float")
        self.evaluate = lookup_surface() if evaluate is None else evaluate
        self.reset()

    def _check_range(self, setpoint_range):
        if setpoint_range is None:
            return None
        try:
            low, high = setpoint_range
        except (TypeError, ValueError):
            raise RovlibError(f"{self.name} setpoint_range must be (low, high) or None, "
                              f"got {setpoint_range!r}") from None
        low = as_finite(f"{self.name} setpoint_range low", low)
        high = as_finite(f"{self.name} setpoint_range high", high)
        if not low <= high:
            raise RovlibError(f"{self.name} setpoint_range must have low <= high, "
                              f"got {setpoint_range!r}")
        return (low, high)

    @property
    def scaling(self) -> tuple[float, float, float]:
        return (self.ke, self.kd, self.ku)

    def reset(self) -> None:
        """Forget the previous error, the held command and the missed-measurement count."""
        self._previous_error = None
        self._missed = 0
        self._held = 0.0
        self.last_error = None  # the last valid error, its derivative and the returned command
        self.last_derivative = 0.0
        self.last_command = 0.0
        self.holding = False  # True while the returned command is a hold or the safe 0

    def command(self, setpoint, measurement=_ERROR_ONLY) -> float:
        """The thruster demand for this loop period.

        ``command(setpoint, measurement)``: error = setpoint − measurement; the setpoint must be
        finite and inside ``setpoint_range`` (else RovlibError). ``command(error)``: the error
        directly. A None/NaN/inf measurement (or error) holds the last valid command for
        ``hold_limit`` seconds, then gives 0.
        """
        if measurement is _ERROR_ONLY:
            error = _usable(f"{self.name} error", setpoint)
        else:
            target = as_finite(f"{self.name} setpoint", setpoint)
            limits = self.setpoint_range
            if limits is not None and not limits[0] <= target <= limits[1]:
                raise RovlibError(f"{self.name} setpoint {target:g} {self.error_unit} is outside "
                                  f"[{limits[0]:g}, {limits[1]:g}] {self.error_unit}".strip())
            value = _usable(f"{self.name} measurement", measurement)
            error = None if value is None else target - value
        if error is None or error != error or error in (math.inf, -math.inf):
            return self._hold()
        if self.wrap:
            error = wrap_degrees(error)
        previous = self._previous_error
        if previous is None:
            derivative = 0.0
        else:
            step = error - previous
            if self.wrap:
                step = wrap_degrees(step)
            derivative = step / (self.dt * (self._missed + 1))
        u = self.ku * self.evaluate(self.ke * error, self.kd * derivative)
        limit = self.output_limit
        if not u <= limit:  # also catches NaN from a user-supplied evaluate
            u = limit if u > limit else self._held
        elif u < -limit:
            u = -limit
        self._previous_error = error
        self._missed = 0
        self._held = u
        self.last_error = error
        self.last_derivative = derivative
        self.last_command = u
        self.holding = False
        return u

    def _hold(self) -> float:
        self._missed += 1
        self.holding = True
        if self._missed * self.dt > self.hold_limit + 1e-9:
            self._previous_error = None  # a stale error would give a meaningless derivative
            self.last_command = 0.0
        else:
            self.last_command = self._held
        return self.last_command

    def surface(self, n: int = 101, span: float = 1.0) -> ControlSurface:
        """The output over an n x n grid of error and rate, ±span universe widths (1 = edges)."""
        if int(n) != n or n < 2:
            raise RovlibError(f"{self.name} surface n must be an integer >= 2, got {n!r}")
        span = require_positive(f"{self.name} surface span", span)
        error = np.linspace(-span / self.ke, span / self.ke, int(n))
        derivative = np.linspace(-span / self.kd, span / self.kd, int(n))
        e, de = np.meshgrid(self.ke * error, self.kd * derivative)
        if isinstance(self.evaluate, LookupSurface):
            f = self.evaluate.evaluate(e, de)
        else:
            f = np.vectorize(self.evaluate, otypes=[float])(e, de)
        output = np.clip(self.ku * f, -self.output_limit, self.output_limit)
        return ControlSurface(error, derivative, output, self.error_unit, self.derivative_unit)

    def __repr__(self) -> str:
        return (f"FuzzyPD(name={self.name!r}, scaling={self.scaling}, dt={self.dt}, "
                f"output_limit={self.output_limit}, setpoint_range={self.setpoint_range}, "
                f"wrap={self.wrap}, hold_limit={self.hold_limit})")


def _usable(name: str, value) -> float | None:
    """``value`` as a float, or None if it is None, NaN or infinite; a non-number raises."""
    if value is None:
        return None
    if type(value) is not float:
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise RovlibError(f"{name} must be a number or None, got {value!r}") from None
    if value != value or value in (math.inf, -math.inf):
        return None
    return value
