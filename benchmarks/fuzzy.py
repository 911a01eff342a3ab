"""Time the fuzzy PD's lookup surface against scikit-fuzzy and measure how far apart they are.

    python benchmarks/fuzzy.py [--repeats N] [--points N] [--stride S] [--json out.json]

Targets: one evaluation of the lookup in at most 50 µs and at least 100x faster than skfuzzy's
``ControlSystemSimulation.compute()``; disagreement at most 1 % of the output range. The candidates
are timed round-robin (one timed call of each in turn, ``repeats`` times): skfuzzy one evaluation
per call, the fast paths in batches of ``BATCH`` evaluations per call (divided out) so the timer's
own cost does not dominate a sub-microsecond call. Inputs cycle through random points of the
normalised square, so skfuzzy cannot serve a cached answer (its cache is off anyway).

Agreement: the lookup against skfuzzy (array mode, same inference) at every ``stride``-th node of
the lookup grid, edges included, and at ``points`` random off-grid points, some beyond ±1.
"""

from __future__ import annotations

import itertools
import sys
import time

import numpy as np

from rovlib.control import fuzzy
from rovlib.core.timing import round_robin

import benchmark_cli as cli

TARGET_US = 50.0
TARGET_RATIO = 100.0
BATCH = 100


def agreement(surface: fuzzy.LookupSurface, stride: int, points: int, seed: int = 0) -> dict:
    """Largest |lookup − skfuzzy| (and |exact − skfuzzy|) on grid nodes and random points."""
    sim = fuzzy.reference_controller()
    nodes = surface.axis[::stride]
    if nodes[-1] != 1.0:
        nodes = np.append(nodes, 1.0)
    e, de = np.meshgrid(nodes, nodes)
    start = time.perf_counter()
    grid_ref = fuzzy.reference_output(e, de, sim)
    grid_lookup = surface.evaluate(e, de)
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-1.1, 1.1, size=(points, 2))
    rand_ref = fuzzy.reference_output(xy[:, 0], xy[:, 1], sim)
    skfuzzy_s = time.perf_counter() - start
    rand_lookup = np.array([surface(a, b) for a, b in xy])
    rand_exact = fuzzy.mamdani(xy[:, 0], xy[:, 1])
    output_range = 2 * fuzzy.OUTPUT_CEILING
    grid_max = float(np.abs(grid_lookup - grid_ref).max())
    rand_max = float(np.abs(rand_lookup - rand_ref).max())
    return {"grid_nodes": int(e.size), "random_points": points,
            "lookup_vs_skfuzzy_grid_max": grid_max,
            "lookup_vs_skfuzzy_random_max": rand_max,
            "lookup_vs_skfuzzy_random_rms": float(np.sqrt(np.mean((rand_lookup - rand_ref) ** 2))),
            "exact_vs_skfuzzy_random_max": float(np.abs(rand_exact - rand_ref).max()),
            "output_range": output_range,
            "worst_percent_of_range": 100 * max(grid_max, rand_max) / output_range,
            "skfuzzy_array_seconds": skfuzzy_s}


