"""The operating-envelope study: every condition x distance x speed cell, steady and with
fast yaw, replayed through rovlib ``fast``, rovlib ``paper`` and ORB-SLAM3 stereo on the same
rendered frames.

    python -m rovlib.studies.envelope [--frames N] [--conditions pool,relief] [--distances 0.2,0.45]
                              [--speeds 0.1,0.2,0.3] [--yaw] [--no-peer] [--json out.json]
                              [--figure out.png] [--markdown out.md]

``--json`` writes ``{"code": VERSION, cell name: {method: metrics}, ...}`` and ``--markdown``
names the same code version (``rovlib.studies.stamps``: what ``make check-results`` reads);
``published`` and ``--previous`` read the cells without it.

A cell (``Spec``) is a simulated condition (``rovlib.sim.conditions``: ``pool``, ``relief``,
``turbid`` ...) flown at one distance and forward speed, as the ``envelope`` scenario (heading 0°)
or with fast yaw as ``envelope-yaw`` (heading steps 0, 90, 0, -90, 0° every 6 s, turning at up to
55°/s; ``rovlib.control.missions.envelope``). Its name says all four: "pool 0.2 m 0.1 m/s",
"relief 0.45 m 0.2 m/s yaw". The study (``cells()``, 42 cells): pool and relief at every distance
(0.2, 0.3, 0.45, 0.6 m) x every speed (0.1, 0.2, 0.3 m/s), both with fast yaw at 0.3 and 0.45 m and
0.2 m/s, every other condition at 0.45 m and 0.2 m/s. Given ``--conditions``, ``--distances`` or
``--speeds`` (``--speed`` is one speed), the cells are their product, an axis not given being pool
and relief, every distance, every speed; ``--yaw`` flies that product with fast yaw, its axes not
given being pool and relief, 0.3 and 0.45 m, 0.2 m/s (``--yaw`` alone: the study's yaw cells).

A cell's frames are rendered once before anything is timed, from ``START_S`` (the vehicle at the
cell's distance and speed) or, with fast yaw, from ``YAW_START_S`` (the frame before the first
heading step: the frames hold the onset of the 0 -> 90° turn, its peak rate and its settling), and
every method sees them in turn, the order rotating from frame to frame (as ``benchmarks/peer.py``),
so the machine's load hits them alike. Each method gets the calibration the condition reports
(a wrong one for ``wrong-focal``), the truth is the rendered one (``recording.truth_rows``: the
left camera's mean twist over each interval in its own axes at the interval's start, which is what
the methods estimate, turning or not).

Per cell and method (``metrics``): the share of intervals with a valid twist; the surge error
(|v - v_true| of the camera's v, the vehicle's surge for the downward rig) median and 90th
percentile over the valid intervals, mm/s; the yaw-rate error median (|r - r_true| of the camera's
rate about its z axis, which is the body's z, the vehicle's yaw rate, for the downward rig) over
the valid intervals, mrad/s; the distance error median and p90 as % of the true distance over
frames with a valid distance; the share of all intervals that are valid but wrong
(|(u, v, w) - truth| > max(``WRONG_MM_S``, ``WRONG_SHARE`` of the cell's speed), the threshold
of the out-of-sample study, docs/design.md § Out of sample); the CPU time per frame (median, ms; for ORB-SLAM3 the
peer's threads plus the client's). ``heatmap`` draws the matrix cell x method, ``speed_grid`` one
metric as distance x speed per condition and method; ``failure`` picks the worst interval of
``fast`` in a cell (a frame and its tracks, for the notebook).

The peer (``make peers``) is used when ``rovlib.methods.orbslam3.peer_python`` finds it and the
vocabulary is built under ``build/peers``; otherwise its column is left out, saying why.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from rovlib.core import config
from rovlib.methods import orbslam3
from rovlib.studies import cache, stamps
from rovlib.vision import pipeline
from rovlib.core.errors import RovlibError
from rovlib.sim import conditions as sim_conditions
from rovlib.control import missions
from rovlib.sim import recording

TOP = Path(__file__).resolve().parents[2]
START_S = 5.0  # s into the flight: at the cell's distance and speed
# With fast yaw: one frame before the first heading step (6 s), so that the window opens on a steady
# interval and then holds the 0 -> 90 deg turn from its onset through its peak (~55 deg/s at
# 6.4-6.8 s) to its settling (~9.8 s); 26 frames at 5 Hz end at 10.8 s, before the next step (12 s).
YAW_START_S = missions.ENVELOPE_STEP_S - 1.0 / config.FRAME_RATE_HZ
# a valid interval whose translational error exceeds the larger of these is "wrong": what the
# surge controller would act on (docs/design.md § Out of sample)
WRONG_MM_S, WRONG_SHARE = 20.0, 0.10
METRICS = ("valid", "surge_med", "surge_p90", "yaw_med", "dist_med_pct", "dist_p90_pct", "wrong",
           "cpu_ms")
LABELS = {"valid": "valid %", "surge_med": "surge med\nmm/s", "surge_p90": "surge p90\nmm/s",
          "yaw_med": "yaw rate med\nmrad/s", "dist_med_pct": "dist med\n%",
          "dist_p90_pct": "dist p90\n%", "wrong": "valid but\nwrong %", "cpu_ms": "CPU\nms/frame"}
FULL_DISTANCES_M = missions.ENVELOPE_DISTANCES_M
FULL_SPEEDS = missions.ENVELOPE_SPEEDS
FULL_CONDITIONS = ("pool", "relief")  # at every distance and speed; the others at 0.45 m 0.2 m/s
YAW_DISTANCES_M, YAW_SPEEDS = (0.3, 0.45), (0.2,)  # the fast-yaw cells of pool and relief
YAW_SUFFIX = " yaw"


class Spec(NamedTuple):
    """One cell of the study: condition, distance (m), forward speed (m/s), fast yaw or not."""

    condition: str
    distance_m: float
    speed: float
    fast_yaw: bool = False

    @property
    def name(self) -> str:
        return (f"{self.condition} {self.distance_m:g} m {self.speed:g} m/s"
                + (YAW_SUFFIX if self.fast_yaw else ""))

    @property
    def start_s(self) -> float:
        return YAW_START_S if self.fast_yaw else START_S

    def scenario(self) -> missions.Scenario:
        return missions.envelope(self.distance_m, self.speed, fast_yaw=self.fast_yaw)


_NAME = re.compile(r"(?P<condition>\S+) (?P<distance>\S+) m (?P<speed>\S+) m/s(?P<yaw> yaw)?")


def parse_name(name: str) -> Spec:
    """The ``Spec`` a cell's name (``Spec.name``) was made from, e.g. of a result's keys."""
    match = _NAME.fullmatch(name)
    try:
        return Spec(match["condition"], float(match["distance"]), float(match["speed"]),
                    bool(match["yaw"]))
    except (TypeError, ValueError):  # no match, or no number where the name has one
        raise RovlibError(f"{name!r} is not an envelope cell's name (e.g. 'pool 0.2 m 0.1 m/s')") \
            from None


@dataclass
class Cell:
    spec: Spec
    frames: list = field(default_factory=list, repr=False)
    calibration: object = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return self.spec.name


def cells(conditions=None, distances=None, speeds=None, yaw: bool = False) -> list[Spec]:
    """The cells of the study (module docstring): with nothing given the whole study; otherwise the
    product conditions x distances x speeds, steady or (``yaw``) with fast yaw, an axis not given
    being the study's for that kind of cell. Each is checked (a RovlibError names what is wrong)."""
    if conditions is None and distances is None and speeds is None and not yaw:
        grid = [Spec(c, d, s) for c in FULL_CONDITIONS for d in FULL_DISTANCES_M
                for s in FULL_SPEEDS]
        grid += [Spec(c, d, s, True) for c in FULL_CONDITIONS for d in YAW_DISTANCES_M
                 for s in YAW_SPEEDS]
        return grid + [Spec(c, 0.45, 0.2) for c in sim_conditions.NAMES
                       if c not in FULL_CONDITIONS]
    conditions = conditions or FULL_CONDITIONS
    distances = distances or (YAW_DISTANCES_M if yaw else FULL_DISTANCES_M)
    speeds = speeds or (YAW_SPEEDS if yaw else FULL_SPEEDS)
    for c in conditions:
        sim_conditions.condition(c)  # an unknown name fails here, naming the known ones
    grid = [Spec(c, d, s, bool(yaw)) for c in conditions for d in distances for s in speeds]
    for spec in grid[:len(distances) * len(speeds)]:
        spec.scenario()  # a distance or speed out of range fails here, before any rendering
    return grid


