"""Time the simulator's own share of a closed loop: the physics of one loop and one rendered pair.

    python benchmarks/simulator.py [--loops N] [--json out.json]

(From a checkout whose rovlib is not the installed one, run ``PYTHONPATH=. python benchmarks/...``.)
A campaign flight is ~730 loops at 5 Hz; in each the simulated vehicle
(``rovlib.sim.simulated_vehicle``) takes 20 RK4 steps of 10 ms (``rovlib.sim.vehicle``, with the
tether and the bottom check after every step) and the rig renders one 768 x 576 stereo pair
(``rovlib.sim.camera``, the loop's rig of ``rovlib.sim.recording``). Both hulls fly random commands,
new every loop, from a pose over the 2 m pool floor; the pairs are rendered along that flight. The
candidates run round-robin (``rovlib.core.timing.round_robin``), so load from other processes
slows them alike. Process CPU time per call is printed beside the wall time: on a shared machine it
is the steadier figure (OpenCV renders on all cores, so there it can exceed wall time).
The simulator must stay bit for bit what the published studies flew (docs/design.md, § Simulator
speed): this script times it, the equality is checked against the previous code, not here.
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time

import numpy as np

from rovlib.core import timing
from rovlib.live.loop_settings import LoopSettings
from rovlib.sim import recording
from rovlib.sim.simulated_vehicle import SimulatedVehicle
from rovlib.sim.vehicle import PARAMETER_SETS

import benchmark_cli as cli

LOOP_S = 0.2  # the closed loop's period (5 Hz)
START = np.array([0.0, 0.0, 1.4, 0.0, 0.0, 0.3])  # 0.6 m over the pool floor


def run(loops: int = 100, seed: int = 0) -> dict:
    """Wall and CPU medians (and p95) of one loop's physics per hull and of one rendered pair."""
    camera = recording.build_camera(recording.Rig(), seed)
    rng = np.random.default_rng(seed)
    cpu = {}

    def timed(name, call):
        def wrapped():
            start = time.process_time()
            call()
            cpu.setdefault(name, []).append((time.process_time() - start) * 1e3)
        return wrapped

    calls = {}
    for hull in PARAMETER_SETS:
        vehicle = SimulatedVehicle(dataclasses.replace(LoopSettings(), vehicle=hull), camera,
                                   START.copy())

        def physics(vehicle=vehicle):
            vehicle.apply(rng.uniform(-0.6, 0.6, vehicle.layout.count), LOOP_S)
            if vehicle.vehicle.eta[2] < 0.3 or abs(vehicle.vehicle.eta[4]) > 0.5:
                vehicle.vehicle.reset(START)  # keep the random flight under water and level

        calls[f"physics per loop, {hull}"] = timed(f"physics per loop, {hull}", physics)
    # the poses of a flight, flown before the timing, rendered in turn
    flyer = SimulatedVehicle(LoopSettings(), camera, START.copy())
    poses = []
    for _ in range(loops + 1):
        poses.append((flyer.vehicle.eta, flyer.vehicle.nu))
        flyer.apply(rng.uniform(-0.4, 0.4, flyer.layout.count), LOOP_S)
        if not 0.5 < flyer.vehicle.eta[2] < 1.8:
            flyer.vehicle.reset(START)
    pose = iter(poses)

    def render():
        eta, nu = next(pose)
        camera.render(eta, nu=nu)

    calls["rendered stereo pair"] = timed("rendered stereo pair", render)
    wall = timing.round_robin(calls, loops)
    # round_robin's first call of each is its warm-up: not timed there, left out here
    cpu_ms = {name: {"median": statistics.median(v[1:]), "p95": float(np.percentile(v[1:], 95))}
              for name, v in cpu.items()}
    return {"loops": loops, "wall_ms": wall, "cpu_ms": cpu_ms,
            "physics_steps_per_loop": round(LOOP_S / recording.PHYSICS_DT_S)}


def main(argv: list[str] | None = None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--loops", type=cli.count, default=100, help="timed calls per candidate")
    parser.add_argument("--json", type=cli.output_file, help="also write the results here")
    args = parser.parse_args(argv)
    result = run(args.loops)
    print(f"{args.loops} calls each, round-robin; {result['physics_steps_per_loop']} physics steps "
          f"per {LOOP_S:g} s loop")
    print(f"{'per call (ms)':<48} {'wall median':>12} {'wall p95':>10} {'CPU median':>11}")
    for name, t in result["wall_ms"].items():
        print(f"  {name:<46} {t['median']:12.2f} {t['p95']:10.2f} "
              f"{result['cpu_ms'][name]['median']:11.2f}")
    cli.write_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
