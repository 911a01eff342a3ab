"""The same campaign flown by each engine in one run: wall time, and whether the flights agree.

    python benchmarks/campaign_engines.py [--tables 2,3,4,5] [--seeds 3] [--duration S]
        [--method stereo-fast] [--rounds 1] [--json out.json]

Engines (``rovlib.studies.engine``): ``--jobs 1`` (one process), ``--jobs 2`` (joblib's loky processes)
and ``--scheduler local`` with two workers (a loopback ``dask.distributed.LocalCluster`` of two
one-thread worker processes). Each run is timed from the call to ``rovlib.studies.campaigns.campaign``
to its return, so it includes starting the engine's processes (and, for the cluster, starting and
closing it; joblib keeps its loky processes between calls, so after the first ``--jobs 2`` run its
start-up is not paid again, while the cluster starts each time: seconds, beside a full campaign's
minutes); the result cache is off (``ROVLIB_CACHE=off``), so every engine flies every flight.
With ``--rounds R`` the three take turns R times, each round in a rotated order, and the median
per engine is reported. The flights are seeded and flown in lockstep, so the IAEs of every engine
must be identical, to the bit; the loop times are measured and differ.

The comparison is three seeds of Tables 2-5 with stereo vision at full length:
the defaults. Run it on an otherwise idle machine; ``--duration 2 --tables 5 --seeds 1`` is a
check that the script works.
"""

from __future__ import annotations

import os
import statistics
import sys
import time

os.environ["ROVLIB_CACHE"] = "off"  # before rovlib is imported: every engine flies every flight

from rovlib.studies import campaigns, experiments  # noqa: E402

import benchmark_cli as cli

ENGINES = {"--jobs 1": {"n_jobs": 1}, "--jobs 2": {"n_jobs": 2},
           "--scheduler local (2 workers)": {"n_jobs": 2, "scheduler": "local"}}
IAE = ("iae_heading", "iae_surge", "iae_distance")


def fly(tables, seeds, duration, method, options) -> tuple[float, list[dict]]:
    start = time.perf_counter()
    _, flights = campaigns.campaign(tables, (method,), seeds, duration, **options)
    return time.perf_counter() - start, flights


def main(argv=None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--tables", default="2,3,4,5", help="comma-separated (default 2,3,4,5)")
    parser.add_argument("--seeds", type=cli.count, default=3, help="seeds 0..N-1 (default 3)")
    parser.add_argument("--duration", type=cli.positive,
                        help="seconds a flight (default: full length)")
    parser.add_argument("--method", default="stereo-fast", help="the column (default stereo-fast)")
    parser.add_argument("--rounds", type=cli.count, default=1,
                        help="turns of the three (default 1)")
    parser.add_argument("--json", metavar="FILE", type=cli.output_file,
                        help="also write the results as JSON")
    args = parser.parse_args(argv)
    try:
        tables = tuple(int(t) for t in args.tables.split(",") if t.strip())
    except ValueError:
        tables = ()
    if not tables or set(tables) - set(experiments.TABLES):
        parser.error(f"--tables: comma-separated, of {', '.join(map(str, experiments.TABLES))}")
    names = list(ENGINES)
    walls = {name: [] for name in names}
    flights = {}
    for round_ in range(args.rounds):
        for name in names[round_ % len(names):] + names[:round_ % len(names)]:
            wall, flown = fly(tables, args.seeds, args.duration, args.method, ENGINES[name])
            walls[name].append(wall)
            flights.setdefault(name, flown)
            print(f"round {round_ + 1}: {name}: {wall:.1f} s, {len(flown)} flights",
                  file=sys.stderr)
    reference = [[f[k] for k in IAE] for f in flights[names[0]]]
    identical = {name: [[f[k] for k in IAE] for f in flights[name]] == reference for name in names}
    count = len(flights[names[0]])
    print(f"{count} flights ({args.method}, Table{'s' if len(tables) > 1 else ''} "
          f"{', '.join(map(str, tables))}, {args.seeds} "
          f"seed(s), {'full length' if args.duration is None else f'{args.duration:g} s each'}), "
          f"{os.cpu_count()} cores, median of {args.rounds} round(s):\n")
    print("| engine | wall [s] | per flight [s] | IAEs identical to --jobs 1 |")
    print("|---|---:|---:|---|")
    for name in names:
        wall = statistics.median(walls[name])
        print(f"| {name} | {wall:.1f} | {wall / count:.2f} | "
              f"{'yes' if identical[name] else 'NO'} |")
    cli.write_json({"tables": tables, "seeds": args.seeds, "duration_s": args.duration,
                    "method": args.method, "flights": count, "cores": os.cpu_count(),
                    "wall_s": walls, "identical": identical}, args.json, indent=1)
    return 0 if all(identical.values()) else 1


if __name__ == "__main__":  # the cluster's workers are spawned: nothing runs on their import
    sys.exit(cli.run(main))
