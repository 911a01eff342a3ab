"""The out-of-sample study: long flights over photographs the methods were not tuned on, rendered by
a renderer they were not tuned with, scored with an interval beside every number.

    python -m rovlib.studies.outofsample --split test [--cells NAME,...] [--frames 301] [--peer-runs 3]
                                 [--ablation] [--no-peer] [--json out.json] [--markdown out.md]

``--json`` writes ``{"code": VERSION, cell name: {method: metrics}, ...}`` and ``--markdown``
names the same code version (``rovlib.studies.stamps``: what ``make check-results`` reads);
``published`` and ``--development`` read the cells without it.

The envelope study (``rovlib.studies.envelope``) is where ``fast`` was developed: its cells, 26 frames
each, one seed, rendered by ``rovlib.sim.camera`` over the EUVP mosaic. This study asks whether
what it found holds elsewhere. Its flights are rendered by ``rovlib.sim.photo_floor`` (its own
ray-plane renderer, mosaic, water and noise), their trajectories drawn here (``trajectory``:
surge with a 10 % swell, sway, a roll and pitch wobble of 2°, an altitude swell, a heading that
wanders or, turning, sweeps at up to 30°/s, from a start time and place drawn from the seed),
300 intervals a cell at 5 Hz (0 wrong of 300 bounds the rate below 1.3 % at 95 %).

Two splits (docs/design.md § Out of sample): ``development`` (photographs EUVP 1-6 and SUBVO
frames 21-32, seeds from 0) is what a change to a method may be tuned on; ``test`` (EUVP 7-12 and
the held-out SUBVO frames 33-52, seeds from 1000) is only measured, at the final code, and each
look is logged in docs/design.md. Both splits fly the same cells (``CELLS``): 0.2 to 2 m from
the bottom, 0.1 to 0.3 m/s, a dive from 0.6 to 0.2 m, turning with the right camera 10 ms late,
murky water.

Per cell and method (``metrics``): the valid share with its Wilson interval; the surge error
|v - v_true| median and 90th percentile over the valid intervals with bootstrap intervals; the
yaw-rate and distance errors; "valid but wrong", an interval where anything the controllers use
is off: a valid twist whose translation is off by more than max(20 mm/s, 10 % of the speed) or
whose yaw rate by more than 20 mrad/s, or a valid distance off by more than 2 %, as a share of all
intervals and of the valid ones (each with its Wilson interval); CPU per frame. ORB-SLAM3 stereo
(``--peer-runs``: it is not deterministic) is flown several times on the same frames, its runs
reported one by one and as their spread. ``--ablation`` adds the paper's configuration with each
single departure from its literal reading (``ABLATION``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from rovlib.core import config, kinematics, stats
from rovlib.methods import orbslam3
from rovlib.studies import envelope, stamps
from rovlib.vision import pipeline
from rovlib.core.errors import RovlibError
from rovlib.calibration.geometry import mount_rotation
from rovlib.sim import photo_floor, sensors
from rovlib.sim.camera import simulated_calibration

FRAMES = 301  # 300 intervals a cell
SEEDS = {"development": 0, "test": 1000}
DEPTH_M = 5.0  # the floor's depth: the vehicle may fly 2 m above it and stay under water
LEVER_M = np.array([0.0, -0.05, 0.0])  # the left camera in the body frame (rovlib.calibration.rig.Mount)
TURN_PERIOD_S = 12.0
TURN_PEAK_RATE = math.radians(30.0)
WRONG_SPEED_M_S, WRONG_SPEED_SHARE = 0.020, 0.10  # translation: max(20 mm/s, 10 % of the speed)
WRONG_YAW_RAD_S = 0.020
WRONG_DISTANCE = 0.02
PEER = "orbslam3 stereo"
GYRO_BIAS, GYRO_NOISE_DENSITY = sensors.GYRO_TURN_ON_BIAS_STD, sensors.GYRO_NOISE_DENSITY
#: the paper's configuration, and each single departure from its literal reading alone
ABLATION = {
    "paper + mean Jacobian": dataclasses.replace(pipeline.PAPER, jacobian="mean"),
    "paper + disparity bound": dataclasses.replace(pipeline.PAPER, distance_range_m=(0.15, 1.2)),
}


class FlightSpec(NamedTuple):
    """One cell: photo family, altitude at start and end (m), forward speed (m/s), turning,
    water (``photo_floor.WATERS``), right camera's delay (ms)."""

    family: str
    altitude_m: tuple[float, float]
    speed: float
    turning: bool = False
    water: str = "clear"
    skew_ms: float = 0.0

    @property
    def name(self) -> str:
        a, b = self.altitude_m
        where = f"{a:g} m" if a == b else f"dive {a:g}-{b:g} m"
        extra = (" turning" if self.turning else "") + \
            (f" skew-{self.skew_ms:g}ms" if self.skew_ms else "") + \
            (f" {self.water}" if self.water != "clear" else "")
        return f"{self.family} {where} {self.speed:g} m/s{extra}"


