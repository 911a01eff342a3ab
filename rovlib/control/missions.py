"""The paper's pool experiments as named, repeatable missions (paper §3.1–3.3, Tables 2–5).

A mission is a setpoint profile, not simulator code: the simulator flies it (``rovlib.live.loop.run``)
and so does a real vehicle (``rovlib live --vehicle``, where the headings are relative to the
heading at arming).

Each scenario gives the setpoints of the three controlled quantities — heading ψ (compass), surge
speed u and distance from the bottom d — as functions of time, and the forward speed where the paper
ran the experiment at two speeds (``speed``, 0.1 or 0.2 m/s in Tables 2–4; any positive value here).

The paper states the ranges, not the profiles: "the vehicle's heading was changed from 0 to 360
degrees", distance "in the range of 0.2–0.6 m", surge "0–0.2 m/s", heading "−30 – 30 degrees" in the
combined surge experiment. Figs 15–20 are plots without numbers in the text. rovlib's profiles are
steps through those ranges, long enough (30 s) for the vehicle to settle, so the IAE of each step
is dominated by the controller's response; they are assumptions and are listed in ``describe()``.

| scenario | table | controlled | heading | surge | distance |
|---|---|---|---|---|---|
| variable-heading | 2 | heading | 0, 90, 180, 270, 360° | speed | 0.4 m |
| constant-heading | 2 | heading | 0° (held) | speed | 0.4 m |
| variable-surge | 3 | surge | 0°, ±30° steps | 0, speed, speed/2, speed, 0 | 0.4 m |
| constant-surge | 3 | surge | 0° | speed | 0.4 m |
| variable-distance | 4 | distance | 0° | speed | 0.4, 0.2, 0.6, 0.3, 0.5 m |
| constant-distance | 4 | distance | 0° | speed | 0.4 m |
| combined | 5 | all three | 0→360° in 90° steps | 0–0.2 m/s steps | 0.2–0.6 m steps |
| survey | – | all three | ±10° steps | speed | 0.40–0.50 m steps |
| identification | – | all three | 10–135° steps, 5–30 °/s sweeps | −2 … 2.5 × speed | 0.25–1.0 m, sweeps |

``survey`` is rovlib's own, not the paper's: a steady inspection pass with small heading and
distance changes, the test sequence for the velocity estimator (notebook 04).

``identification``, also rovlib's own (not one of the paper's ``NAMES``; ``OWN``): the flight
``rovlib identify`` fits a vehicle's plant model to (``rovlib.control.identification``), about five
minutes a pilot can fly in a pool, one axis at a time so that each is excited while the others
hold still. Surge (0–114 s, heading 0°, distance 0.4 m): 19 levels 6 s apart from −2 to 2.5 ×
``speed`` (−0.4 to 0.5 m/s at the default 0.2), each reached by a 3 s sweep and held 3 s, ahead
and astern in turn so that the vehicle stays within a few metres of where it started (the
tether's drag and pull grow with the length paid out): several speeds because linear and
quadratic damping part only across a range of them, changes of speed because the inertia shows
only while it changes, and sweeps, not steps, because a setpoint step kicks the paper's PD (it
differentiates the error) and the kick pitches a vehicle whose thrusters sit below its centre, a
coupling the one-axis model would read as inertia. Yaw (114–214 s, surge 0): heading steps of
10–135° either way (a step's peak rate grows with its size), then sweeps at 5, 15 and 30 °/s, each
a steady turn at its rate. Heave (214–310 s, surge 0, heading 0°): distance steps, then sweeps at
0.03 to 0.2 m/s either way between 0.25 and 1.0 m (vision's distance holds there;
``fuzzy.DISTANCE``'s range is 0.1–2 m): the quadratic term shows only above about 0.14 m/s. Every
setpoint is within the controllers' ranges (surge within ``fuzzy.SURGE.setpoint_range``: ``speed``
is at most 0.2 m/s); the fastest turn is a step's, as in the paper's own 90° steps.

The operating envelope, also rovlib's own: ``envelope`` holds one cell of the grid
distance (``ENVELOPE_DISTANCES_M``: 0.2, 0.3, 0.45, 0.6 m) x speed (``ENVELOPE_SPEEDS``: 0.1, 0.2,
0.3 m/s) for 30 s, heading 0°; ``envelope-yaw`` adds fast yaw, heading steps 0, 90, 0, -90, 0°
every 6 s (the autopilot turns at up to about 50°/s). ``scenario("envelope", speed,
distance=0.3)`` or ``envelope(0.3, speed)``; any simulated condition
(``rovlib.sim.conditions``) can be flown in any cell.

The constant rows of Tables 2-4 are one flight (``SAME_FLIGHT``): same setpoints, same length,
scored on heading, surge or distance; campaigns fly it once per speed, column and seed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rovlib.control import fuzzy
from rovlib.core.errors import RovlibError, require_positive

STEP_S = 30.0
PAPER_SPEEDS = (0.1, 0.2)
DISTANCE_RANGE_M = (0.2, 0.6)


@dataclass(frozen=True)
class Setpoints:
    """What the controllers are asked for at one instant."""

    heading_rad: float
    surge_m_s: float
    distance_m: float


@dataclass(frozen=True)
class Scenario:
    """A named experiment: setpoint profiles over ``duration_s`` at forward ``speed`` (m/s)."""

    name: str
    table: int | None  # the paper's table, None for rovlib's own scenarios
    controlled: tuple[str, ...]
    speed: float
    duration_s: float
    description: str
    _profile: Callable[[float], tuple[float, float, float]]
    # how it was made (the maker's name and arguments: ``scenario``, ``envelope``,
    # ``rovlib.studies.tuning.step_scenario``), which with the code determines the profile: the result
    # cache's key for a run of it (``rovlib.studies.cache.run``). None for a scenario made by hand.
    recipe: dict | None = dataclasses.field(default=None, compare=False)

    def setpoints(self, t: float) -> Setpoints:
        """The setpoints at time ``t`` (s); after the end the last ones hold."""
        heading_deg, surge, distance = self._profile(min(max(float(t), 0.0), self.duration_s))
        return Setpoints(math.radians(heading_deg), surge, distance)

    def describe(self) -> str:
        """One line: name, paper table, controlled quantities, speed, profile."""
        table = f"Table {self.table}" if self.table else "rovlib "
        return (f"{self.name:18s} {table}  controls {'+'.join(self.controlled):24s} "
                f"speed {self.speed:g} m/s  {self.duration_s:g} s  {self.description}")


def _steps(values, t):
    """The value of a staircase that holds each of ``values`` for STEP_S seconds."""
    return values[min(int(t // STEP_S), len(values) - 1)]


def _variable_heading(speed):
    headings = (0, 90, 180, 270, 360)
    return (lambda t: (_steps(headings, t), speed, 0.4), len(headings) * STEP_S,
            "heading steps 0-90-180-270-360 deg every 30 s, surge at speed, distance 0.4 m")


def _constant_heading(speed):
    return (lambda t: (0.0, speed, 0.4), 4 * STEP_S,
            "heading held at 0 deg against disturbances, surge at speed, distance 0.4 m")


def _variable_surge(speed):
    surges = (0.0, speed, speed / 2, speed, 0.0)
    headings = (0, 0, 30, -30, 0)
    return (lambda t: (_steps(headings, t), _steps(surges, t), 0.4), len(surges) * STEP_S,
            "surge steps 0, speed, speed/2, speed, 0 every 30 s with heading steps within "
            "+-30 deg, distance 0.4 m")


def _constant_surge(speed):
    return (lambda t: (0.0, speed, 0.4), 4 * STEP_S,
            "surge held at speed, heading 0 deg, distance 0.4 m")


def _variable_distance(speed):
    distances = (0.4, 0.2, 0.6, 0.3, 0.5)
    return (lambda t: (0.0, speed, _steps(distances, t)), len(distances) * STEP_S,
            "distance steps 0.4-0.2-0.6-0.3-0.5 m every 30 s, surge at speed, heading 0 deg")


def _constant_distance(speed):
    return (lambda t: (0.0, speed, 0.4), 4 * STEP_S,
            "distance held at 0.4 m, surge at speed, heading 0 deg")


def _combined(speed):
    headings = (0, 90, 180, 270, 360, 360)
    surges = (0.0, speed, speed / 2, speed, speed / 2, 0.0)
    distances = (0.4, 0.6, 0.2, 0.5, 0.3, 0.4)
    return (lambda t: (_steps(headings, t), _steps(surges, t), _steps(distances, t)),
            len(headings) * STEP_S,
            "heading 0-360 deg, surge 0-speed and distance 0.2-0.6 m, all stepping together "
            "every 30 s")


def _survey(speed):
    headings = (0, 10, 0, -10)
    distances = (0.45, 0.40, 0.50, 0.45)
    return (lambda t: (headings[min(int(t // 15), 3)], speed, distances[min(int(t // 15), 3)]),
            60.0, "surge at speed, heading steps 0/+10/0/-10 deg and distance 0.45/0.40/0.50/0.45 m "
                  "every 15 s")


def _pieces(pieces, t):
    """The value at ``t`` of a profile of pieces (start s, end s, value at start, value at end):
    a hold where the two values agree, a sweep (a ramp) where they differ."""
    for start, end, first, last in pieces:
        if t < end:
            return first + (last - first) * (t - start) / (end - start)
    return pieces[-1][3]


def _profile(*knots):
    """Pieces from knots (duration s, value) for a hold or (duration s, first, last) for a
    sweep, one after another from t = 0."""
    pieces, start = [], 0.0
    for knot in knots:
        duration, first, last = (knot[0], knot[1], knot[1]) if len(knot) == 2 else knot
        pieces.append((start, start + duration, float(first), float(last)))
        start += duration
    return tuple(pieces)


# the identification mission (module docstring): the surge levels in units of ``speed``
# (ahead and astern in turn, so that the vehicle stays within a few metres of where it started)
IDENTIFICATION_SURGES = (0, 0.5, -0.5, 1.0, -1.0, 0.25, -0.25, 1.75, -1.5, 0.75, -0.75, 2.5, -2.0,
                         1.25, -1.25, 0.5, -0.25, 0.25, 0)
IDENTIFICATION_SURGE_S = 114.0
# each surge level is reached by a sweep of this long, not a step: a setpoint step kicks the
# paper's PD (it differentiates the error) and the kick pitches a vehicle whose thrusters sit
# below its centre (the BlueROV2's, 8.5 cm), a coupling the one-axis model reads as inertia
IDENTIFICATION_SURGE_RAMP_S = 3.0
# heading steps of 10-135° (holds of 4-8 s), then sweeps at 5, 15 and 30 °/s either way (deg)
IDENTIFICATION_HEADINGS = _profile(
    (4, 0), (5, 10), (5, -10), (5, 20), (6, -25), (6, 45), (7, -45), (7, 90), (8, -45), (7, 90),
    (10, 90, 140), (10, 140, -10), (5, -10, 140), (3, 140), (5, 140, -10), (2, -10, 0), (5, 0))
# distance steps, then sweeps at 0.03 to 0.2 m/s either way (m): quadratic heave damping shows only
# above the speed where it equals the linear, about 0.14 m/s on both simulated hulls
IDENTIFICATION_DISTANCES = _profile(
    (5, 0.4), (6, 0.25), (6, 0.8), (6, 0.3), (6, 1.0), (10, 1.0, 0.7), (7.5, 0.7, 0.25), (3, 0.25),
    (6, 0.25, 0.85), (3, 0.85), (4, 0.85, 0.25), (3, 0.25), (3.75, 0.25, 1.0), (3, 1.0),
    (3.75, 1.0, 0.25), (3, 0.25), (10, 0.25, 0.55), (2.5, 0.55, 0.4), (4.5, 0.4))
#: The scaling-factor overrides (``rovlib.live.loop_settings.LoopSettings.factors``) the simulated hulls fly the
#: identification mission with: the paper's on the VideoRay, the paper's kind of vehicle; on the
#: BlueROV2 the output factors reduced, as a pilot would on a new vehicle — with the paper's, its
#: eight T200s (lag 0.43 s, 4-20 times the VideoRay's thrust per unit of inertia) limit-cycle in
#: heading and distance (at seed 0, stereo: vision valid in 11 % of the loops, 0.05-1.9 m off the
#: bottom, 443 loops in the safe state); at a distance output factor of 0.15 a ±0.15 m
#: oscillation remains, whose one amplitude cannot part linear from quadratic heave damping.
IDENTIFICATION_FACTORS = {
    "videoray": {},
    "bluerov2": {"heading": (0.02, 0.01, 0.2), "distance": (1.0, 3.0, 0.1),
                 "depth": (1.0, 3.0, 0.1), "surge": (2.0, 3.0, 0.5)},
}


def _identification(speed):
    surges = tuple(v * speed for v in IDENTIFICATION_SURGES)
    low, high = fuzzy.SURGE.setpoint_range
    if not (low <= min(surges) and max(surges) <= high):
        raise RovlibError(f"identification at speed {speed:g} m/s asks for surges of up to "
                          f"{2.5 * speed:g} m/s, beyond the surge controller's {low:g} to "
                          f"{high:g} m/s: choose a speed up to {high / 2.5:g} m/s")
    step = IDENTIFICATION_SURGE_S / len(surges)
    ramp = IDENTIFICATION_SURGE_RAMP_S
    knots = [(step, surges[0])]
    for before, level in zip(surges, surges[1:]):
        knots += [(ramp, before, level), (step - ramp, level)]
    surge_pieces = _profile(*knots)
    yaw_end = IDENTIFICATION_SURGE_S + IDENTIFICATION_HEADINGS[-1][1]
    heave_s = IDENTIFICATION_DISTANCES[-1][1]

    def profile(t):
        if t < IDENTIFICATION_SURGE_S:
            return 0.0, _pieces(surge_pieces, t), 0.4
        if t < yaw_end:
            return _pieces(IDENTIFICATION_HEADINGS, t - IDENTIFICATION_SURGE_S), 0.0, 0.4
        return 0.0, 0.0, _pieces(IDENTIFICATION_DISTANCES, t - yaw_end)
    return (profile, yaw_end + heave_s,
            f"surge sweeps to {min(surges):g}..{max(surges):g} m/s every {step:g} s, then "
            "heading steps 10-135 deg and sweeps 5-30 deg/s, then distance steps and sweeps "
            "0.25-1.0 m")


_FACTORIES = {
    "variable-heading": (2, ("heading",), _variable_heading),
    "constant-heading": (2, ("heading",), _constant_heading),
    "variable-surge": (3, ("surge",), _variable_surge),
    "constant-surge": (3, ("surge",), _constant_surge),
    "variable-distance": (4, ("distance",), _variable_distance),
    "constant-distance": (4, ("distance",), _constant_distance),
    "combined": (5, ("heading", "surge", "distance"), _combined),
    "survey": (None, ("heading", "surge", "distance"), _survey),
}
NAMES = tuple(_FACTORIES)
#: rovlib's scenarios that are not the paper's experiments nor the envelope's cells, by name
OWN = {"identification": (None, ("heading", "surge", "distance"), _identification)}

#: Scenarios that are another's flight under a table's name: the constant rows of Tables 2, 3
#: and 4 all hold heading 0°, surge at speed and distance 0.4 m for 120 s, and each table scores
#: its own quantity of that one flight. A campaign flies it once (``flown_as``).
SAME_FLIGHT = {"constant-surge": "constant-heading", "constant-distance": "constant-heading"}


def flown_as(name: str) -> str:
    """The scenario whose flight ``name`` is (``SAME_FLIGHT``; itself for most)."""
    return SAME_FLIGHT.get(name, name)


ENVELOPE_NAMES = ("envelope", "envelope-yaw")
ENVELOPE_DISTANCES_M = (0.2, 0.3, 0.45, 0.6)
ENVELOPE_SPEEDS = (0.1, 0.2, 0.3)
ENVELOPE_STEP_S = 6.0


def envelope(distance_m: float = 0.45, speed: float = 0.2, fast_yaw: bool = False,
             duration_s: float = 30.0) -> Scenario:
    """One cell of the operating envelope: distance ``distance_m`` held at forward ``speed``;
    with ``fast_yaw`` the heading steps 0, 90, 0, -90, 0° every 6 s (module docstring)."""
    distance_m = require_positive("distance", distance_m)
    if not 0.1 <= distance_m <= 1.5:
        raise RovlibError(f"distance {distance_m:g} m is outside the simulator's 0.1-1.5 m")
    speed = _check_speed(speed)
    duration_s = require_positive("duration", duration_s)
    headings = (0, 90, 0, -90, 0) if fast_yaw else (0,)

    def profile(t):
        return headings[min(int(t // ENVELOPE_STEP_S), len(headings) - 1)], speed, distance_m
    what = "heading steps 0/90/0/-90/0 deg every 6 s" if fast_yaw else "heading 0 deg"
    return Scenario(ENVELOPE_NAMES[bool(fast_yaw)], None,
                    ("heading", "surge", "distance"), speed, duration_s,
                    f"distance {distance_m:g} m, surge at speed, {what}", profile,
                    {"envelope": {"distance_m": float(distance_m), "speed": float(speed),
                                  "fast_yaw": bool(fast_yaw), "duration_s": float(duration_s)}})


def _check_speed(speed) -> float:
    speed = require_positive("speed", speed)
    if speed > 1.0:
        raise RovlibError(f"speed {speed:g} m/s is beyond an inspection ROV's envelope (<= 1 m/s)")
    return speed


def scenario(name: str, speed: float = 0.2, distance: float | None = None) -> Scenario:
    """The scenario called ``name`` at forward ``speed`` (m/s; the paper ran 0.1 and 0.2).

    ``distance`` (m) is for the envelope scenarios only (default 0.45 m)."""
    if name in ENVELOPE_NAMES:
        return envelope(0.45 if distance is None else distance, speed,
                        fast_yaw=name == "envelope-yaw")
    factories = {**_FACTORIES, **OWN}
    if name not in factories:
        raise RovlibError(f"unknown scenario {name!r}; known: "
                          f"{', '.join(NAMES + ENVELOPE_NAMES + tuple(OWN))}")
    if distance is not None:
        raise RovlibError(f"scenario {name} has its own distance profile: a distance is for "
                          f"{' and '.join(ENVELOPE_NAMES)} only")
    speed = _check_speed(speed)
    table, controlled, factory = factories[name]
    profile, duration, description = factory(speed)
    return Scenario(name, table, controlled, speed, duration, description, profile,
                    {"scenario": name, "speed": float(speed)})


CHANGEABLE = {"heading_deg": "heading_rad", "surge": "surge_m_s", "distance": "distance_m"}


def with_changes(s: Scenario, changes) -> Callable[[float], Setpoints]:
    """``s.setpoints`` with setpoint changes mid-run: each change ``"T:NAME=VALUE"`` (or a
    tuple (T, NAME, VALUE)) sets NAME (heading_deg, surge m/s, distance m) to VALUE from T s on,
    overriding the scenario's profile for that quantity."""
    parsed = []
    for change in changes:
        if isinstance(change, str):
            when, _, rest = change.partition(":")
            name, _, value = rest.partition("=")
        else:
            when, name, value = change
        try:
            when, value = float(when), float(value)
        except (TypeError, ValueError):
            raise RovlibError(f"setpoint change wants T:NAME=VALUE (e.g. 30:surge=0.1), got "
                              f"{change!r}") from None
        if name not in CHANGEABLE or not (math.isfinite(when) and math.isfinite(value)):
            raise RovlibError(f"setpoint change {change!r}: NAME must be one of "
                              f"{', '.join(CHANGEABLE)} and T, VALUE finite numbers")
        parsed.append((when, CHANGEABLE[name],
                       math.radians(value) if name == "heading_deg" else value))
    parsed.sort(key=lambda c: c[0])

    def setpoints(t: float) -> Setpoints:
        values = dataclasses.asdict(s.setpoints(t))
        for when, field_name, value in parsed:
            if t >= when - 1e-9:
                values[field_name] = value
        return Setpoints(**values)

    return setpoints


def all_scenarios(speed: float = 0.2) -> list[Scenario]:
    """Every scenario at ``speed``."""
    return [scenario(name, speed) for name in NAMES]


def setpoint_series(s: Scenario, times) -> np.ndarray:
    """Setpoints at each of ``times`` as an N x 3 array (heading rad, surge m/s, distance m)."""
    return np.array([[p.heading_rad, p.surge_m_s, p.distance_m]
                     for p in map(s.setpoints, times)])