def render(spec, frames: int, seed: int = 0) -> Cell:
    """The frames of cell ``spec`` (a ``Spec`` or its fields as a tuple), rendered
    (``recording.fly_window``, from ``Spec.start_s``) with the condition's rig."""
    spec = Spec(*spec)
    if int(frames) < 2:
        raise RovlibError(f"frames must be at least 2 (one interval), got {frames!r}")
    camera = recording.build_camera(recording.Rig(condition=spec.condition), seed)
    flight = recording.fly_window(spec.scenario(), spec.start_s, int(frames), camera=camera,
                                  seed=seed)
    calibration = camera.reported_calibration or camera.calibration
    return Cell(spec, flight, calibration)


def peer_available() -> tuple[bool, str]:
    python, why = orbslam3.peer_python()
    return (python is not None), ("" if python is not None else why)


def replay(cell: Cell, use_peer: bool = True, keep: bool = False) -> dict:
    """{method: metrics} of the cell; with ``keep`` also the estimates and fast's tracks."""
    methods = {"fast": pipeline.VisionPipeline(cell.calibration, pipeline.FAST),
               "paper": pipeline.VisionPipeline(cell.calibration, pipeline.PAPER)}
    peer = None
    if use_peer:
        from rovlib.sim.vocabulary_frames import training_images
        folder = TOP / "build" / "peers"
        vocabulary = orbslam3.vocabulary(training_images(folder), folder)
        peer = orbslam3.OrbSlam3Stereo(cell.calibration, vocabulary)
        methods["orbslam3 stereo"] = peer
    estimates = {name: [] for name in methods}
    cpu = {name: [] for name in methods}
    tracks = []
    names = list(methods)
    try:
        for k, frame in enumerate(cell.frames):
            for name in names[k % len(names):] + names[:k % len(names)]:
                start = time.process_time()
                estimate = methods[name].process(*frame.images)
                spent = (time.process_time() - start) * 1e3
                if name == "orbslam3 stereo":
                    spent += peer.frames[-1].cpu_ms
                estimates[name].append(estimate)
                cpu[name].append(spent)
                if name == "fast" and keep:
                    state = methods["fast"]._klt
                    tracks.append(np.empty((0, 2)) if state is None else state.rect.copy())
    finally:
        if peer is not None:
            peer.close()
    truth = recording.truth_rows(cell.frames)
    distances = np.array([f.distance_m for f in cell.frames])
    out = {name: metrics(found, truth, distances, cpu[name], cell.spec.speed)
           for name, found in estimates.items()}
    if keep:
        out["_estimates"], out["_tracks"] = estimates, tracks
    return out