CELLS = (
    FlightSpec("seabed", (0.2, 0.2), 0.2),
    FlightSpec("pool", (0.2, 0.2), 0.1),
    FlightSpec("seabed", (0.2, 0.2), 0.3),
    FlightSpec("pool", (0.45, 0.45), 0.2),
    FlightSpec("seabed", (0.6, 0.2), 0.2),
    FlightSpec("seabed", (0.25, 0.25), 0.2, turning=True, skew_ms=10.0),
    FlightSpec("seabed", (0.45, 0.45), 0.2, water="murky"),
    FlightSpec("pool", (1.0, 1.0), 0.2, water="murky"),
    FlightSpec("pool", (1.0, 1.0), 0.3),
    FlightSpec("seabed", (1.5, 1.5), 0.3),
    FlightSpec("pool", (2.0, 2.0), 0.3),
    FlightSpec("seabed", (2.0, 2.0), 0.1, turning=True),
)
CLOSE = tuple(c for c in CELLS if max(c.altitude_m) <= 0.25)  # where the ablation is flown


def cell(name: str) -> FlightSpec:
    for spec in CELLS:
        if spec.name == name:
            return spec
    raise RovlibError(f"no cell {name!r}; cells: {'; '.join(c.name for c in CELLS)}")


class Flight(NamedTuple):
    """A rendered cell: frame times, image pairs, the true twist of each interval (the left
    camera's, in its own axes at the interval's start), the true distance at each frame, the rig."""

    spec: FlightSpec
    times: np.ndarray
    images: list
    truth: np.ndarray  # intervals x 6
    distances: np.ndarray
    calibration: object


