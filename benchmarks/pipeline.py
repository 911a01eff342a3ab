"""Time the vision pipeline per stage on rendered 768 x 576 stereo pairs, per configuration.

    python benchmarks/pipeline.py [--frames N] [--scenario NAME] [--start S] [--configs A,B]
                                  [--json out.json]

The frames come from the simulator flying a scenario (default ``survey`` at 0.15 m/s, 0.40-0.50 m,
from its start; ``variable-heading`` at 0.2 m/s from 28 s covers the first 90 deg heading step,
yaw rates up to ~50 deg/s); only the frames timed are rendered, all before any timing.
Configurations run side by side: for each frame, each configuration processes it in turn (each with
its own previous frame), so load on the shared machine hits them alike. ``fast`` is rovlib's best
(the KLT tracking front end, ``pipeline.TRACKING``), ``descriptor`` the ORB-per-frame front end
with a narrowed row search (``pipeline.DESCRIPTOR``, the former FAST), ``paper`` the paper's.
Reported per stage: median and 95th percentile in ms (and the 99th in the JSON and the second
table), the share of frames with a valid velocity, and the errors against the ground truth on the
same frames: |v| of the camera's v (the surge, untilted rig) and |d| of the distance, median and
90th percentile.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from rovlib.vision import pipeline
from rovlib.control import missions
from rovlib.sim import recording
from rovlib.core.timing import summary_ms

import benchmark_cli as cli

CONFIGS = {
    "fast ccoeff": pipeline.FAST,
    "fast ccorr": dataclasses.replace(pipeline.FAST, match_method="ccorr"),
    "fast sqdiff": dataclasses.replace(pipeline.FAST, match_method="sqdiff"),
    "descriptor ccoeff": pipeline.DESCRIPTOR,
    "paper ccoeff": pipeline.PAPER,
    "paper ccorr": dataclasses.replace(pipeline.PAPER, match_method="ccorr"),
    "paper sqdiff": dataclasses.replace(pipeline.PAPER, match_method="sqdiff"),
}
SCENARIOS = {"survey": (0.15, 0.0), "variable-heading": (0.2, 28.0),
             "variable-distance": (0.2, 28.0)}  # speed (m/s), default start (s)


def run(frames: int = 60, scenario: str = "survey", start_s: float | None = None,
        configs=None) -> dict:
    speed, default_start = SCENARIOS[scenario]
    start_s = default_start if start_s is None else start_s
    configs = CONFIGS if configs is None else {name: CONFIGS[name] for name in configs}
    camera = recording.build_camera()
    flight = recording.fly_window(missions.scenario(scenario, speed), start_s, frames,
                                  camera=camera)
    truth = recording.truth_rows(flight)
    pipelines = {name: pipeline.VisionPipeline(camera.calibration, c) for name, c in configs.items()}
    estimates = {name: [] for name in configs}
    for frame in flight:
        for name, p in pipelines.items():
            estimates[name].append(p.process(*frame.images))
    result = {}
    for name, found in estimates.items():
        stages = {stage: summary_ms([e.timings_ms[stage] for e in found[1:]])
                  for stage in (*pipeline.STAGES, "total")}
        pairs = [(e, t) for e, t in zip(found[1:], truth) if e.valid]
        error_v = [abs(e.twist[1] - t["v"]) for e, t in pairs]
        error_d = [abs(e.distance_m - t["distance_m"]) for e, t in zip(found, truth)
                   if e.distance_valid]
        result[name] = {"stages_ms": stages, "valid_share": len(pairs) / len(truth),
                        "distance_valid_share": len(error_d) / len(truth),
                        "surge_error_median_m_s": _stat(error_v, 50),
                        "surge_error_p90_m_s": _stat(error_v, 90),
                        "distance_error_median_m": _stat(error_d, 50),
                        "distance_error_p90_m": _stat(error_d, 90),
                        "frames": len(flight), "scenario": scenario, "start_s": start_s}
    return result


def _stat(errors, percentile):
    return float(np.percentile(errors, percentile)) if errors else None


def main(argv: list[str] | None = None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--frames", type=cli.count, default=60, help="stereo pairs (default 60)")
    parser.add_argument("--scenario", default="survey", choices=sorted(SCENARIOS),
                        help="flight to render (default survey)")
    parser.add_argument("--start", type=float, help="seconds into the flight to start rendering "
                        "(default: 0 for survey, 28 for the others, just before a step)")
    parser.add_argument("--configs", help=f"comma-separated subset of: {', '.join(CONFIGS)}")
    parser.add_argument("--json", type=cli.output_file, help="also write the results here")
    args = parser.parse_args(argv)
    cli.check_window(parser, missions.scenario(args.scenario, SCENARIOS[args.scenario][0]),
                     args.start, args.frames)
    names = None if not args.configs else [n.strip() for n in args.configs.split(",")]
    unknown = [n for n in names or () if n not in CONFIGS]
    if unknown:
        parser.error(f"unknown configuration(s) {', '.join(unknown)}; known: {', '.join(CONFIGS)}")
    result = run(args.frames, args.scenario, args.start, names)
    stages = (*pipeline.STAGES, "total")
    width = max(14, *(len(n) for n in result))
    print(f"{'configuration':{width}s} " + " ".join(f"{s:>13s}" for s in stages) +
          "   valid  |v err| mm/s  |d err| mm")
    for name, r in result.items():
        cells = " ".join(f"{r['stages_ms'][s]['median']:5.1f}/{r['stages_ms'][s]['p95']:5.1f}"
                         .rjust(13) for s in stages)
        v, d = r["surge_error_median_m_s"], r["distance_error_median_m"]
        print(f"{name:{width}s} {cells}   {r['valid_share']:5.0%}  "
              f"{'-' if v is None else f'{v * 1e3:11.2f}'}  {'-' if d is None else f'{d * 1e3:9.2f}'}")
    print("(each stage: median/p95 ms per stereo pair)")
    print(f"{'p99 ms':{width}s} " + " ".join(f"{s:>13s}" for s in stages))
    for name, r in result.items():
        print(f"{name:{width}s} " + " ".join(f"{r['stages_ms'][s]['p99']:13.1f}" for s in stages))
    first = next(iter(result.values()))
    print(f"\n{first['frames']} frames of {first['scenario']} from {first['start_s']:g} s: "
          f"total ms median/p95/p99; errors against the truth, median/p90")
    print(f"{'configuration':{width}s}  {'total median/p95/p99':>22s}  {'valid v/d':>9s}  "
          f"{'|v| mm/s':>13s}  {'|d| mm':>11s}")

    def fmt(pair, scale, digits):
        return ("-" if pair[0] is None else
                f"{pair[0] * scale:.{digits}f}/{pair[1] * scale:.{digits}f}")

    for name, r in result.items():
        t = r["stages_ms"]["total"]
        v = (r["surge_error_median_m_s"], r["surge_error_p90_m_s"])
        d = (r["distance_error_median_m"], r["distance_error_p90_m"])
        print(f"{name:{width}s}  {t['median']:6.1f}/{t['p95']:6.1f}/{t['p99']:6.1f}  "
              f"{r['valid_share']:4.0%}/{r['distance_valid_share']:4.0%}  "
              f"{fmt(v, 1e3, 2):>13s}  {fmt(d, 1e3, 3):>11s}")
    cli.write_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
