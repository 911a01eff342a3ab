"""The operating-envelope study (issue 16): every condition x distance cell, replayed through
rovlib ``fast``, rovlib ``paper`` and ORB-SLAM3 stereo on the same rendered frames.

    python -m rovlib.envelope [--frames N] [--conditions pool,relief] [--distances 0.2,0.45]
                              [--speed 0.2] [--no-peer] [--json out.json] [--figure out.png]

A cell is a simulated condition (``rovlib.sim.conditions``: ``pool``, ``relief``, ``turbid`` ...)
flown as the ``envelope`` scenario at one distance and speed (``rovlib.sim.scenarios.envelope``);
its frames are rendered once, from ``START_S`` (the vehicle at speed), before anything is timed,
and every method sees them in turn, the order rotating from frame to frame (as
``benchmarks/peer.py``), so the machine's load hits them alike. Each method gets the calibration
the condition reports (a wrong one for ``wrong-focal``), the truth is the rendered one.

Per cell and method (``metrics``): the share of intervals with a valid twist; the surge error
(|v - v_true| of the camera's v, the vehicle's surge for the downward rig) median and 90th
percentile over the valid intervals, mm/s; the distance error median and p90 as % of the true
distance over frames with a valid distance; the share of all intervals that are valid but wrong
(|(u, v, w) - truth| > ``WRONG_MM_S``); the CPU time per frame (median, ms; for ORB-SLAM3 the
peer's threads plus the client's). ``heatmap`` draws the matrix cell x method; ``failure``
picks the worst interval of ``fast`` in a cell (a frame and its tracks, for the notebook).

The peer (``make peers``) is used when ``rovlib.orbslam3.peer_python`` finds it and the
vocabulary is built under ``build/peers``; otherwise its column is left out, saying why.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rovlib import orbslam3, pipeline
from rovlib.errors import RovlibError
from rovlib.sim import conditions as sim_conditions
from rovlib.sim import recording, scenarios

TOP = Path(__file__).resolve().parents[1]
START_S = 5.0  # s into the flight: at the cell's distance and speed
WRONG_MM_S = 20.0  # a valid interval whose translational error exceeds this is "wrong"
METRICS = ("valid", "surge_med", "surge_p90", "dist_med_pct", "dist_p90_pct", "wrong", "cpu_ms")
LABELS = {"valid": "valid %", "surge_med": "surge med\nmm/s", "surge_p90": "surge p90\nmm/s",
          "dist_med_pct": "dist med\n%", "dist_p90_pct": "dist p90\n%",
          "wrong": "valid but\nwrong %", "cpu_ms": "CPU\nms/frame"}
FULL_DISTANCES_M = scenarios.ENVELOPE_DISTANCES_M
FULL_CONDITIONS = ("pool", "relief")  # at every distance; the others at 0.45 m (``cells``)


@dataclass
class Cell:
    condition: str
    distance_m: float
    speed: float
    frames: list = field(default_factory=list, repr=False)
    calibration: object = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return f"{self.condition} {self.distance_m:g} m {self.speed:g} m/s"


def cells(conditions=None, distances=None, speed: float = 0.2) -> list[tuple[str, float, float]]:
    """(condition, distance, speed) of the study: the named conditions (default: pool and relief
    at every distance of the envelope, every other condition at 0.45 m)."""
    if conditions is None and distances is None:
        out = [(c, d, speed) for c in FULL_CONDITIONS for d in FULL_DISTANCES_M]
        return out + [(c, 0.45, speed) for c in sim_conditions.NAMES if c not in FULL_CONDITIONS]
    conditions = conditions or FULL_CONDITIONS
    for c in conditions:
        sim_conditions.condition(c)  # an unknown name fails here, naming the known ones
    return [(c, d, speed) for c in conditions for d in (distances or FULL_DISTANCES_M)]


def render(condition: str, distance_m: float, speed: float, frames: int, seed: int = 0) -> Cell:
    """The cell's frames, rendered (``recording.fly_window``) with the condition's rig."""
    if int(frames) < 2:
        raise RovlibError(f"frames must be at least 2 (one interval), got {frames!r}")
    camera = recording.build_camera(recording.Rig(condition=condition), seed)
    flight = recording.fly_window(scenarios.envelope(distance_m, speed), START_S, int(frames),
                                  camera=camera, seed=seed)
    calibration = camera.reported_calibration or camera.calibration
    return Cell(condition, distance_m, speed, flight, calibration)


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
    out = {name: metrics(found, truth, distances, cpu[name]) for name, found in estimates.items()}
    if keep:
        out["_estimates"], out["_tracks"] = estimates, tracks
    return out


def metrics(estimates, truth, distances, cpu_ms) -> dict:
    """The cell's numbers for one method (module docstring); NaN where nothing was valid."""
    n = len(truth)
    later = estimates[1:n + 1]
    valid = np.array([e.valid for e in later])
    true = np.array([[t[c] for c in "uvw"] for t in truth])
    found = np.array([e.twist[:3] for e in later])
    error = np.linalg.norm(found - true, axis=1) * 1e3
    surge = np.abs(found[:, 1] - true[:, 1]) * 1e3
    has_d = np.array([e.distance_valid for e in estimates])
    d_err = np.array([abs(e.distance_m - d) / d * 100 for e, d in zip(estimates, distances)])

    def pct(values, q):
        return float(np.percentile(values, q)) if len(values) else float("nan")
    return {"valid": float(valid.mean() * 100), "surge_med": pct(surge[valid], 50),
            "surge_p90": pct(surge[valid], 90), "dist_med_pct": pct(d_err[has_d], 50),
            "dist_p90_pct": pct(d_err[has_d], 90),
            "wrong": float((valid & (error > WRONG_MM_S)).mean() * 100),
            "cpu_ms": float(np.median(cpu_ms[1:])) if len(cpu_ms) > 1 else float("nan"),
            "intervals": int(n), "distance_valid": float(has_d.mean() * 100)}


