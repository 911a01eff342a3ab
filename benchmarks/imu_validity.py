"""How often the IMU analogue's velocity is valid, and how often a valid one is wrong, in closed loop.

    python benchmarks/imu_validity.py [--seconds 60] [--seeds 0,1,2] [--variants now,safe,before]
                                      [--json out.json]

Flies the comparison's ``imu`` column (``rovlib.methods.imu_mono``: the monocular front end
scaled by the visual-inertial filter) on the constant-surge scenario at 0.2 m/s for ``--seconds``
per seed, rendered, in the simulator's closed loop (``rovlib.live.loop.run``). Three variants of
the same code:

- ``now``: as it is; the velocity valid only once 2 σ of it is within the tolerance, and
  ``rovlib.live.piloting.Excitation`` flown while the method is converging.
- ``safe``: the same validity, but no excitation (``Excitation.max_s`` below 0, so that a
  converging spell goes to the safe state after the vision timeout, as any invalid velocity).
- ``before``: the velocity valid whenever the features tracked, scaled by the filter's current D
  whatever its σ (``ImuMonoOdometry._judge_velocity`` a no-op): the validity before it had one.

A loop's velocity is *off* when its surge differs from the truth over the interval it spans (the
mean of the simulator's true surge at the interval's two ends) by more than max(20 mm/s, 10 % of
that truth), the bound of "valid but wrong" (docs/design.md, § Out of sample: "Scoring"). Printed
per variant, over every loop after the first of every seed: the share of loops with a valid
velocity, the share of those that are off, and the share in the safe state and exciting, each with
its 95 % Wilson interval (``rovlib.core.stats.wilson``). The numbers in rovlib/methods/imu_mono.py,
rovlib/live/piloting.py and docs/design.md are this script's at the defaults (about ten minutes
on one core).
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from rovlib.control import missions
from rovlib.core.stats import wilson
from rovlib.live import loop, loop_settings, piloting
from rovlib.methods.imu_mono import ImuMonoOdometry
from rovlib.studies import comparison_columns

import benchmark_cli as cli

SCENARIO, SPEED_M_S = "constant-surge", 0.2
TOLERANCE_M_S, TOLERANCE_SHARE = 0.020, 0.10
VARIANTS = ("now", "safe", "before")


def _valid_whatever_the_scale(self, v_unit, tracked):
    self.converging, self._velocity_reason = False, "ok"


def fly(seed: int, seconds: float, variant: str):
    """The log of one flight of ``variant``; the library is restored afterwards."""
    settings = comparison_columns.column_settings("imu", loop_settings.LoopSettings(seed=seed))
    excitation, judge = piloting.EXCITATION, ImuMonoOdometry._judge_velocity
    try:
        if variant == "safe":
            piloting.EXCITATION = dataclasses.replace(excitation, max_s=-1.0)
        elif variant == "before":
            ImuMonoOdometry._judge_velocity = _valid_whatever_the_scale
        return loop.run(missions.scenario(SCENARIO, SPEED_M_S), seconds, settings)
    finally:
        piloting.EXCITATION, ImuMonoOdometry._judge_velocity = excitation, judge


def counts(log) -> dict:
    """Loops, valid, off among the valid, safe and exciting, over every loop after the first."""
    truth = np.asarray(log["surge_m_s"], float)
    mean_truth = 0.5 * (truth[1:] + truth[:-1])
    valid = np.asarray(log["vision_valid"], float)[1:] == 1
    error = np.abs(np.asarray(log["surge_raw_m_s"], float)[1:] - mean_truth)
    off = valid & (error > np.maximum(TOLERANCE_M_S, TOLERANCE_SHARE * np.abs(mean_truth)))
    status = list(log["status"])[1:]
    return {"loops": int(valid.size), "valid": int(valid.sum()), "off": int(off.sum()),
            "safe": int((np.asarray(log["safe"], float)[1:] == 1).sum()),
            "exciting": int(sum(s.startswith("exciting the scale") for s in status))}


def share(k: int, n: int) -> str:
    low, high = wilson(k, n)
    return f"{k / n if n else float('nan'):6.1%} [{low:5.1%}, {high:5.1%}]"


def main(argv=None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--seconds", type=cli.positive, default=60.0, help="a flight's duration")
    parser.add_argument("--seeds", type=cli.seeds, default="0,1,2", help="comma-separated seeds")
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help=f"comma-separated, of {', '.join(VARIANTS)}")
    parser.add_argument("--json", type=cli.output_file, help="also write the counts as JSON")
    args = parser.parse_args(argv)
    seeds = args.seeds
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = sorted(set(variants) - set(VARIANTS))
    if unknown or not variants:
        parser.error(f"--variants of {', '.join(VARIANTS)}"
                     + (f" (unknown: {', '.join(unknown)})" if unknown else ""))
    print(f"{SCENARIO} at {SPEED_M_S:g} m/s, {args.seconds:g} s, seeds "
          f"{','.join(map(str, seeds))}; off: surge "
          f"error > max({TOLERANCE_M_S * 1e3:g} mm/s, {TOLERANCE_SHARE:.0%}) against the "
          f"interval's truth; shares with 95 % Wilson intervals")
    results = {}
    for variant in variants:
        per_seed = []
        for seed in seeds:
            clock = time.perf_counter()
            c = counts(fly(seed, args.seconds, variant))
            per_seed.append(c)
            print(f"  {variant} seed {seed}: {c['loops']} loops, valid {c['valid']}, off "
                  f"{c['off']}, safe {c['safe']}, exciting {c['exciting']}   "
                  f"({time.perf_counter() - clock:.0f} s)", flush=True)
        total = {k: sum(c[k] for c in per_seed) for k in per_seed[0]}
        results[variant] = {"seeds": dict(zip(seeds, per_seed)), "all": total}
        n = total["loops"]
        print(f"{variant}: valid {share(total['valid'], n)} of {n} loops; off "
              f"{share(total['off'], total['valid'])} of the valid; safe "
              f"{share(total['safe'], n)}; exciting {share(total['exciting'], n)}", flush=True)
    cli.write_json(results, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