def metrics(estimates, truth, distances, cpu_ms, speed: float = 0.0) -> dict:
    """The cell's numbers for one method (module docstring); NaN where nothing was valid.
    ``speed`` (m/s): the cell's, for the threshold of "wrong"."""
    n = len(truth)
    later = estimates[1:n + 1]
    valid = np.array([e.valid for e in later])
    true = np.array([[t[c] for c in "uvw"] for t in truth])
    found = np.array([e.twist[:3] for e in later])
    error = np.linalg.norm(found - true, axis=1) * 1e3
    surge = np.abs(found[:, 1] - true[:, 1]) * 1e3
    # the camera's z axis is the body's z (rovlib.calibration.rig.Mount): its rate r is the vehicle's yaw rate
    yaw = np.abs(np.array([e.twist[5] for e in later]) - [t["r"] for t in truth]) * 1e3
    has_d = np.array([e.distance_valid for e in estimates])
    d_err = np.array([abs(e.distance_m - d) / d * 100 for e, d in zip(estimates, distances)])

    def pct(values, q):
        return float(np.percentile(values, q)) if len(values) else float("nan")
    return {"valid": float(valid.mean() * 100), "surge_med": pct(surge[valid], 50),
            "surge_p90": pct(surge[valid], 90), "yaw_med": pct(yaw[valid], 50),
            "dist_med_pct": pct(d_err[has_d], 50),
            "dist_p90_pct": pct(d_err[has_d], 90),
            "wrong": float((valid & (error > max(WRONG_MM_S, WRONG_SHARE * speed * 1e3)))
                           .mean() * 100),
            "cpu_ms": float(np.median(cpu_ms[1:])) if len(cpu_ms) > 1 else float("nan"),
            "intervals": int(n), "distance_valid": float(has_d.mean() * 100)}