def trajectory(spec: FlightSpec, seed: int, frames: int = FRAMES,
               rate_hz: float = config.FRAME_RATE_HZ):
    """(times, left poses, right poses) of a flight (module docstring); a pose is (R, p) with R
    turning the camera's axes into NED and p its centre. The right camera's pose is the left's
    ``skew_ms`` later through the calibration's extrinsics (``PhotoRig.right_pose``)."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(0.0, 30.0)
    phase = rng.uniform(0.0, 2 * np.pi, 8)
    duration = (frames - 1) / rate_hz
    fine = np.arange(0.0, duration + 0.1, 1e-3)
    heading0 = rng.uniform(0.0, 2 * np.pi)
    origin = rng.uniform(0.0, 3.0, 2)
    a, b = spec.altitude_m

    def attitude(t):
        s = t + start
        if spec.turning:
            psi = heading0 + TURN_PEAK_RATE * TURN_PERIOD_S / (2 * np.pi) * \
                np.sin(2 * np.pi * s / TURN_PERIOD_S)
        else:
            psi = heading0 + math.radians(3.0) * np.sin(2 * np.pi * s / 17.0 + phase[0])
        return (math.radians(2.0) * np.sin(2 * np.pi * s / 4.3 + phase[1]),
                math.radians(2.0) * np.sin(2 * np.pi * s / 5.1 + phase[2]), psi)

    def altitude(t):
        ramp = 0.5 * (1 - np.cos(np.pi * np.clip(t / duration, 0, 1)))
        mean = a + (b - a) * ramp
        return mean * (1 + 0.03 * np.sin(2 * np.pi * (t + start) / 6.0 + phase[3]))

    _, _, psi = attitude(fine)
    u = spec.speed * (1 + 0.1 * np.sin(2 * np.pi * (fine + start) / 9.0 + phase[4]))
    v = 0.02 * np.sin(2 * np.pi * (fine + start) / 7.0 + phase[5])
    north_rate, east_rate = u * np.cos(psi) - v * np.sin(psi), u * np.sin(psi) + v * np.cos(psi)
    step = np.diff(fine)
    north = origin[0] + np.concatenate([[0], np.cumsum(0.5 * (north_rate[1:] + north_rate[:-1])
                                                      * step)])
    east = origin[1] + np.concatenate([[0], np.cumsum(0.5 * (east_rate[1:] + east_rate[:-1])
                                                     * step)])
    mount = mount_rotation(0.0)

    def left(t):
        R_wb = kinematics.rotation_matrix(*attitude(t))
        p = np.array([np.interp(t, fine, north), np.interp(t, fine, east),
                      DEPTH_M - altitude(t)]) + R_wb @ LEVER_M
        return R_wb @ mount, p

    times = np.arange(frames) / rate_hz
    return times, [left(t) for t in times], [left(t + spec.skew_ms * 1e-3) for t in times]


def render(spec: FlightSpec, split: str, frames: int = FRAMES, seed: int | None = None) -> Flight:
    """The cell's frames in ``split`` (its photographs; seed ``SEEDS[split]`` + the cell's index
    unless given), rendered by ``photo_floor.PhotoRig`` with the simulator's rig calibration."""
    if split not in SEEDS:
        raise RovlibError(f"unknown split {split!r}; splits: {', '.join(SEEDS)}")
    if int(frames) < 2:
        raise RovlibError(f"frames must be at least 2 (one interval), got {frames!r}")
    seed = SEEDS[split] + CELLS.index(spec) if seed is None else int(seed)
    calibration = simulated_calibration()
    rig = photo_floor.PhotoRig(calibration, photo_floor.mosaic(split, spec.family, seed % 4),
                               photo_floor.WATERS[spec.water], DEPTH_M, seed)
    times, lefts, lefts_late = trajectory(spec, seed, int(frames))
    images = [rig.render(pose, rig.right_pose(*late)) for pose, late in zip(lefts, lefts_late)]
    truth = np.array([kinematics.interval_twist(*first, *second, t2 - t1) for first, second, t1, t2
                      in zip(lefts, lefts[1:], times, times[1:])])
    distances = np.array([(DEPTH_M - p[2]) / R[2, 2] for R, p in lefts])
    return Flight(spec, times, images, truth, distances, calibration)


def metrics(estimates, flight: Flight, cpu_ms) -> dict:
    """One method's numbers on a flight (module docstring); NaN where nothing was valid."""
    later = estimates[1:len(flight.truth) + 1]
    n = len(later)
    speed = flight.spec.speed
    valid = np.array([e.valid for e in later])
    found = np.array([e.twist for e in later])
    true = flight.truth
    translation = np.linalg.norm(found[:, :3] - true[:, :3], axis=1)
    surge = np.abs(found[:, 1] - true[:, 1]) * 1e3
    yaw = np.abs(found[:, 5] - true[:, 5])
    has_d = np.array([e.distance_valid for e in later])
    d_true = flight.distances[1:n + 1]
    d_err = np.abs(np.array([e.distance_m for e in later]) - d_true) / d_true
    wrong_t = valid & (translation > max(WRONG_SPEED_M_S, WRONG_SPEED_SHARE * speed))
    wrong_r = valid & (yaw > WRONG_YAW_RAD_S)
    wrong_d = has_d & (d_err > WRONG_DISTANCE)
    wrong = wrong_t | wrong_r | wrong_d
    k = int(valid.sum())

    def pct(values, q):
        return float(np.percentile(values, q)) if len(values) else float("nan")

    def share(count, of):
        low, high = stats.wilson(count, of)
        return [100 * count / of if of else float("nan"), 100 * low, 100 * high]

    reasons = {}
    for e in later:
        if not e.valid:
            key = e.reason.split(":")[0].split("(")[0].strip()
            reasons[key] = reasons.get(key, 0) + 1
    return {"intervals": n, "valid": share(k, n),
            "surge_med": [pct(surge[valid], 50), *stats.median_ci(surge[valid], 50)],
            "surge_p90": [pct(surge[valid], 90), *stats.median_ci(surge[valid], 90)],
            "surge_med_pct_speed": pct(surge[valid], 50) / (10 * speed),
            "yaw_med": pct(yaw[valid] * 1e3, 50),
            "distance_valid": share(int(has_d.sum()), n),
            "dist_med_pct": pct(d_err[has_d] * 100, 50),
            "dist_p90_pct": pct(d_err[has_d] * 100, 90),
            "wrong": share(int(wrong.sum()), n),
            "wrong_of_valid": share(int((wrong & valid).sum()), k),
            "wrong_kinds": {"translation": int(wrong_t.sum()), "yaw rate": int(wrong_r.sum()),
                            "distance": int(wrong_d.sum())},
            "invalid_reasons": reasons,
            "cpu_ms": float(np.median(cpu_ms[1:])) if len(cpu_ms) > 1 else float("nan")}


