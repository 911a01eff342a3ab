"""Controllers on a hull they were not told about (docs/design.md § The vehicle's model).

    python benchmarks/hull_transfer.py [--seeds 1,2,3] [--hulls bluerov2,videoray]
        [--models DIR] [--out build/hull_transfer.jsonl] [--md results/hull_transfer.md]

Each flight: the constant-heading mission (``rovlib.control.missions``) at 0.2 m/s for 60 s, stereo vision
in the loop, on the simulated hull ``--hulls`` names. Scored on the simulator's truth after 10 s:
heading RMS (°), surge error mean and RMS (mm/s), distance error RMS (mm), vision valid share.

Controllers, the same seed each:

* ``paper``: the paper's fuzzy PD controllers (Table 1 factors), as the paper gives them;
* ``rovlib, no model``: the rovlib preset's default gains (hand-tuned on the VideoRay), no
  feedforward;
* ``rovlib, identified``: the rovlib preset given the model ``rovlib identify`` fitted on an
  identification flight of that hull (``DIR/<hull>.yaml``), its gains derived from the model
  (``rovlib_control.derived_gains``);
* ``rovlib, identified x0.5`` / ``x1.5``: that model with every fitted term 50 % off;
* ``rovlib, simulator's parameters``: the oracle (``sim.vehicle.plant_model``), for reference only
  — what a controller is never given.

One JSON line per flight goes to ``--out`` as it lands, with the code version that flew it
(``code``: ``make check-results`` compares it with the code's now); a rerun skips what this code
flew already, and drops the records of other code from the file (they are flown again: a table
of two codes' flights would be neither's). ``--md`` writes the table, with the code version its
flights share (``rovlib.studies.stamps``), between the page's ``<!-- table:begin -->`` and
``<!-- table:end -->`` lines (a page without them is written as the table alone), so that the
page's prose around it stays.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

from rovlib.control import missions, vehicle_model
from rovlib.live import loop, loop_settings
from rovlib.sim.vehicle import PARAMETER_SETS, plant_model
from rovlib.studies import stamps

import benchmark_cli as cli

SETTLE_S = 10.0
DURATION_S = 60.0
SPEED_M_S = 0.2
# where --md puts the table and its stamp in the page (results/hull_transfer.md)
BEGIN, END = "<!-- table:begin -->", "<!-- table:end -->"
CONTROLLERS = ("paper", "rovlib, no model", "rovlib, identified", "rovlib, identified x0.5",
               "rovlib, identified x1.5", "rovlib, simulator's parameters")


def model_for(controller: str, hull: str, models: Path | None):
    if controller in ("paper", "rovlib, no model"):
        return None
    if controller == "rovlib, simulator's parameters":
        return plant_model(PARAMETER_SETS[hull])
    if models is None:
        raise SystemExit(f"{controller} needs --models DIR with {hull}.yaml")
    model = vehicle_model.load(models / f"{hull}.yaml")
    for factor in (0.5, 1.5):
        if controller.endswith(f"x{factor:g}"):
            return model.scaled(factor)
    return model


def model_digest(controller: str, hull: str, models: Path | None) -> str | None:
    """A hash of the model file a flight of ``controller`` reads from ``models`` (None if it reads
    none): part of a record's key beside the code version, so a refitted model is flown again."""
    if controller in ("paper", "rovlib, no model", "rovlib, simulator's parameters") \
            or models is None:
        return None
    return hashlib.sha256((models / f"{hull}.yaml").read_bytes()).hexdigest()[:16]


def metrics(log) -> dict:
    t = np.asarray(log["t"], float)
    late = t > SETTLE_S
    heading = (np.asarray(log["heading_setpoint_deg"]) - np.asarray(log["heading_deg"]) + 180) \
        % 360 - 180
    surge = np.asarray(log["surge_m_s"]) - np.asarray(log["surge_setpoint_m_s"])
    distance = np.asarray(log["distance_m"]) - np.asarray(log["distance_setpoint_m"])
    return dict(heading_rms_deg=float(np.sqrt(np.mean(heading[late] ** 2))),
                surge_mean_mm_s=float(1e3 * surge[late].mean()),
                surge_rms_mm_s=float(1e3 * np.sqrt(np.mean(surge[late] ** 2))),
                distance_rms_mm=float(1e3 * np.sqrt(np.mean(distance[late] ** 2))),
                valid=float(log.summary.get("vision_valid_fraction", 1.0)),
                loops=len(log))


def fly(hull: str, controller: str, seed: int, models: Path | None) -> dict:
    settings = loop_settings.LoopSettings(vehicle=hull, seed=seed,
                                 controller="paper" if controller == "paper" else "rovlib",
                                 model=model_for(controller, hull, models))
    record = {"hull": hull, "controller": controller, "seed": seed}
    try:
        log = loop.run(missions.scenario("constant-heading", SPEED_M_S), DURATION_S, settings)
    except Exception as exc:  # a vehicle flown out of the water ends the run: that is a result
        return {**record, "failed": str(exc).splitlines()[0]}
    return {**record, **metrics(log)}


