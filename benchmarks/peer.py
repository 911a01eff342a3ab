"""rovlib's vision pipeline against the real ORB-SLAM3 (stereo) on the same rendered frames.

    python benchmarks/peer.py [--frames N] [--scenario NAME] [--start S] [--json out.json]

The speed and accuracy reference: rovlib ``fast`` (KLT tracking), ``paper`` (ORB every
frame, whole-row search) and ORB-SLAM3 stereo (the external peer, ``rovlib.methods.orbslam3``; needs
``make peers``) run on the same 768 x 576 pairs, rendered before any timing. They are interleaved:
each frame goes to each method in turn, the order rotating from frame to frame, so load on the
shared machine hits them alike. Reported per method: the share of frames with a valid velocity and
with a valid distance; the median and 90th percentile of the absolute error of each twist
component (u, v, w in mm/s, p, q, r in mrad/s) and of the distance (mm) against the ground truth on
the same frames; the wall time per frame (median, p99), and the CPU time per frame (median):
for rovlib the process's CPU time over the call (all its threads), for ORB-SLAM3 the peer's CPU time
since the previous frame (all of ORB-SLAM3's threads, local mapping included) plus the client's
(rectification, the pipe). ORB-SLAM3's start-up (vocabulary loading) is excluded and reported apart.
ORB-SLAM3 runs with loop closing off (the simulated seabed repeats).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from rovlib.core import timing
from rovlib.studies import stamps
from rovlib.methods import orbslam3
from rovlib.vision import pipeline
from rovlib.control import missions
from rovlib.sim import recording
from rovlib.sim.vocabulary_frames import training_images

import benchmark_cli as cli

TOP = Path(__file__).resolve().parents[1]
SCENARIOS = {"survey": (0.15, 0.0), "variable-heading": (0.2, 28.0),
             "variable-distance": (0.2, 28.0)}  # speed (m/s), default start (s)
COMPONENTS = ("u", "v", "w", "p", "q", "r")


class _Timed:
    """A rovlib pipeline with the process CPU time of each call."""

    def __init__(self, method):
        self.method = method
        self.cpu_ms = []

    def process(self, left, right):
        start = time.process_time()
        estimate = self.method.process(left, right)
        self.cpu_ms.append((time.process_time() - start) * 1e3)
        return estimate


class _TimedPeer(_Timed):
    """ORB-SLAM3: the peer's CPU per frame plus the client's."""

    def process(self, left, right):
        start = time.process_time()
        estimate = self.method.process(left, right)
        client = (time.process_time() - start) * 1e3
        self.cpu_ms.append(client + self.method.frames[-1].cpu_ms)
        return estimate


def run(frames: int = 60, scenario: str = "survey", start_s: float | None = None) -> dict:
    speed, default_start = SCENARIOS[scenario]
    start_s = default_start if start_s is None else start_s
    camera = recording.build_camera()
    flight = recording.fly_window(missions.scenario(scenario, speed), start_s, frames,
                                  camera=camera)
    truth = recording.truth_rows(flight)
    folder = TOP / "build" / "peers"
    vocabulary = orbslam3.vocabulary(training_images(folder), folder)
    peer = orbslam3.OrbSlam3Stereo(camera.calibration, vocabulary)
    try:
        methods = {"rovlib fast": _Timed(pipeline.VisionPipeline(camera.calibration, pipeline.FAST)),
                   "rovlib paper": _Timed(pipeline.VisionPipeline(camera.calibration,
                                                                  pipeline.PAPER)),
                   "orbslam3 stereo": _TimedPeer(peer)}
        estimates = {name: [] for name in methods}
        names = list(methods)
        for k, frame in enumerate(flight):
            for name in names[k % len(names):] + names[:k % len(names)]:
                estimates[name].append(methods[name].process(*frame.images))
        lost = peer.lost_frames()
        failure = peer.failure
    finally:
        peer.close()
    result = {}
    for name, found in estimates.items():
        valid = [(e, t) for e, t in zip(found[1:], truth) if e.valid]
        errors = {c: [abs(e.twist[i] - t[c]) for e, t in valid] for i, c in enumerate(COMPONENTS)}
        errors["distance"] = [abs(e.distance_m - t["distance_m"]) for e, t in zip(found, truth)
                              if e.distance_valid]
        result[name] = {
            "valid_share": len(valid) / len(truth),
            "distance_valid_share": len(errors["distance"]) / len(truth),
            **_percentiles(errors),
            "wall_ms": timing.summary_ms([e.timings_ms["total"] for e in found[1:]]),
            "cpu_ms_median": float(np.nanmedian(methods[name].cpu_ms[1:])),
            "frames": len(flight), "scenario": scenario, "start_s": start_s}
    result["orbslam3 stereo"].update({"load_s": peer.load_s, "lost_frames": lost,
                                      "failure": failure, "vocabulary": vocabulary.name})
    return result


def _percentiles(errors: dict) -> dict:
    """{"error_median": {name: median}, "error_p90": {name: p90}}; None for an empty list."""
    return {key: {name: float(np.percentile(values, q)) if values else None
                  for name, values in errors.items()}
            for key, q in (("error_median", 50), ("error_p90", 90))}


def main(argv: list[str] | None = None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--frames", type=cli.count, default=60, help="stereo pairs (default 60)")
    parser.add_argument("--scenario", default="survey", choices=sorted(SCENARIOS))
    parser.add_argument("--start", type=float, help="seconds into the flight to start rendering "
                        "(default: 0 for survey, 28 for the others)")
    parser.add_argument("--json", type=cli.output_file, help="also write the results here")
    args = parser.parse_args(argv)
    cli.check_window(parser, missions.scenario(args.scenario, SCENARIOS[args.scenario][0]),
                     args.start, args.frames)
    python, why = orbslam3.peer_python()
    if python is None:
        parser.exit(1, f"benchmarks/peer.py: {why}\n")
    code = stamps.version()  # the code that measures, before the frames are rendered
    result = run(args.frames, args.scenario, args.start)
    first = next(iter(result.values()))
    print(f"{first['frames']} frames of {first['scenario']} from {first['start_s']:g} s; errors "
          f"against the truth, median/p90 (u v w mm/s, p q r mrad/s, d mm)")
    width = max(len(n) for n in result)
    print(f"{'method':{width}s}  valid v/d  " + "  ".join(f"{c:>11s}" for c in (*COMPONENTS, "d"))
          + "   wall ms med/p99   CPU ms")
    for name, r in result.items():
        cells = []
        for c in (*COMPONENTS, "distance"):
            m, p = r["error_median"][c], r["error_p90"][c]
            digits = 2 if c == "distance" else 1
            cells.append("-".rjust(11) if m is None else
                         f"{m * 1e3:.{digits}f}/{p * 1e3:.{digits}f}".rjust(11))
        print(f"{name:{width}s}  {r['valid_share']:4.0%}/{r['distance_valid_share']:4.0%}  "
              + "  ".join(cells) + f"   {r['wall_ms']['median']:7.1f}/{r['wall_ms']['p99']:6.1f}"
              f"   {r['cpu_ms_median']:6.1f}")
    peer = result["orbslam3 stereo"]
    print(f"ORB-SLAM3: vocabulary {peer['vocabulary']} loaded in {peer['load_s']:.1f} s, "
          f"{peer['lost_frames']} frames not tracked" +
          (f", peer failed: {peer['failure']}" if peer["failure"] else ""))
    # "code" at the top, beside the methods: what make check-results reads (rovlib.studies.stamps)
    cli.write_json(stamps.stamp(result, code), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