def gyro_rates(flight: Flight, seed: int) -> np.ndarray:
    """The left camera's rates (intervals x 3, rad/s, its own axes) as a low-cost MEMS gyro gives
    them over each interval: the true mean rate, a turn-on bias drawn once per flight (``GYRO_BIAS``
    per axis) and white noise of density ``GYRO_NOISE_DENSITY`` averaged over the interval (the
    gyro assumed by ``rovlib.sim.sensors.InertialUnit``, and by ``pipeline.GYRO_STD_RAD_S``)."""
    rng = np.random.default_rng([seed, 7])
    dt = np.diff(flight.times)[:, None]
    bias = rng.normal(0.0, GYRO_BIAS, 3)
    return flight.truth[:, 3:] + bias + rng.normal(0.0, 1.0, flight.truth[:, 3:].shape) * \
        GYRO_NOISE_DENSITY / np.sqrt(dt)


def methods(calibration, ablation: bool = False, peer_runs: int = 0) -> dict:
    """{name: a fresh estimator} for a flight: ``fast``, ``fast-gyro`` (given ``gyro_rates``),
    ``paper``, the ablation, the peer runs."""
    chosen = {"fast": pipeline.FAST, "fast-gyro": pipeline.FAST_GYRO, "paper": pipeline.PAPER,
              **(ABLATION if ablation else {})}
    out = {name: pipeline.VisionPipeline(calibration, settings) for name, settings in
           chosen.items()}
    if peer_runs:
        from rovlib.sim.vocabulary_frames import training_images
        folder = envelope.TOP / "build" / "peers"
        vocabulary = orbslam3.vocabulary(training_images(folder), folder)
        for run in range(peer_runs):
            out[f"{PEER} #{run + 1}"] = orbslam3.OrbSlam3Stereo(calibration, vocabulary)
    return out


def replay(flight: Flight, estimators: dict, seed: int = 0) -> dict:
    """{method: metrics} of ``flight``, every method fed each frame in turn, the order rotating
    from frame to frame (the machine's load hits them alike), those that take a gyro fed
    ``gyro_rates(flight, seed)``; peers are closed at the end."""
    names = list(estimators)
    found = {name: [] for name in names}
    cpu = {name: [] for name in names}
    gyro = gyro_rates(flight, seed)
    inertial = {name for name, e in estimators.items()
                if getattr(getattr(e, "settings", None), "gyro_std", 0) > 0}
    try:
        for k, pair in enumerate(flight.images):
            for name in names[k % len(names):] + names[:k % len(names)]:
                start = time.process_time()
                if name in inertial:
                    rates = gyro[k - 1] if k else None
                    found[name].append(estimators[name].process(*pair, gyro=rates))
                else:
                    found[name].append(estimators[name].process(*pair))
                spent = (time.process_time() - start) * 1e3
                if isinstance(estimators[name], orbslam3.OrbSlam3Stereo):
                    spent += estimators[name].frames[-1].cpu_ms
                cpu[name].append(spent)
    finally:
        for estimator in estimators.values():
            if hasattr(estimator, "close"):
                estimator.close()
    result = {name: metrics(found[name], flight, cpu[name]) for name in names}
    runs = [result[name] for name in names if name.startswith(PEER)]
    if runs:
        result[PEER] = spread(runs)
    return result