def run(cell_specs, frames: int, use_peer: bool = True, progress=None,
        reuse: bool = False) -> dict:
    """{cell name: {method: metrics}} over ``cell_specs`` (``Spec`` each, or its fields as a
    tuple); each cell rendered, replayed and dropped before the next (memory). With ``reuse`` a
    cell measured before by the same code (and peer) is read from the result cache
    (``rovlib.studies.cache.remember``), its CPU times those of the run that measured it."""
    result = {}
    for spec in (Spec(*s) for s in cell_specs):
        def measure(spec=spec):
            return replay(render(spec, frames), use_peer)
        described = {"envelope cell": spec._asdict(), "frames": int(frames),
                     "peer": bool(use_peer)}
        result[spec.name] = cache.remember(described, measure, peer=use_peer) if reuse \
            else measure()
        if progress:
            progress(spec.name, result[spec.name])
    return result


def matrix(result: dict, metric: str) -> tuple[list[str], list[str], np.ndarray]:
    rows = list(result)
    methods = list(dict.fromkeys(m for r in result.values() for m in r if not m.startswith("_")))
    values = np.array([[result[r].get(m, {}).get(metric, np.nan) for m in methods] for r in rows])
    return rows, methods, values


# good-to-bad limits per metric for the colour scale (green at the first, red at the second)
SCALES = {"valid": (100, 80), "surge_med": (0, 10), "surge_p90": (0, 25), "yaw_med": (0, 10),
          "dist_med_pct": (0, 2), "dist_p90_pct": (0, 5), "wrong": (0, 5), "cpu_ms": (0, 100)}


def heatmap(result: dict, metrics_shown=METRICS):
    """The matrix cell x (metric, method) as one heat map: green good, red bad (``SCALES``),
    grey where a method gave nothing; the numbers written in."""
    import matplotlib.pyplot as plt
    rows = list(result)
    methods = matrix(result, "valid")[1]
    fig, axes = plt.subplots(1, len(metrics_shown), figsize=(1.2 * len(methods) *
                             len(metrics_shown) + 2, 0.35 * len(rows) + 1.6), sharey=True)
    for ax, metric in zip(np.atleast_1d(axes), metrics_shown):
        _paint(ax, matrix(result, metric)[2], metric)
        ax.set_xticks(range(len(methods)), [m.replace(" stereo", "") for m in methods],
                      rotation=60, fontsize=7)
        ax.set_title(LABELS[metric], fontsize=8)
    np.atleast_1d(axes)[0].set_yticks(range(len(rows)), rows, fontsize=7)
    fig.tight_layout()
    return fig


def _paint(ax, values: np.ndarray, metric: str) -> None:
    """``values`` as coloured squares (``SCALES``; grey where NaN), each number written in."""
    good, bad = SCALES[metric]
    badness = np.clip((values - good) / (bad - good), 0, 1)
    ax.imshow(np.ma.masked_invalid(badness), cmap="RdYlGn_r", vmin=0, vmax=1, aspect="auto")
    ax.set_facecolor("0.85")
    ax.grid(False)
    for (i, j), v in np.ndenumerate(values):
        ax.text(j, i, "-" if not np.isfinite(v) else f"{v:.3g}", ha="center", va="center",
                fontsize=7)