def report(records: list[dict], hulls, seeds) -> str:
    lines = ["| hull | controller | heading RMS ° | surge mean mm/s | surge RMS mm/s | "
             "distance RMS mm | valid | flights |", "|---|---|---|---|---|---|---|---|"]
    for hull in hulls:
        for controller in CONTROLLERS:
            rows = [r for r in records if r["hull"] == hull and r["controller"] == controller
                    and r["seed"] in seeds]
            if not rows:
                continue
            failed = [r for r in rows if "failed" in r]
            good = [r for r in rows if "failed" not in r]

            def cell(key, digits):
                values = np.array([r[key] for r in good])
                if not len(values):
                    return "–"
                return (f"{np.median(values):.{digits}f} ({values.min():.{digits}f}–"
                        f"{values.max():.{digits}f})")
            note = f"{len(good)}" + (f", {len(failed)} failed: {failed[0]['failed']}"
                                     if failed else "")
            lines.append(f"| {hull} | {controller} | {cell('heading_rms_deg', 2)} | "
                         f"{cell('surge_mean_mm_s', 2)} | {cell('surge_rms_mm_s', 2)} | "
                         f"{cell('distance_rms_mm', 1)} | {cell('valid', 3)} | {note} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--seeds", type=cli.seeds, default="1,2,3")
    parser.add_argument("--hulls", default="bluerov2,videoray")
    parser.add_argument("--controllers", default=";".join(CONTROLLERS),
                        help="separated by ';', from: " + "; ".join(CONTROLLERS))
    parser.add_argument("--models", type=cli.folder,
                        help="folder with <hull>.yaml identified models")
    parser.add_argument("--out", type=cli.records_file,
                        default=Path("build/hull_transfer.jsonl"))
    parser.add_argument("--md", type=cli.output_file, help="also write the table here")
    parser.add_argument("--jobs", type=cli.count, default=1)
    args = parser.parse_args(argv)
    seeds = args.seeds
    hulls = [h.strip() for h in args.hulls.split(",") if h.strip()]
    if not hulls or set(hulls) - set(PARAMETER_SETS):
        parser.error(f"--hulls: comma-separated, of {', '.join(PARAMETER_SETS)}")
    wanted = [c.strip() for c in args.controllers.split(";") if c.strip()]
    unknown = set(wanted) - set(CONTROLLERS)
    if unknown:
        parser.error(f"unknown controller {sorted(unknown)[0]!r}")
    code = stamps.version()  # the workers run this checkout's code too
    done = []
    if args.out.exists():
        kept = [json.loads(line) for line in args.out.read_text().splitlines() if line.strip()]
        done = [r for r in kept if r.get("code") == code and r.get("model") ==
                model_digest(r["controller"], r["hull"], args.models)]
        if len(done) < len(kept):
            cli.write_atomic(args.out, "".join(json.dumps(r) + "\n" for r in done))
            print(f"{args.out}: {len(kept) - len(done)} records of other code than {code} or "
                  f"of another model file dropped (flown again)", file=sys.stderr)
    have = {(r["hull"], r["controller"], r["seed"]) for r in done}
    todo = [(h, c, s) for h in hulls for c in wanted for s in seeds if (h, c, s) not in have]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("a") as out:
        for record in Parallel(n_jobs=args.jobs, return_as="generator")(
                delayed(fly)(h, c, s, args.models) for h, c, s in todo):
            record = {**record, "code": code,
                      "model": model_digest(record["controller"], record["hull"], args.models)}
            out.write(json.dumps(record) + "\n")
            out.flush()
            done.append(record)
            print(record, file=sys.stderr)
    table = report(done, hulls, seeds)
    print(table)
    if args.md:
        shown = [r for r in done if r["hull"] in hulls and r["seed"] in seeds]
        write_page(args.md, table, stamps.shared(r.get("code", "") for r in shown))
    return 0


def write_page(path: Path, table: str, code: str) -> None:
    """The table and the code version of its flights into the page at ``path``: between its
    ``BEGIN`` and ``END`` lines if it has them (the prose around stays), else as the page."""
    body = f"{stamps.markdown(code)}\n\n{table}"
    text = path.read_text() if path.exists() else ""
    if text.count(BEGIN) == 1 and text.count(END) == 1:
        head, rest = text.split(BEGIN)
        _, tail = rest.split(END)
        cli.write_atomic(path, f"{head}{BEGIN}\n{body}\n{END}{tail}")
    else:
        cli.write_atomic(path, body + "\n")


if __name__ == "__main__":
    sys.exit(cli.run(main))