def spread(runs: list[dict]) -> dict:
    """The peer's runs as one column: each number's median over the runs, and its range."""
    keys = ("valid", "surge_med", "surge_p90", "wrong", "wrong_of_valid", "distance_valid")
    out = {"runs": len(runs)}
    for key in keys:
        values = [r[key][0] for r in runs]
        out[key] = [float(np.median(values)), float(np.min(values)), float(np.max(values))]
    for key in ("yaw_med", "dist_med_pct", "dist_p90_pct", "cpu_ms", "surge_med_pct_speed"):
        out[key] = float(np.median([r[key] for r in runs]))
    return out


def run(split: str, specs=CELLS, frames: int = FRAMES, ablation: bool = False,
        peer_runs: int = 0, progress=None) -> dict:
    """{cell name: {method: metrics}} of ``split``, each cell rendered, replayed and dropped."""
    result = {}
    for spec in specs:
        flight = render(spec, split, frames)
        estimators = methods(flight.calibration, ablation and spec in CLOSE, peer_runs)
        result[spec.name] = replay(flight, estimators, SEEDS[split] + CELLS.index(spec))
        del flight
        if progress:
            progress(spec.name, result[spec.name])
    return result


def done_when(result: dict, method: str = "fast") -> list[str]:
    """The cells where ``method`` misses the bounds it is held to
    (docs/design.md § Out of sample): valid >= 98 %, valid but wrong <= 1 %, surge error median <= 3 mm/s and p90 <= 8 mm/s
    up to 0.6 m, <= 2 % and 5 % of the speed beyond. One line per miss."""
    misses = []
    for name, by_method in result.items():
        m = by_method[method]
        spec = cell(name)
        near = max(spec.altitude_m) <= 0.6
        med_bound, p90_bound = (3.0, 8.0) if near else (20 * spec.speed, 50 * spec.speed)
        for what, value, bound, ok in (
                ("valid %", m["valid"][0], 98, m["valid"][0] >= 98),
                ("wrong %", m["wrong"][0], 1, m["wrong"][0] <= 1),
                ("surge median mm/s", m["surge_med"][0], med_bound, m["surge_med"][0] <= med_bound),
                ("surge p90 mm/s", m["surge_p90"][0], p90_bound, m["surge_p90"][0] <= p90_bound)):
            if not ok:
                misses.append(f"{name}: {what} {value:.3g} (bound {bound:g})")
    return misses


def against_peer(result: dict, method: str = "fast") -> list[tuple[str, str]]:
    """(cell, verdict with the numbers) where the peer tracks (its median run over
    ``envelope.TRACKS`` % valid):
    ``method``'s surge median against the peer's runs. "better" when the whole 95 % interval of
    ``method``'s median lies below the best of the peer's run medians, "worse" when it lies above
    the worst, else "not shown to differ" (the runs' spread is the peer's own uncertainty)."""
    verdicts = []
    for name, by_method in result.items():
        peer, mine = by_method.get(PEER), by_method.get(method)
        if peer is None or mine is None or not peer["valid"][0] > envelope.TRACKS:
            continue
        runs = [m["surge_med"][0] for k, m in by_method.items() if k.startswith(PEER + " #")
                and m["valid"][0] > envelope.TRACKS]
        value, low, high = mine["surge_med"]
        verdict = "better" if runs and high < min(runs) else \
            "worse" if runs and low > max(runs) else "not shown to differ"
        verdicts.append((name, f"{verdict} ({method} {value:.2f} [{low:.2f}, {high:.2f}] mm/s, "
                               f"ORB-SLAM3 runs {', '.join(f'{r:.2f}' for r in runs)})"))
    return verdicts