def grid(result: dict, metric: str, method: str, condition: str):
    """(distances, speeds, values) of one metric and method over the steady cells of one condition
    in ``result`` (cell names read by ``parse_name``): values[i, j] at distances[i] and speeds[j],
    NaN where the cell or the method is missing."""
    specs = {parse_name(name): by_method for name, by_method in result.items()}
    here = [spec for spec in specs if spec.condition == condition and not spec.fast_yaw]
    distances = sorted({spec.distance_m for spec in here})
    speeds = sorted({spec.speed for spec in here})
    values = np.full((len(distances), len(speeds)), np.nan)
    for spec in here:
        values[distances.index(spec.distance_m), speeds.index(spec.speed)] = \
            specs[spec].get(method, {}).get(metric, np.nan)
    return distances, speeds, values


def speed_grid(result: dict, metric: str = "surge_med", methods=None, conditions=None):
    """One heat map per condition (rows) and method (columns) of ``metric`` over distance x speed
    (``grid``), coloured as ``heatmap``; by default every method and every condition with a
    steady cell in ``result``."""
    import matplotlib.pyplot as plt
    methods = list(methods or matrix(result, "valid")[1])
    conditions = list(conditions or dict.fromkeys(
        parse_name(name).condition for name in result if not parse_name(name).fast_yaw))
    fig, axes = plt.subplots(len(conditions), len(methods), squeeze=False,
                             figsize=(2.6 * len(methods) + 0.6, 2.1 * len(conditions) + 0.4))
    for row, condition in zip(axes, conditions):
        for ax, method in zip(row, methods):
            distances, speeds, values = grid(result, metric, method, condition)
            _paint(ax, values, metric)
            ax.set_xticks(range(len(speeds)), [f"{s:g}" for s in speeds], fontsize=7)
            ax.set_yticks(range(len(distances)), [f"{d:g}" for d in distances], fontsize=7)
            ax.set_xlabel("speed, m/s", fontsize=7)
            ax.set_ylabel(f"{condition}: distance, m", fontsize=7)
            ax.set_title(f"{method.replace(' stereo', '')}: {LABELS[metric]}".replace("\n", " "),
                         fontsize=8)
    fig.tight_layout()
    return fig


def failure(cell: Cell, replayed: dict) -> tuple[int, str]:
    """(frame index, why) of ``fast``'s worst interval in a replayed cell (``keep=True``): the
    first invalid one, else the one of the largest translational error."""
    estimates = replayed["_estimates"]["fast"]
    truth = recording.truth_rows(cell.frames)
    for k, e in enumerate(estimates[1:len(truth) + 1], 1):
        if not e.valid:
            return k, f"invalid: {e.reason}"
    error = [np.linalg.norm(e.twist[:3] - [t[c] for c in "uvw"]) * 1e3
             for e, t in zip(estimates[1:], truth)]
    k = int(np.argmax(error)) + 1
    return k, f"largest error {error[k - 1]:.1f} mm/s"


def table(result: dict) -> str:
    lines = ["| cell | method | " + " | ".join(LABELS[m].replace("\n", " ") for m in METRICS)
             + " |", "|---|---|" + "---|" * len(METRICS)]
    for cell, by_method in result.items():
        for method, r in by_method.items():
            if method.startswith("_"):
                continue
            lines.append(f"| {cell} | {method} | " + " | ".join(
                "-" if not np.isfinite(r.get(m, np.nan)) else f"{r[m]:.3g}" for m in METRICS)
                + " |")  # "-" also for a metric an older result has not
    return "\n".join(lines)


def published() -> dict:
    """The full-size study as committed (``results/envelope.json``, written by ``--json``): what
    notebook 08's text quotes, checked against it at any size."""
    path = TOP / "results" / "envelope.json"
    try:
        return stamps.unstamp(json.loads(path.read_text()))
    except (OSError, ValueError) as error:
        raise RovlibError(f"{path}: no published envelope study ({error})") from None


PEER = "orbslam3 stereo"
TRACKS = 50.0  # % of valid intervals above which a method is said to track a cell
COMPARED = ("surge_med", "surge_p90", "yaw_med")