def run(cell_specs, frames: int, use_peer: bool = True, progress=None) -> dict:
    """{cell name: {method: metrics}} over ``cell_specs`` ((condition, distance, speed) each);
    each cell rendered, replayed and dropped before the next (memory)."""
    result = {}
    for spec in cell_specs:
        cell = render(*spec, frames)
        result[cell.name] = replay(cell, use_peer)
        if progress:
            progress(cell.name, result[cell.name])
    return result


def matrix(result: dict, metric: str) -> tuple[list[str], list[str], np.ndarray]:
    rows = list(result)
    methods = list(dict.fromkeys(m for r in result.values() for m in r if not m.startswith("_")))
    values = np.array([[result[r].get(m, {}).get(metric, np.nan) for m in methods] for r in rows])
    return rows, methods, values


# good-to-bad limits per metric for the colour scale (green at the first, red at the second)
SCALES = {"valid": (100, 80), "surge_med": (0, 10), "surge_p90": (0, 25), "dist_med_pct": (0, 2),
          "dist_p90_pct": (0, 5), "wrong": (0, 5), "cpu_ms": (0, 100)}


def heatmap(result: dict, metrics_shown=METRICS):
    """The matrix cell x (metric, method) as one heat map: green good, red bad (``SCALES``),
    grey where a method gave nothing; the numbers written in."""
    import matplotlib.pyplot as plt
    rows = list(result)
    methods = matrix(result, "valid")[1]
    fig, axes = plt.subplots(1, len(metrics_shown), figsize=(1.2 * len(methods) *
                             len(metrics_shown) + 2, 0.35 * len(rows) + 1.6), sharey=True)
    for ax, metric in zip(np.atleast_1d(axes), metrics_shown):
        _, _, values = matrix(result, metric)
        good, bad = SCALES[metric]
        badness = np.clip((values - good) / (bad - good), 0, 1)
        ax.imshow(np.ma.masked_invalid(badness), cmap="RdYlGn_r", vmin=0, vmax=1, aspect="auto")
        ax.set_facecolor("0.85")
        for (i, j), v in np.ndenumerate(values):
            ax.text(j, i, "-" if not np.isfinite(v) else f"{v:.3g}", ha="center", va="center",
                    fontsize=7)
        ax.set_xticks(range(len(methods)), [m.replace(" stereo", "") for m in methods],
                      rotation=60, fontsize=7)
        ax.set_title(LABELS[metric], fontsize=8)
    np.atleast_1d(axes)[0].set_yticks(range(len(rows)), rows, fontsize=7)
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
                "-" if not np.isfinite(r[m]) else f"{r[m]:.3g}" for m in METRICS) + " |")
    return "\n".join(lines)


def _floats(text):
    return tuple(float(v) for v in text.split(",")) if text else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rovlib.envelope",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=26, help="frames per cell (default 26)")
    parser.add_argument("--conditions", help="comma-separated condition names (default: all)")
    parser.add_argument("--distances", help="comma-separated distances, m (default: 0.2,0.3,"
                        "0.45,0.6 for pool and relief, 0.45 for the others)")
    parser.add_argument("--speed", type=float, default=0.2, help="m/s (default 0.2)")
    parser.add_argument("--no-peer", action="store_true", help="leave ORB-SLAM3 out")
    parser.add_argument("--json", help="write the results here")
    parser.add_argument("--figure", help="draw the heat map here (PNG)")
    args = parser.parse_args(argv)
    try:
        specs = cells(args.conditions.split(",") if args.conditions else None,
                      _floats(args.distances), args.speed)
        use_peer, why = (False, "--no-peer") if args.no_peer else peer_available()
        if not use_peer:
            print(f"ORB-SLAM3 stereo left out: {why}")
        result = run(specs, args.frames, use_peer,
                     progress=lambda name, r: print(f"{name}: " + "; ".join(
                         f"{m} {v['valid']:.0f}% {v['surge_med']:.2g}/{v['surge_p90']:.2g} mm/s"
                         for m, v in r.items()), flush=True))
    except RovlibError as error:
        parser.exit(2, f"rovlib.envelope: {error}\n")
    print(table(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    if args.figure:
        heatmap(result).savefig(args.figure, dpi=120)
    return 0


if __name__ == "__main__":
    sys.exit(main())
