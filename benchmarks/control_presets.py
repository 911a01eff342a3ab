"""The paper's controllers against the rovlib preset, flight by flight, over seeds.

    python benchmarks/control_presets.py [--seeds 0,1,2,3,4] [--measurement stereo|truth]
        [--rate 5] [--jobs 2] [--only step-heading,...] [--out flights.jsonl]

Every flight of Tables 2-5 (one constant flight per speed: the constant rows share it,
``rovlib.control.missions.SAME_FLIGHT``) and the three steps of notebook 05 (90° heading, 0 -> 0.2
m/s, 0.4 -> 0.25 m, 40 s) are flown at full length under both presets with the same seed, stereo
vision in the loop by default (``--measurement truth``: perfect surge and distance). One JSON line
per flight goes to ``--out`` as it lands (a rerun skips what the file has). The report, per row:
the rovlib preset's IAE over the paper preset's, seed by seed (min-max); the steps' overshoot;
every (row, seed, thruster command) where the rovlib preset's total variation is the larger; and,
after 20 s of settling in the constant flights, the RMS of the true heading error, the mean and
RMS oscillation of the true surge error, the RMS of the true distance error.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

from rovlib.live import loop, loop_settings, scoring
from rovlib.studies import experiments, tuning
from rovlib.control import missions

import benchmark_cli as cli

QUANTITY = {"variable-heading": "heading", "constant-heading": "heading",
            "variable-surge": "surge", "constant-surge": "surge",
            "variable-distance": "distance", "constant-distance": "distance"}
STEP_SIZE = {q: abs(b - a) for q, (a, b) in tuning.STEPS.items()}
SETTLE_S = 20.0
COMMANDS = ("yaw", "surge", "heave")


def flights() -> list[tuple[str, float]]:
    flown = {(missions.flown_as(r.scenario), r.speed) for t in experiments.TABLES
             for r in experiments.TABLES[t]}
    return sorted(flown) + [(f"step-{q}", 0.1) for q in tuning.STEPS]


def metrics(log) -> dict:
    t = np.asarray(log["t"], float)
    late = t > SETTLE_S
    out = {q: scoring.iae(log, q) for q in tuning.STEPS}
    out.update({f"overshoot_{q}": scoring.step_overshoot(log, q) for q in tuning.STEPS})
    out.update({f"tv_{c}": float(np.abs(np.diff(log[f"{c}_command"])).sum()) for c in COMMANDS})
    heading = (np.asarray(log["heading_setpoint_deg"]) - np.asarray(log["heading_deg"]) + 180) \
        % 360 - 180
    surge = np.asarray(log["surge_m_s"]) - np.asarray(log["surge_setpoint_m_s"])
    distance = np.asarray(log["distance_m"]) - np.asarray(log["distance_setpoint_m"])
    out.update(heading_rms_deg=float(np.sqrt(np.mean(heading[late] ** 2))),
               surge_mean_mm_s=float(1e3 * surge[late].mean()),
               surge_osc_mm_s=float(1e3 * surge[late].std()),
               distance_rms_mm=float(1e3 * np.sqrt(np.mean(distance[late] ** 2))),
               valid=float(log.summary.get("vision_valid_fraction", 1.0)),
               bottom_contacts=int(log.summary.get("bottom_contacts", 0)))
    return out


def fly(name: str, speed: float, preset: str, seed: int, measurement: str, rate: float) -> dict:
    settings = loop_settings.LoopSettings(measurement=measurement, controller=preset, seed=seed,
                                 period_s=1.0 / rate)
    flight = tuning.step_scenario(name[5:], 40.0) if name.startswith("step-") else \
        missions.scenario(name, speed)
    log = loop.run(flight, None, settings)
    return {"flight": name, "speed": speed, "preset": preset, "seed": seed,
            "measurement": measurement, "rate_hz": rate, **metrics(log)}


def report(records: list[dict]) -> str:
    by = {(r["flight"], r["speed"], r["preset"], r["seed"]): r for r in records}
    seeds = sorted({r["seed"] for r in records})
    lines, busier = [], []
    for name, speed in flights():
        both = [s for s in seeds if (name, speed, "paper", s) in by and
                (name, speed, "rovlib", s) in by]
        if not both:
            continue
        pairs = [(by[(name, speed, "paper", s)], by[(name, speed, "rovlib", s)]) for s in both]
        if name.startswith("step-"):
            quantities = [name[5:]]
        elif name in ("combined", "constant-heading"):  # constant: the rows of Tables 2-4
            quantities = list(tuning.STEPS)
        else:
            quantities = [QUANTITY[name]]
        for q in quantities:
            ratio = [b[q] / a[q] for a, b in pairs]
            label = "constant (Tables 2-4)" if name == "constant-heading" else name
            text = f"{label} {speed:g} m/s, {q}: rovlib/paper IAE {min(ratio):.2f}-{max(ratio):.2f}"
            if name.startswith("step-"):
                worst = max(b[f"overshoot_{q}"] for _, b in pairs) / STEP_SIZE[q]
                text += f", rovlib overshoot at most {worst:.1%}"
            lines.append(text + f" ({len(pairs)} seeds)")
        for s, (a, b) in zip(both, pairs):
            busier += [f"{name} {speed:g} seed {s} {c}: {b[f'tv_{c}']:.3f} > {a[f'tv_{c}']:.3f}"
                       for c in COMMANDS if b[f"tv_{c}"] > a[f"tv_{c}"]]
    lines.append("thruster commands busier under rovlib: " + ("; ".join(busier) or "none"))
    for speed in sorted({r["speed"] for r in records if r["flight"] == "constant-heading"}):
        for preset in ("paper", "rovlib"):
            rr = [by[k] for k in by if k[:3] == ("constant-heading", speed, preset)]
            if rr:
                lines.append(
                    f"constant {speed:g} m/s, {preset}: heading RMS at most "
                    f"{max(r['heading_rms_deg'] for r in rr):.2f} deg; surge mean at most "
                    f"{max(abs(r['surge_mean_mm_s']) for r in rr):.2f} mm/s, oscillation at most "
                    f"{max(r['surge_osc_mm_s'] for r in rr):.2f} mm/s; distance RMS at most "
                    f"{max(r['distance_rms_mm'] for r in rr):.2f} mm")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--seeds", type=cli.seeds, default="0,1,2,3,4")
    parser.add_argument("--measurement", choices=("stereo", "truth"), default="stereo")
    parser.add_argument("--rate", type=cli.positive, default=5.0, help="loop rate, Hz")
    parser.add_argument("--jobs", type=cli.count, default=2)
    parser.add_argument("--only", default="", help="these flights only, comma-separated")
    parser.add_argument("--out", type=cli.records_file,
                        default=Path("build/control_presets.jsonl"))
    args = parser.parse_args(argv)
    seeds = args.seeds
    only = {n.strip() for n in args.only.split(",") if n.strip()}
    known = sorted({name for name, _ in flights()})
    if only - set(known):
        parser.error(f"--only: comma-separated, of {', '.join(known)}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    done = [json.loads(line) for line in args.out.read_text().splitlines() if line.strip()] \
        if args.out.exists() else []
    have = {(r["flight"], r["speed"], r["preset"], r["seed"], r["measurement"], r["rate_hz"])
            for r in done}
    todo = [(name, speed, preset, seed) for seed in seeds for preset in ("paper", "rovlib")
            for name, speed in flights() if not only or name in only
            if (name, speed, preset, seed, args.measurement, args.rate) not in have]
    print(f"{len(todo)} flights to fly", file=sys.stderr)
    with open(args.out, "a") as out:
        for record in Parallel(n_jobs=args.jobs, return_as="generator_unordered")(
                delayed(fly)(*f, args.measurement, args.rate) for f in todo):
            out.write(json.dumps(record) + "\n")
            out.flush()
            done.append(record)
    print(report([r for r in done if r["measurement"] == args.measurement
                  and r["rate_hz"] == args.rate and r["seed"] in seeds]))
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