def against(result: dict, method: str = "fast", reference: str = PEER) -> list[dict]:
    """Where ``reference`` tracks (valid share above ``TRACKS``), ``method`` beside it, cell by
    cell: {"cell", "method": metrics, "reference": metrics, "worse": the ``COMPARED`` errors in
    which ``method`` is larger, plus "valid" if it is valid less often and "wrong" if it is
    wrong more often}. Cells without the reference are left out."""
    rows = []
    for cell, by_method in result.items():
        mine, theirs = by_method.get(method), by_method.get(reference)
        if mine is None or theirs is None or not theirs["valid"] > TRACKS:
            continue
        worse = [m for m in COMPARED if not mine[m] <= theirs[m]]  # NaN (nothing valid): worse
        worse += ["valid"] * (mine["valid"] < theirs["valid"]) + \
            ["wrong"] * (mine["wrong"] > theirs["wrong"])
        rows.append({"cell": cell, "method": mine, "reference": theirs, "worse": worse})
    return rows


def against_table(rows: list[dict], method: str = "fast", reference: str = PEER) -> str:
    """``against``'s rows as Markdown: valid %, surge median / p90 and yaw-rate median of both,
    and where ``method`` is the worse."""
    def numbers(m):
        return f"{m['valid']:.0f} | {m['surge_med']:.2f} / {m['surge_p90']:.2f} | " \
               f"{m['yaw_med']:.2f}"
    lines = [f"| cell | {method} valid % | surge med / p90 mm/s | yaw med mrad/s | {reference} "
             f"valid % | surge med / p90 mm/s | yaw med mrad/s | {method} worse in |",
             "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['cell']} | {numbers(r['method'])} | {numbers(r['reference'])} | "
              f"{', '.join(r['worse']) or '-'} |" for r in rows]
    return "\n".join(lines)


def before_after(previous: dict, result: dict, method: str = "fast") -> str:
    """Markdown: ``method`` in the cells of both results, valid %, surge median / p90 and valid
    but wrong %, before -> after (e.g. the committed study against a new run)."""
    def pair(a, b, key, fmt="{:.0f}"):
        return " → ".join("–" if not np.isfinite(v) else fmt.format(v)
                          for v in (a.get(key, np.nan), b.get(key, np.nan)))
    lines = ["| cell | valid % | surge median mm/s | surge p90 mm/s | valid but wrong % |",
             "|---|---|---|---|---|"]
    for cell in result:
        if method in result[cell] and method in previous.get(cell, {}):
            a, b = previous[cell][method], result[cell][method]
            lines.append(f"| {cell} | {pair(a, b, 'valid')} | {pair(a, b, 'surge_med', '{:.2f}')}"
                         f" | {pair(a, b, 'surge_p90', '{:.2f}')} | {pair(a, b, 'wrong')} |")
    return "\n".join(lines)


def page(result: dict, previous: dict | None = None, note: str = "",
         code: str | None = None) -> str:
    """The study as a Markdown page (``results/envelope.md``): how it was measured, every cell and
    method (``table``), ``fast`` against ORB-SLAM3 stereo where it tracks (``against``) and,
    given ``previous``, ``fast`` before and after (``before_after``). Every number comes from
    ``result``; ``note`` says when and on what; the page names the code version ``code`` that
    measured it (by default this code's: ``stamps.markdown``)."""
    parts = [f"# The operating envelope: `fast`, `paper` and ORB-SLAM3 stereo on the "
             f"same frames\n\nEach cell rendered once ({START_S:g} s into the `envelope` "
             f"scenario at the cell's distance and speed; fast-yaw cells from {YAW_START_S:g} s of "
             f"`envelope-yaw`) and replayed through the methods in rotating order "
             f"(`python -m rovlib.studies.envelope`; notebook 08 at full size). Surge error |v − v_true| "
             f"and yaw-rate error |r − r_true| over the valid intervals; distance error in % of "
             f"the distance; valid but wrong: a valid interval with a translational error above "
             f"max({WRONG_MM_S:g} mm/s, {WRONG_SHARE:.0%} of the speed); CPU: process time "
             f"per frame (all threads; ORB-SLAM3: its "
             f"threads plus the client's). {stamps.markdown(code)} {note}".rstrip(),
             "## Every cell\n\n" + table(result)]
    rows = against(result)
    if rows:
        worse = sum(bool(r["worse"]) for r in rows)
        parts.append(f"## `fast` against ORB-SLAM3 stereo where it tracks (over {TRACKS:g} % "
                     f"valid)\n\n`fast` is the worse in some error or share in {worse} of "
                     f"{len(rows)} cells.\n\n" + against_table(rows))
    if previous:
        parts.append("## `fast` before → after (the same cells)\n\n"
                     + before_after(previous, result))
    return "\n\n".join(parts) + "\n"


