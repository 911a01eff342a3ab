"""Top speeds, yaw rate and time constants of the simulated ROVs, beside published figures.

    python benchmarks/vehicle_characteristics.py [--params videoray|bluerov2|all] [--json out.json]

Each figure comes from a simulated full-thrust step response (``rovlib.sim.vehicle.characterise``):
the steady velocity, the 63 % rise time from the command step (thruster lag included) and, as a
check, the steady velocity the one-DOF damping equation predicts for the settled thrust.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict

from rovlib.sim.vehicle import KNOT, PARAMETER_SETS, characterise

import benchmark_cli as cli

# Published figures for small inspection ROVs, with where they come from. The VideoRay Pro 4
# (the paper's vehicle) top speed of 4.2 kn is the figure VideoRay's Pro 4 brochures give; it could
# not be confirmed in the stored copies of VideoRay's documentation available offline here.
PUBLISHED = {
    "videoray": [
        ("VideoRay Pro 4 top speed", 4.2 * KNOT, "m/s",
         "4.2 kn, VideoRay Pro 4 brochure figure (not confirmed offline)"),
    ],
    "bluerov2": [],
}

ROWS = (  # (attribute, label, unit, scale to the unit)
    ("surge", "surge, full ahead", "m/s", 1.0),
    ("surge_reverse", "surge, full astern", "m/s", 1.0),
    ("heave_down", "heave, full down (buoyancy incl.)", "m/s", 1.0),
    ("heave_up", "heave, full up (buoyancy incl.)", "m/s", 1.0),
    ("yaw", "yaw rate, largest pure-yaw demand", "deg/s", 180.0 / math.pi),
)


def report(key: str, dt: float, duration: float) -> dict:
    params = PARAMETER_SETS[key]
    start = time.perf_counter()
    result = characterise(params, dt=dt, duration=duration)
    elapsed = time.perf_counter() - start
    print(f"\n{result.name}  (dt = {dt} s, {duration} s per step response, {elapsed:.1f} s wall)")
    print(f"  {'quantity':36s} {'simulated':>11s} {'damping eq.':>11s} {'63% rise':>9s}")
    for attribute, label, unit, scale in ROWS:
        r = getattr(result, attribute)
        print(f"  {label:36s} {r.steady * scale:8.3f} {unit:5s}{r.predicted * scale:8.3f}"
              f"    {r.rise_time_63:6.2f} s")
    print(f"  {'top surge speed':36s} {result.surge.steady / KNOT:8.2f} kn")
    for label, value, unit, source in PUBLISHED[key]:
        ratio = result.surge.steady / value
        print(f"  published: {label} = {value:.2f} {unit} ({source}); simulated / published = "
              f"{ratio:.2f}")
    if not PUBLISHED[key]:
        print("  published: no figure found for comparison")
    out = asdict(result)
    out["published"] = [{"label": label, "value": value, "unit": unit, "source": source}
                        for label, value, unit, source in PUBLISHED[key]]
    out["dt"], out["duration"] = dt, duration
    return out


def main(argv=None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--params", choices=[*PARAMETER_SETS, "all"], default="all")
    parser.add_argument("--json", metavar="OUT", type=cli.output_file,
                        help="also write the numbers to this JSON file")
    parser.add_argument("--dt", type=cli.positive, default=0.01)
    parser.add_argument("--duration", type=cli.positive, default=20.0)
    args = parser.parse_args(argv)
    keys = list(PARAMETER_SETS) if args.params == "all" else [args.params]
    results = {key: report(key, args.dt, args.duration) for key in keys}
    if args.json:
        cli.write_json(results, args.json, indent=2)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
