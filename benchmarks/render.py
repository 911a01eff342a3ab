"""Time ``rovlib.sim.camera.StereoCamera.render``: one 768x576 stereo pair, per pair and per stage.

    python benchmarks/render.py [--pairs N] [--json out.json] [--scene flat|relief|both|none]
                                [--conditions pool,relief,... | all | none] [--stages]

(From a checkout whose rovlib is not the installed one, run ``PYTHONPATH=. python benchmarks/...``.)
The vehicle flies a lawn-mower-like path at 0.2-0.6 m over the pool floor with the ``pool`` optics
(lamps, attenuation, backscatter, blur, noise, auto exposure): every pair is a new pose, so the
texture lookups are not cached from the previous frame. Target: median <= 30 ms per pair;
The relief scene too. Then the simulated conditions (``rovlib.sim.conditions``, the
rigs ``rovlib simulate --condition`` builds, over the 2 m pool floor; the timed ones with a body
twist of 0.2 m/s surge and 0.3 rad/s yaw). All rigs render their pose i in turn, the order rotating
from pose to pose, so a machine whose load changes during the run slows them alike and their
medians compare side by side (run one after the other, flat and relief differed by 1.3x or 1.8x
on this shared machine, depending on what else ran meanwhile).
Building the rig (ray tables) and the texture is done once, outside the timing. Wall-clock times
are the figure of merit; the process CPU time is printed too, as a check when other work shares the
machine (OpenCV runs remap and blur on all cores, so CPU time can exceed wall time).
"""

from __future__ import annotations

import math
import os
import platform
import sys
import time

import cv2
import numpy as np

from rovlib.sim.optics import POOL
from rovlib.sim.camera import Mount, StereoCamera, simulated_calibration
from rovlib.sim.scene import Box, Rock, Seabed

import benchmark_cli as cli

DEPTH = 3.0


def scenes() -> dict[str, Seabed]:
    return {
        "flat": Seabed(depth=DEPTH),
        "relief": Seabed(depth=DEPTH, relief_amplitude=0.03, relief_wavelength=0.8,
                         obstacles=(Rock(0.6, 0.0, 0.12, 0.08), Rock(1.5, 0.2, 0.08, 0.05),
                                    Box(2.4, -0.1, 0.3, 0.2, 0.08)), seed=1),
    }


def path(count: int, rng: np.random.Generator, depth: float = DEPTH) -> list[np.ndarray]:
    """Poses along 3 m of track, distance 0.2-0.6 m, small roll and pitch, slow yaw."""
    poses = []
    for i in range(count):
        s = i / max(count - 1, 1)
        distance = 0.4 + 0.2 * math.sin(2 * math.pi * 1.5 * s)
        poses.append(np.array([3.0 * s, 0.3 * math.sin(2 * math.pi * s), depth - distance,
                               rng.normal(0, 0.02), rng.normal(0, 0.02),
                               0.3 * math.sin(2 * math.pi * 0.5 * s)]))
    return poses


TWIST = np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.3])  # body twist for exposure and trigger skew
RENDERING_CONDITIONS = ("pool", "relief", "turbid", "lamps", "blur-5ms", "blur-20ms", "skew-10ms",
                        "sand", "tiles")  # the calibration ones render exactly as pool does


def rigs_for(scene_names, condition_names, pairs: int) -> dict:
    """name -> (rig, poses): the scenes over the 3 m deep floor, the conditions' rigs
    (``rovlib simulate --condition``) over the 2 m pool floor."""
    from rovlib.sim import recording

    rigs = {}
    for name in scene_names:
        rigs[name] = (StereoCamera(simulated_calibration(), scenes()[name], Mount(), POOL, seed=0),
                      path(pairs, np.random.default_rng(0)))
    for name in condition_names:
        rigs[f"condition {name}"] = (recording.build_camera(recording.Rig(condition=name), seed=0),
                                     path(pairs, np.random.default_rng(0), recording.POOL_DEPTH_M))
    return rigs


def run(rigs: dict, warmup: int = 2) -> dict:
    """Every rig renders its pose i in turn, i = 0, 1, ...; the order rotates (and reverses every
    other round) so that no rig always renders first or always finds the same texture warm."""
    names = list(rigs)
    for i in range(warmup):
        for rig, poses in rigs.values():
            rig.render(poses[i % len(poses)], nu=TWIST)  # --pairs may be fewer
    totals = {name: [] for name in names}
    cpu = {name: [] for name in names}
    stages = {name: [] for name in names}
    for i in range(len(next(iter(rigs.values()))[1])):
        turn = i % len(names)
        order = names[turn:] + names[:turn]
        if (i // len(names)) % 2:
            order.reverse()
        for name in order:
            rig, poses = rigs[name]
            timings: dict = {}
            start, start_cpu = time.perf_counter(), time.process_time()
            rig.render(poses[i], timings=timings, nu=TWIST)
            totals[name].append(time.perf_counter() - start)
            cpu[name].append(time.process_time() - start_cpu)
            stages[name].append(timings)
    return {name: {"pair": _stats(totals[name]), "pair_cpu": _stats(cpu[name]),
                   "stages": {stage: _stats([s.get(stage, 0.0) for s in stages[name]])
                              for stage in stages[name][0]}, "pairs": len(totals[name])}
            for name in names}


def _stats(seconds: list[float]) -> dict:
    ms = np.asarray(seconds) * 1e3
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "mean_ms": float(ms.mean())}


def main(argv=None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--pairs", type=cli.count, default=100,
                        help="stereo pairs to time (default 100)")
    parser.add_argument("--json", type=cli.output_file,
                        help="also write the results to this JSON file")
    parser.add_argument("--scene", choices=("flat", "relief", "both", "none"), default="both")
    parser.add_argument("--conditions", default="all",
                        help="comma-separated condition names, 'all' (the ones that change the "
                             "rendering) or 'none' (default all)")
    parser.add_argument("--stages", action="store_true", help="print the per-stage times too")
    args = parser.parse_args(argv)
    if args.conditions == "all":
        names = list(RENDERING_CONDITIONS)
    elif args.conditions == "none":
        names = []
    else:
        names = [name.strip() for name in args.conditions.split(",") if name.strip()]
    chosen = [] if args.scene == "none" else ["flat", "relief"] if args.scene == "both" else \
        [args.scene]
    if not chosen and not names:
        parser.error("nothing to time: --scene none and --conditions none")
    results = {"machine": {"cpus": os.cpu_count(), "opencv_threads": cv2.getNumThreads(),
                           "python": platform.python_version(), "opencv": cv2.__version__,
                           "numpy": np.__version__}}
    timed = run(rigs_for(chosen, names, args.pairs))
    results["scenes"] = {name: timed[name] for name in chosen}
    results["conditions"] = {name: timed[f"condition {name}"] for name in names}
    print(f"{len(timed)} rigs in turn, {args.pairs} pairs each, per 768x576 stereo pair "
          f"(wall median / p95, CPU time of all threads median):")
    for name, result in timed.items():
        pair, cpu = result["pair"], result["pair_cpu"]
        print(f"  {name:>22}: {pair['median_ms']:6.1f} / {pair['p95_ms']:6.1f} ms  "
              f"(CPU {cpu['median_ms']:6.1f} ms)")
        if args.stages:
            for stage, stats in result["stages"].items():
                print(f"  {'':>22}    {stage:<11} median {stats['median_ms']:6.2f} ms  "
                      f"p95 {stats['p95_ms']:6.2f} ms")
    cli.write_json(results, args.json, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