def _write(path: str, text: str) -> None:
    """``text`` to ``path`` through a temporary file beside it: no partial file if stopped."""
    path = Path(path)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                         suffix=".partial")
    try:
        with os.fdopen(handle, "w") as file:
            file.write(text)
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise


def _floats(option: str, text: str | None):
    """The comma-separated numbers given to ``option``, None if it was not given."""
    if text is None:
        return None
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise RovlibError(f"{option} wants comma-separated numbers (e.g. 0.1,0.3), got {text!r}") \
            from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rovlib.studies.envelope",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=26, help="frames per cell (default 26)")
    parser.add_argument("--conditions", help="comma-separated condition names (default: the "
                        "study's, pool and relief when any axis is given)")
    parser.add_argument("--distances", help="comma-separated distances, m (default: 0.2,0.3,"
                        "0.45,0.6 for pool and relief, 0.45 for the others; 0.3,0.45 with --yaw)")
    parser.add_argument("--speeds", help="comma-separated forward speeds, m/s (default: 0.1,0.2,0.3"
                        " for pool and relief, 0.2 for the others and with --yaw)")
    parser.add_argument("--speed", help="one forward speed, m/s: the same as --speeds SPEED")
    parser.add_argument("--yaw", action="store_true", help="fly the cells with fast yaw "
                        "(envelope-yaw); alone: the study's yaw cells")
    parser.add_argument("--no-peer", action="store_true", help="leave ORB-SLAM3 out")
    parser.add_argument("--json", help="write the results here")
    parser.add_argument("--figure", help="draw the heat map here (PNG)")
    parser.add_argument("--markdown", help="write the study as a Markdown page here (``page``)")
    parser.add_argument("--previous", help="an earlier --json: the page shows fast before -> after")
    parser.add_argument("--note", default="", help="the page's line on when and with which code")
    args = parser.parse_args(argv)
    code = stamps.version()  # the code that measures, before the cells (hours at full size)
    try:
        previous = None
        if args.previous:
            try:
                previous = stamps.unstamp(json.loads(Path(args.previous).read_text()))
            except (OSError, ValueError) as error:
                raise RovlibError(f"--previous {args.previous}: not a study's JSON ({error})") \
                    from None
        if args.speed is not None and args.speeds is not None:
            raise RovlibError("give --speed or --speeds, not both")
        speeds = _floats("--speeds", args.speeds) or _floats("--speed", args.speed)
        if args.speed is not None and len(speeds) != 1:
            raise RovlibError(f"--speed wants one number (several: --speeds), got {args.speed!r}")
        specs = cells(args.conditions.split(",") if args.conditions else None,
                      _floats("--distances", args.distances), speeds, args.yaw)
        use_peer, why = (False, "--no-peer") if args.no_peer else peer_available()
        if not use_peer:
            print(f"ORB-SLAM3 stereo left out: {why}")
        result = run(specs, args.frames, use_peer,
                     progress=lambda name, r: print(f"{name}: " + "; ".join(
                         f"{m} {v['valid']:.0f}% {v['surge_med']:.2g}/{v['surge_p90']:.2g} mm/s "
                         f"{v['yaw_med']:.2g} mrad/s"
                         for m, v in r.items()), flush=True))
    except RovlibError as error:
        parser.exit(2, f"rovlib.studies.envelope: {error}\n")
    print(table(result))
    if args.json:
        _write(args.json, json.dumps(stamps.stamp(result, code), indent=1) + "\n")
    if args.markdown:
        _write(args.markdown, page(result, previous, args.note, code))
    if args.figure:
        heatmap(result).savefig(args.figure, dpi=120)
    return 0


if __name__ == "__main__":
    sys.exit(main())