def run(repeats: int = 200, points: int = 2000, stride: int = 4, n: int = fuzzy.LOOKUP_POINTS,
        seed: int = 0) -> dict:
    """All numbers of this benchmark, as a JSON-ready dict."""
    start = time.perf_counter()
    surface = fuzzy.lookup_surface.__wrapped__(n)  # uncached: time the build itself
    build_s = time.perf_counter() - start

    rng = np.random.default_rng(seed)
    xy = [tuple(p) for p in rng.uniform(-1.0, 1.0, size=(997, 2)).tolist()]
    sim = fuzzy.reference_controller()
    sk_points = itertools.cycle(xy)

    def skfuzzy_compute():
        fuzzy.reference_output(*next(sk_points), sim)

    def lookup_batch(points=itertools.cycle([xy[i:i + BATCH] for i in range(0, 900, BATCH)])):
        for a, b in next(points):
            surface(a, b)

    errors = [0.5 * a for a, _ in xy]  # surge errors in m/s, within ±0.5
    controller = fuzzy.SURGE.controller(evaluate=surface)

    def command_batch(chunks=itertools.cycle([errors[i:i + BATCH] for i in range(0, 900, BATCH)])):
        for error in next(chunks):
            controller.command(0.2, 0.2 - error)

    def exact_scalar():
        a, b = next(sk_points)
        fuzzy.mamdani(a, b)

    timings = round_robin({"skfuzzy compute()": skfuzzy_compute,
                           "numpy exact mamdani (scalar)": exact_scalar,
                           "lookup surface": lookup_batch,
                           "FuzzyPD.command (lookup)": command_batch}, repeats)
    # the same fast paths back to back, caches warm (between skfuzzy calls the 401 x 401 table
    # is evicted from the CPU caches, as it will be between control loops behind the vision code)
    warm = round_robin({"lookup surface (warm caches)": lookup_batch,
                        "FuzzyPD.command (warm caches)": command_batch}, repeats)
    per_eval_us = {}
    for name, t in {**timings, **warm}.items():
        scale = 1e3 / (1 if name.startswith(("skfuzzy", "numpy")) else BATCH)
        per_eval_us[name] = {k: (v * scale if k != "runs" else v) for k, v in t.items()}
    ratio = per_eval_us["skfuzzy compute()"]["median"] / per_eval_us["lookup surface"]["median"]
    return {"grid_n": n, "build_seconds": build_s, "batch": BATCH,
            "per_evaluation_us": per_eval_us, "speed_ratio_median": ratio,
            "agreement": agreement(surface, stride, points, seed),
            "output_ceiling": fuzzy.OUTPUT_CEILING,
            "targets": {"lookup_us": TARGET_US, "ratio": TARGET_RATIO, "percent_of_range": 1.0}}


def main(argv: list[str] | None = None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--repeats", type=cli.count, default=200, help="timed calls per candidate")
    parser.add_argument("--points", type=cli.count, default=2000,
                        help="random points for agreement")
    parser.add_argument("--stride", type=cli.count, default=4,
                        help="compare every STRIDE-th grid node with skfuzzy (1: all, slow)")
    parser.add_argument("--n", type=cli.count, default=fuzzy.LOOKUP_POINTS, help="lookup grid size")
    parser.add_argument("--json", type=cli.output_file, help="also write the results here")
    args = parser.parse_args(argv)
    result = run(args.repeats, args.points, args.stride, args.n)
    print(f"lookup {result['grid_n']} x {result['grid_n']}, built in "
          f"{result['build_seconds']:.2f} s; fast paths timed in batches of {BATCH}")
    print(f"{'per evaluation (µs)':<32} {'median':>10} {'p95':>10} {'max':>10}")
    for name, t in result["per_evaluation_us"].items():
        print(f"  {name:<30} {t['median']:10.2f} {t['p95']:10.2f} {t['max']:10.2f}")
    print(f"speed ratio skfuzzy / lookup (medians): {result['speed_ratio_median']:,.0f}x "
          f"(target >= {TARGET_RATIO:g}x; lookup target <= {TARGET_US:g} µs)")
    a = result["agreement"]
    print(f"max |lookup - skfuzzy|: grid {a['lookup_vs_skfuzzy_grid_max']:.2e} "
          f"({a['grid_nodes']} nodes), random {a['lookup_vs_skfuzzy_random_max']:.2e} "
          f"({a['random_points']} points) = {a['worst_percent_of_range']:.3f} % of the output "
          f"range {a['output_range']:.3f} (target 1 %)")
    print(f"max |exact numpy - skfuzzy| at the random points: "
          f"{a['exact_vs_skfuzzy_random_max']:.2e}; output ceiling {result['output_ceiling']:.4f}")
    cli.write_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
