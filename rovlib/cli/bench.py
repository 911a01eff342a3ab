"""``rovlib bench``: time the whole loop per stage, paper and fast configurations side by side."""

from __future__ import annotations

import argparse
import sys


def add_parser(commands) -> None:
    bench = commands.add_parser(
        "bench", help="time the whole loop per stage, paper and fast configurations side by side",
        description="Render a simulated survey first, then time vision + filters + controllers "
                    "per frame for the paper's configuration and rovlib's fast one, interleaved "
                    "in one run; print median/p95/p99/max per stage and the errors against "
                    "ground truth.")
    bench.add_argument("--frames", type=int, default=100, help="stereo pairs (default 100)")
    bench.add_argument("--scenario", default="survey", help="flight to render (default survey)")
    bench.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    bench.set_defaults(run=_run_bench)


def _run_bench(args: argparse.Namespace) -> int:
    from rovlib.core import timing
    from rovlib.studies import bench

    result = bench.run(args.frames, args.scenario, progress=sys.stderr.isatty())
    timing.save_json(result, args.json)  # before the table: see _run_calibrate
    print(f"{result['frames']} rendered {result['image_size'][0]}x{result['image_size'][1]} "
          f"stereo pairs ({result['scenario']}), {result['machine']}; rendering excluded")
    print(bench.table(result))
    if "ratio_median" in result:
        print(f"paper / fast whole loop: median {result['ratio_median']:.1f}x, p99 "
              f"{result['ratio_p99']:.1f}x (paper's Table 6: {bench.PAPER_TABLE6_MS:g} ms on an "
              f"i7-6700HQ)")
    if args.json:
        print(f"wrote {args.json}")
    return 0