INTRO = ("Twelve cells of 300 intervals each (5 Hz), flown over mosaics of real photographs by "
         "`rovlib.sim.photo_floor`, a renderer that shares no code with the simulator `fast` was "
         "developed on, along trajectories drawn from each cell's seed (surge swell, sway, a 2° "
         "roll and pitch wobble, an altitude swell, a wandering or sweeping heading), every method "
         "fed the same frames in rotating order (`python -m rovlib.studies.outofsample`). `fast` is "
         "vision alone; `fast-gyro` is `fast` with a prior on its rotation from a low-cost MEMS "
         "gyro (0.2 °/s turn-on bias, 0.03 °/s/√Hz, drawn per flight) whose bias it learns "
         "against vision, its new points where both cameras see the bottom and a row search "
         "where LK finds no stereo match (docs/design.md § Out of sample); `paper` is the paper's "
         "configuration as described, beside it at 0.2–0.25 m each single departure from that "
         "literal reading (the mean Jacobian, a 0.15–1.2 m disparity bound); ORB-SLAM3 stereo is "
         "flown three times on the same frames. Valid but wrong: a valid translation off by more "
         "than max(20 mm/s, 10 % of the speed), a yaw rate by more than 20 mrad/s, or a valid "
         "distance by more than 2 %.")


