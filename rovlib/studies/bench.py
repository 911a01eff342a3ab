"""``rovlib bench``: the whole loop's time per stage, ``paper`` and ``fast`` side by side.

The loop timed is ``rovlib.live.piloting.Pilot.step`` — vision + Kalman filters + the three fuzzy
controllers + mixing — on rendered 768×576 stereo pairs of a simulated flight. Rendering
happens before any timing. Two configurations run side by side in one run, each frame processed
by each configuration in turn (alternating which goes first), each with its own previous frame
and filters, so a burst of load from another process on this shared machine hits both alike:

* ``paper`` — what the paper describes: ORB re-detected in every frame, template matching along
  the whole row (``rovlib.vision.pipeline.PAPER``), and scikit-fuzzy evaluated live for every command;
* ``fast`` — rovlib's best (``rovlib.vision.pipeline.FAST``, the fuzzy lookup surface).

Reported per configuration: ``loop_ms`` and every stage (median, p95, p99, max in ms), the share
of valid estimates, and the errors of the raw (unfiltered) surge and distance measurements
against the simulator's ground truth on the same frames; and ``code``, the code version that
ran (``rovlib.studies.cache.code_version``: ``make check-results`` compares it with the code's
now). The paper's Table 6 measured 176 ms per loop for its stereo method on an i7-6700HQ laptop.
"""

from __future__ import annotations

import math
import platform

import numpy as np

from rovlib.core import config
from rovlib.live import loop_settings, piloting, sources
from rovlib.vision import motion, pipeline
from rovlib.core.errors import RovlibError
from rovlib.control import missions, vehicles
from rovlib.sim import recording
from rovlib.sim.vehicle import PARAMETER_SETS
from rovlib.studies import cache
from rovlib.core.timing import summary_ms

CONFIGS = {
    "paper": loop_settings.LoopSettings(pipeline=pipeline.PAPER, fuzzy="skfuzzy"),
    "fast": loop_settings.LoopSettings(pipeline=pipeline.FAST, fuzzy="lookup"),
}
PAPER_TABLE6_MS = 176.0
MIN_FRAMES = 5


def flight(frames: int, scenario: str = "survey", speed: float = 0.15, seed: int = 0):
    """``frames`` rendered frames of ``scenario`` at the loop's 5 Hz, with their camera."""
    camera = recording.build_camera(recording.Rig(), seed)
    s = missions.scenario(scenario, speed)
    duration = (frames - 1) * config.LOOP_PERIOD_S
    return camera, list(recording.fly(s, duration=duration, camera=camera, seed=seed))


def run(frames: int = 100, scenario: str = "survey", configs: dict | None = None,
        progress: bool = False) -> dict:
    """Time ``configs`` (default ``CONFIGS``) side by side on ``frames`` rendered frames."""
    if int(frames) < MIN_FRAMES:
        raise RovlibError(f"frames must be at least {MIN_FRAMES}, got {frames!r}")
    configs = configs or CONFIGS
    camera, flown = flight(int(frames), scenario)
    pilots = {name: piloting.Pilot(s, camera.calibration, PARAMETER_SETS[s.vehicle].thrusters)
              for name, s in configs.items()}
    decisions = {name: [] for name in configs}
    names = list(configs)
    iterator = enumerate(flown)
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(iterator, total=len(flown), desc="bench")
    for k, frame in iterator:
        left, right = frame.images
        stereo = sources.StereoFrame(index=k, t=frame.t, left=left, right=right,
                                     left_stamp=frame.t, right_stamp=frame.t)
        readings = vehicles.Readings(frame.t, heading_rad=float(frame.eta[5]),
                                 roll_rad=float(frame.eta[3]), pitch_rad=float(frame.eta[4]),
                                 depth_m=float(frame.eta[2]))
        for name in (names if k % 2 == 0 else names[::-1]):
            decisions[name].append(pilots[name].step(frame.t, stereo, readings, frame.setpoints))
    tilt = recording.Rig().tilt_rad
    true_surge = [float(motion.body_twist(recording.interval_twist(a, b), tilt)[0])
                  for a, b in zip(flown, flown[1:])]
    true_distance = [f.distance_m for f in flown]
    result = {"frames": len(flown), "scenario": scenario, "image_size": list(camera.image_size),
              "machine": f"{platform.processor() or platform.machine()}, "
                         f"{platform.python_implementation()} {platform.python_version()}",
              "paper_table6_ms": PAPER_TABLE6_MS, "code": cache.code_version()}
    for name, found in decisions.items():
        timed = found[1:]  # the first loop has no previous frame and pages code in
        stages = sorted({s for d in timed for s in d.timings_ms} - {"loop", "total"},
                        key=_stage_order)
        surge_errors = [abs(d.surge_raw - s) for d, s in zip(found[1:], true_surge)
                        if d.vision_valid]
        distance_errors = [abs(d.distance_raw - t) for d, t in zip(found, true_distance)
                           if d.distance_valid]
        result[name] = {
            "loop_ms": summary_ms([d.timings_ms["loop"] for d in timed]),
            "stages": {s.removeprefix("ms_"): summary_ms([d.timings_ms.get(s, 0.0) for d in timed])
                       for s in stages},
            "valid_fraction": float(np.mean([d.vision_valid for d in timed])),
            "surge_error_m_s": _errors(surge_errors),
            "distance_error_m": _errors(distance_errors),
        }
    if {"paper", "fast"} <= set(decisions):
        result["ratio_median"] = result["paper"]["loop_ms"]["median"] / \
            result["fast"]["loop_ms"]["median"]
        result["ratio_p99"] = result["paper"]["loop_ms"]["p99"] / result["fast"]["loop_ms"]["p99"]
    return result


def _stage_order(stage: str):
    name = stage.removeprefix("ms_")
    order = list(pipeline.STAGES) + ["vision", "filters", "control"]
    return (order.index(name) if name in order else len(pipeline.STAGES) - 0.5, name)


def _errors(values) -> dict:
    if not values:
        return {"median": math.nan, "p90": math.nan, "max": math.nan, "n": 0}
    v = np.asarray(values, float)
    return {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
            "max": float(v.max()), "n": int(v.size)}


def table(result: dict) -> str:
    """The result as a markdown table: loop and stages, median/p95/p99/max ms, and errors."""
    names = [n for n in result if isinstance(result[n], dict) and "loop_ms" in result[n]]
    rows = ["| stage | " + " | ".join(f"{n} median / p95 / p99 / max ms" for n in names) + " |",
            "|---|" + "---|" * len(names)]
    stages = []
    for n in names:
        stages += [s for s in result[n]["stages"] if s not in stages]
    for stage in stages + ["loop"]:
        cells = []
        for n in names:
            t = result[n]["loop_ms"] if stage == "loop" else result[n]["stages"].get(stage)
            cells.append("–" if t is None else
                         f"{t['median']:.2f} / {t['p95']:.2f} / {t['p99']:.2f} / {t['max']:.1f}")
        label = "**whole loop**" if stage == "loop" else stage
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    for key, label, scale, unit in (("surge_error_m_s", "surge error", 1e3, "mm/s"),
                                    ("distance_error_m", "distance error", 1e3, "mm")):
        cells = [f"median {result[n][key]['median'] * scale:.2f}, p90 "
                 f"{result[n][key]['p90'] * scale:.2f} {unit}" for n in names]
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    rows.append("| valid estimates | " + " | ".join(f"{result[n]['valid_fraction']:.0%}"
                                                  for n in names) + " |")
    return "\n".join(rows)


__all__ = ["CONFIGS", "PAPER_TABLE6_MS", "flight", "run", "table"]
