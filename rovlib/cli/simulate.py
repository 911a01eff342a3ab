"""``rovlib simulate``: fly one of the paper's experiments in the simulator and record it."""

from __future__ import annotations

import argparse
import math
import sys

from rovlib.cli.arguments import _seed
from rovlib.core import config
from rovlib.core.errors import RovlibError


def add_parser(commands) -> None:
    simulate = commands.add_parser(
        "simulate", help="fly one of the paper's experiments in the simulator and record it",
        description="Fly a scenario with the simulator's reference autopilot on the true state and "
                    "write the stereo sequence (left/NNNN.png, right/NNNN.png), calib.yaml and "
                    "truth.csv (per frame interval: t, u, v, w, p, q, r of the left camera in its "
                    "own frame, distance_m along its optical axis, then the vehicle state and "
                    "setpoints). The folder appears only when complete.")
    simulate.add_argument("--list", action="store_true", help="list the scenarios and stop")
    simulate.add_argument("--scenario", metavar="NAME", help="scenario name (see --list)")
    simulate.add_argument("--duration", type=float, metavar="S",
                          help="seconds to fly (default: the scenario's own length)")
    simulate.add_argument("--out", metavar="DIR", help="folder to create (absent or empty)")
    simulate.add_argument("--speed", type=float, default=0.2,
                          help="forward speed of the scenario, m/s (default %(default)s)")
    simulate.add_argument("--rate", type=float, default=config.FRAME_RATE_HZ,
                          help="frames per second (default %(default)s)")
    simulate.add_argument("--baseline", type=float, default=config.STEREO_BASELINE_M,
                          help="stereo baseline, m (default %(default)s)")
    simulate.add_argument("--tilt-deg", type=float, default=0.0,
                          help="camera tilt forward, degrees (default %(default)s)")
    simulate.add_argument("--water", choices=("clear", "pool", "turbid"), default="pool",
                          help="underwater optics preset (default %(default)s)")
    simulate.add_argument("--seed", type=_seed, default=0, help="seed of texture, noise, tether")
    simulate.add_argument("--condition", default="pool", metavar="NAME",
                          help="simulated condition of the operating envelope, e.g. relief, "
                               "turbid, lamps, blur-10ms, wrong-focal, skew-10ms, sand, tiles; "
                               "join several with + (see --list; default %(default)s)")
    simulate.add_argument("--distance", type=float, metavar="M",
                          help="distance from the bottom held by the envelope scenarios, m "
                               "(default 0.45)")
    simulate.set_defaults(run=_run_simulate)


def _run_simulate(args: argparse.Namespace) -> int:
    from rovlib.control import missions
    from rovlib.sim import conditions, recording

    if args.list:
        for s in missions.all_scenarios(args.speed):
            print(s.describe())
        for name in missions.ENVELOPE_NAMES:
            print(missions.scenario(name, args.speed, args.distance).describe())
        for name in missions.OWN:  # at the default speed: a faster one may not be flyable
            print(missions.scenario(name).describe())
        print("conditions (--condition, join several with +):")
        for line in conditions.describe():
            print(f"  {line}")
        return 0
    for option in ("scenario", "out"):
        if not getattr(args, option):
            raise RovlibError(f"--{option} is required (or --list)")
    scenario = missions.scenario(args.scenario, args.speed, args.distance)
    condition = conditions.condition(args.condition)  # a bad name fails before anything runs
    out = recording.check_output_folder(args.out)
    rig = recording.Rig(baseline_m=args.baseline, tilt_rad=math.radians(args.tilt_deg),
                        water=args.water, condition=condition.name)
    recording.simulate(scenario, out, args.duration, args.rate, rig, args.seed,
                       progress=sys.stderr.isatty())
    truth = recording.read_truth(out / "truth.csv")
    print(f"{scenario.describe()}")
    suffix = f" (condition {condition.name})" if condition.name != "pool" else ""
    print(f"wrote {len(truth['t']) + 1} stereo pairs, calib.yaml and truth.csv to {out}{suffix}")
    return 0