def page(test: dict, development: dict | None = None, note: str = "",
         code: str | None = None) -> str:
    """The study as Markdown (``results/outofsample.md``): the test split, the bounds, ``fast``
    against ORB-SLAM3, the paper's ablation, and the development split beside it; it names the
    code version ``code`` that flew the test split (by default this code's: ``stamps.markdown``)."""
    parts = [f"# Out of sample: `fast`, `fast-gyro`, `paper` and ORB-SLAM3 stereo on flights "
             f"nobody tuned on\n\n{INTRO}\n\n"
             f"Splits, scoring and how often the test split was looked at: "
             f"docs/design.md § Out of sample.\n\nEvery share with its Wilson 95 % interval, every "
             f"median and 90th percentile with its bootstrap interval, [low, high]. "
             f"{stamps.markdown(code)} {note}".rstrip()]
    for split, result in (("test", test), ("development", development)):
        if not result:
            continue
        lines = [f"## The {split} split\n", "At a glance:\n", summary(result), "",
                 "Every cell and method:\n", table(result), ""]
        for method in ("fast", "fast-gyro"):
            if all(method in r for r in result.values()):
                misses = done_when(result, method)
                lines.append(f"**`{method}` against its bounds** (valid ≥ 98 %, wrong ≤ 1 %, surge "
                             f"median ≤ 3 and p90 ≤ 8 mm/s to 0.6 m, ≤ 2 % and 5 % of the speed "
                             f"beyond): " + ("every cell within them." if not misses else
                                             f"{len(misses)} misses: " + "; ".join(misses) + "."))
                lines.append("")
        for method in ("fast", "fast-gyro"):
            verdicts = against_peer(result, method)
            if verdicts:
                lines.append(f"**`{method}` against ORB-SLAM3 stereo** (surge median, where the "
                             f"peer tracks; better or worse only beyond the spread of its runs): "
                             + "; ".join(f"{c}: {v}" for c, v in verdicts) + ".")
                lines.append("")
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def _fmt(values, digits=1):
    value, low, high = values
    if not np.isfinite(value):
        return "–"
    return f"{value:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def table(result: dict) -> str:
    """Markdown: every cell and method, each share and median with its 95 % interval."""
    lines = ["| cell | method | valid % | surge med mm/s | surge p90 mm/s | yaw med mrad/s | "
             "dist med % | valid but wrong % (of all) | of valid % | CPU ms |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, by_method in result.items():
        for method, m in by_method.items():
            if method.startswith(PEER + " #"):
                continue
            if "runs" in m:  # the peer: median of its runs [their range]
                label = f"{PEER} ({m['runs']} runs: median [range])"
            else:
                label = method
            lines.append(f"| {name} | {label} | {_fmt(m['valid'], 0)} | "
                         f"{_fmt(m['surge_med'], 2)} | {_fmt(m['surge_p90'], 2)} | "
                         f"{m['yaw_med']:.2f} | {m['dist_med_pct']:.2f} | "
                         f"{_fmt(m['wrong'], 1)} | {_fmt(m['wrong_of_valid'], 1)} | "
                         f"{m['cpu_ms']:.1f} |")
    return "\n".join(lines)


def summary(result: dict, methods=("fast", "fast-gyro", "paper", PEER)) -> str:
    """Markdown: one row per cell, per method its valid share (with the Wilson lower bound; for
    the peer, the least of its runs), surge error median and valid-but-wrong share (the peer's:
    the median of its runs): the study at a glance."""
    shown = [m for m in methods if any(m in r for r in result.values())]
    low = {m: "least run" if m == PEER else "Wilson low" for m in shown}
    lines = ["| cell | " + " | ".join(f"{m} valid % ({low[m]}) · surge med mm/s · wrong %"
                                     for m in shown) + " |", "|---|" + "---|" * len(shown)]
    for name, by_method in result.items():
        cells = []
        for m in shown:
            r = by_method.get(m)
            cells.append("–" if r is None else f"{r['valid'][0]:.0f} ({r['valid'][1]:.0f}) · "
                         f"{r['surge_med'][0]:.2f} · {r['wrong'][0]:.1f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def published(split: str) -> dict:
    """The study of ``split`` as committed (``results/outofsample_SPLIT.json``, written by
    ``--json``), for notebook 08."""
    path = envelope.TOP / "results" / f"outofsample_{split}.json"
    try:
        return stamps.unstamp(json.loads(path.read_text()))
    except (OSError, ValueError) as error:
        raise RovlibError(f"{path}: no published out-of-sample study ({error})") from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rovlib.studies.outofsample",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="development", choices=tuple(SEEDS))
    parser.add_argument("--cells", help="cell names joined by ';' (default: every cell)")
    parser.add_argument("--frames", type=int, default=FRAMES)
    parser.add_argument("--peer-runs", type=int, default=3, help="ORB-SLAM3 runs per cell")
    parser.add_argument("--no-peer", action="store_true", help="leave ORB-SLAM3 out")
    parser.add_argument("--ablation", action="store_true", help="the paper's departures, close")
    parser.add_argument("--json", help="write the results here")
    parser.add_argument("--markdown", help="write the study's page here (``page``)")
    parser.add_argument("--development", help="a development split's --json, shown beside")
    parser.add_argument("--note", default="", help="the page's line on when and with which code")
    args = parser.parse_args(argv)
    code = stamps.version()  # the code that flies, before the flights (hours at full size)
    try:
        development = None
        if args.development:  # read before hours of flights, not after
            try:
                development = stamps.unstamp(json.loads(Path(args.development).read_text()))
            except (OSError, ValueError) as error:
                raise RovlibError(f"--development {args.development}: not a study's JSON "
                                  f"({error})") from None
        specs = [cell(n.strip()) for n in args.cells.split(";")] if args.cells else CELLS
        peer_runs = 0 if args.no_peer else args.peer_runs
        if peer_runs:
            ok, why = envelope.peer_available()
            if not ok:
                print(f"ORB-SLAM3 stereo left out: {why}")
                peer_runs = 0
        result = run(args.split, specs, args.frames, args.ablation, peer_runs,
                     progress=lambda name, r: print(f"{name}: " + "; ".join(
                         f"{m} {v['valid'][0]:.0f}% {v['surge_med'][0]:.2f}/"
                         f"{v['surge_p90'][0]:.2f} mm/s wrong {v['wrong'][0]:.1f}%"
                         for m, v in r.items() if not m.startswith(PEER + " #")), flush=True))
    except RovlibError as error:
        parser.exit(2, f"rovlib.studies.outofsample: {error}\n")
    print(table(result))
    for method in ("fast", "fast-gyro"):
        misses = done_when(result, method)
        print(f"{method} within every bound" if not misses else
              f"{method} misses:\n" + "\n".join(misses))
    if args.json:
        envelope._write(args.json, json.dumps(stamps.stamp(result, code), indent=1) + "\n")
    if args.markdown:
        envelope._write(args.markdown, page(result, development, args.note, code))
    return 0


if __name__ == "__main__":
    sys.exit(main())
