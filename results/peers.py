"""Write the real ORB-SLAM3 section of results/orbslam3.md: the three real set-ups beside rovlib's columns.

    python results/peers.py [--page results/orbslam3.md] [--summaries-from LOG_DIR]

Reads rovlib's six columns from ``flights.csv`` (the campaign), ``orbslam3-stereo`` from
``flights_orbslam3.csv`` and the two monocular columns from ``flights_orbslam3_mono.csv``, with the
monocular flights' run summaries (``flights_orbslam3_mono_summaries.json``: seed 0's
initialisation phase), and replaces what lies between ``<!-- peers:begin -->`` and
``<!-- peers:end -->`` with: Tables 2–5 as their 9 flights for every column over the seeds the
real set-ups flew (``paired``: every column on the same worlds; the paper's value of the column's
paper method in brackets where it scored that IAE), the paper's claim against each real set-up as
a family of paired tests (``claim_rows``), each real set-up's flights (valid share, initialisation,
bottom contacts), and Table 6 from the same flights. Every number is computed here; each flights
file must come from one code version, which the page names. The page is rewritten through a
temporary file, so a failed run leaves it as it was.

ORB-SLAM3 is not deterministic (its threads): one seed flown twice differs by a few per cent in
IAE. Over the seeds that spread is part of the seeds' spread, which the paired t-test on log IAE
weighs (``rovlib.studies.verdicts``), so no tolerance of its own is needed.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from rovlib.studies import experiments, stamps, verdicts

sys.path.insert(0, str(Path(__file__).resolve().parent))
from campaign import write_json  # noqa: E402  (results/campaign.py and publish.py, scripts beside this one)
from publish import replace_section  # noqa: E402

HERE = Path(__file__).resolve().parent
BEGIN, END = "<!-- peers:begin -->", "<!-- peers:end -->"
SOURCES = (("flights.csv", None), ("flights_orbslam3.csv", ("orbslam3-stereo",)),
           ("flights_orbslam3_mono.csv", ("orbslam3-mono-laser", "orbslam3-mono-imu")))
PEERS = ("orbslam3-stereo", "orbslam3-mono-laser", "orbslam3-mono-imu")
# who is held against each real set-up: the paper's configuration (the paper's claim) and
# rovlib's default front end
CHALLENGERS = ("stereo-paper", "stereo-fast")


def read(path: Path, columns=None) -> list[dict]:
    """Every flight of ``columns`` (default all) in the flights file, all seeds; a file of more
    than one code version is refused (SystemExit naming them)."""
    with open(path, newline="") as f:
        flights = [{k: ("nan" if v == "" and k != "duration_s" else v) for k, v in row.items()}
                   for row in csv.DictReader(f)]
    flights = [f for f in flights if columns is None or f["column"] in columns]
    codes = sorted({f["code"] for f in flights})
    if len(codes) > 1:
        raise SystemExit(f"{path.name} mixes {len(codes)} code versions ({', '.join(codes)})")
    return flights


def peer_seeds(flights: list[dict]) -> list[int]:
    """The seeds any real set-up in ``flights`` flew: rovlib's columns are taken at these, and
    each comparison pairs the seeds both of its columns flew (``verdicts.compare``)."""
    return sorted({int(f["seed"]) for f in flights if f["column"] in PEERS})


def paired(folder: Path = HERE) -> tuple[list[dict], list[str]]:
    """Every column's flights (``SOURCES``) at the seeds the real set-ups flew, so that each
    comparison pairs the same worlds; and one line per file naming its flights and code."""
    everything, notes = [], []
    for name, columns in SOURCES:
        part = read(folder / name, columns)
        everything.append(part)
        seeds = sorted({int(f["seed"]) for f in part})
        notes.append(f"`{name}`: {len(part)} flights, {seeds_text(seeds)}, code "
                     f"`{part[0]['code'] if part else '–'}`")
    flights = [f for part in everything for f in part]
    keep = set(peer_seeds(flights))
    return [f for f in flights if int(f["seed"]) in keep], notes


def seeds_text(seeds: list[int]) -> str:
    """"seed 0", "seeds 0–2", "seeds 0, 3"."""
    if len(seeds) < 2:
        return f"seed {seeds[0]}" if seeds else "no seed"
    run = seeds == list(range(seeds[0], seeds[-1] + 1))
    return f"seeds {seeds[0]}–{seeds[-1]}" if run else "seeds " + ", ".join(map(str, seeds))


def claim_rows(flights: list[dict]) -> list[dict]:
    """For each challenger (``CHALLENGERS``) against each real set-up: one family of paired
    tests, every IAE of every flight (``verdicts.claim_family``, Holm over the family), and its
    counts per IAE and in all (``verdicts.counts``)."""
    columns = {f["column"] for f in flights}
    out = []
    for first in CHALLENGERS:
        for peer in PEERS:
            if first not in columns or peer not in columns:
                continue
            family = verdicts.claim_family(flights, first, peer)
            for quantity in (*experiments.QUANTITIES, "all"):
                mine = family if quantity == "all" else [c for c in family
                                                         if c["quantity"] == quantity]
                out.append({"first": first, "second": peer, "quantity": quantity,
                            **verdicts.counts(mine)})
    return out


def claim_markdown(rows: list[dict]) -> str:
    lines = ["| first | against | IAE | flights tested | first lower (shown) | first higher "
             "(shown) | not shown to differ | one seed: no test |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        name = "**all three**" if r["quantity"] == "all" else r["quantity"]
        lines.append(f"| {r['first']} | {r['second']} | {name} | {r['tested']} | {r['lower']} "
                     f"({r['lower_shown']}) | {r['higher']} ({r['higher_shown']}) | "
                     f"{r['not_shown']} | {r['one_seed']} |")
    return "\n".join(lines)


def claim_sentences(rows: list[dict]) -> list[str]:
    """One bullet per family, from its counts: what is shown either way, and what is not."""
    out = []
    for r in (r for r in rows if r["quantity"] == "all"):
        if not r["tested"]:
            out.append(f"* {r['first']} against {r['second']}: one seed a flight, no test.")
            continue
        out.append(f"* {r['first']} against {r['second']} ({r['tested']} paired tests, Holm): "
                   f"{r['first']}'s IAE shown lower in {r['lower_shown']}, shown higher in "
                   f"{r['higher_shown']}, not shown to differ in {r['not_shown']}.")
    return out


def peer_flights_markdown(flights: list[dict], summaries: dict) -> str:
    """Per real set-up and flight, over its seeds: the valid share (lowest, highest), the bottom
    contacts, and seed 0's initialisation phase (the only seed whose log the campaign keeps)."""
    lines = ["| column | scenario | speed [m/s] | seeds | valid share, lowest–highest | "
             "initialisation, seed 0 [s] | bottom contacts |", "|---|---|---|---|---|---|---|"]
    unique = experiments.unique_flights(flights)
    for peer in PEERS:
        for spec in experiments.FLIGHTS:
            runs = [f for f in unique if f["column"] == peer and f["scenario"] == spec.scenario
                    and float(f["speed_m_s"]) == spec.speed]
            if not runs:
                continue
            valid = [100 * float(f["vision_valid_fraction"]) for f in runs]
            summary = summaries.get(f"{peer} {spec.scenario} {spec.speed:g}", {})
            start = summary.get("initialisation_s")
            started = "–" if start is None else \
                f"{start:.1f}" + ("" if summary.get("initialised") else " (not initialised)")
            lines.append(f"| {peer} | {spec.scenario} | {spec.speed:g} | {len(runs)} | "
                         f"{min(valid):.1f}–{max(valid):.1f} % | {started} | "
                         f"{int(sum(float(f['bottom_contacts']) for f in runs))} |")
    return "\n".join(lines)


def summaries(folder: Path = HERE) -> dict:
    path = folder / "flights_orbslam3_mono_summaries.json"
    return stamps.unstamp(json.loads(path.read_text())) if path.exists() else {}


def page_markdown(folder: Path = HERE) -> str:
    flights, notes = paired(folder)
    seeds = peer_seeds(flights)
    rows = claim_rows(flights)
    return "\n".join([
        "; ".join(notes) + f". Every column below at {seeds_text(seeds)}, the seeds the real "
        "set-ups flew: each comparison pairs the seeds both of its columns flew, the same worlds; "
        "every flight at its full length.", "",
        verdicts.side_by_side(flights), "",
        "### Does the paper's ranking hold against the real ORB-SLAM3?", "",
        "The paper has its stereo method ahead of every SLAM set-up in every row. Here, the "
        "paper's configuration (`stereo-paper`) and rovlib's default (`stereo-fast`) against each "
        "real set-up: one family per pair, every IAE of every flight, a paired t-test on log IAE "
        "over the seeds, Holm-adjusted over the family (`rovlib.studies.verdicts`). Counts are "
        "of flights; in brackets, those shown (Holm-adjusted p < 0.05). With three seeds a test "
        "has two degrees of freedom, so only a large, consistent difference is shown; \"not shown "
        "to differ\" is no evidence either way.", "",
        claim_markdown(rows), "", *claim_sentences(rows), "",
        "### The real set-ups' flights", "",
        "Valid share: loops with a valid velocity, lowest and highest over the seeds. "
        "Initialisation: the open-loop phase before the run that the monocular set-ups need "
        "(docs/design.md, § Methods: the real ORB-SLAM3 monocular).", "",
        peer_flights_markdown(flights, summaries(folder)), "",
        "### Table 6 from the same flights", "",
        f"{flown_at_a_time(folder)} On a shared machine compare CPU time per loop, not wall "
        "time. A monocular set-up tracks four frames "
        "per loop (20 frames/s, the loop at 5 Hz): their CPU is in its peer CPU per loop.", "",
        experiments.table6_markdown(experiments.loop_times(flights))])


# campaign.json's steps, as the page names them
STEP_NAMES = {"rovlib": "rovlib's columns", "orbslam3-stereo": "ORB-SLAM3 stereo",
              "orbslam3-mono": "the monocular set-ups"}


def flown_at_a_time(folder: Path) -> str:
    """How many flights each step of the campaign flew at a time (``campaign.json``'s ``jobs``,
    as ``results/campaign.py`` records them): a flight's CPU per loop depends on it."""
    path = folder / "campaign.json"
    times = json.loads(path.read_text()).get("times", {}) if path.exists() else {}
    said = [f"{STEP_NAMES.get(step, step)} {' or '.join(map(str, spent['jobs']))} at a time"
            for step, spent in times.items() if spent.get("jobs")]
    alike = len({tuple(spent["jobs"]) for spent in times.values() if spent.get("jobs")}) == 1
    if not said:  # a campaign.json from before the jobs were recorded: the defaults it flew with
        said, alike = ["not recorded in campaign.json; results/campaign.py then flew rovlib's "
                       "columns 2 at a time and each real set-up 1 (its defaults)"], False
    text = "Flights flown side by side: " + ", ".join(said) + "."
    if not alike:
        text += (" A flight's CPU per loop depends on it: Table 3's monocular flights of seed 0 "
                 "took 15–41 % more peer CPU a loop flown one at a time than two at a time "
                 "(docs/reproducing.md, \"How long it takes\"), so CPU per loop compares only "
                 "columns flown alike.")
    return text


def summaries_from(log_dir: Path) -> dict:
    """The run summaries of the seed-0 logs a campaign kept (``FLIGHTS_logs/``, one ``.npz`` per
    flight, named by its key: scenario, speed, column, seed, duration, code), stamped with the
    code version of those flights (``stamps.shared``: the summaries are as fresh as they are)."""
    out, codes = {}, []
    for path in sorted(log_dir.glob("*.npz")):
        scenario, speed, column, seed, *_, code = path.stem.split("_")
        if seed == "0":
            codes.append(code)
            with np.load(path) as data:
                summary = json.loads(str(data["summary"]))
            keep = ("initialisation_s", "initialised", "peer_frames", "peer_lost_frames",
                    "peer_failure", "vision_valid_fraction", "safe_loops")
            out[f"{column} {scenario} {float(speed):g}"] = {k: summary[k] for k in keep
                                                             if k in summary}
    return stamps.stamp(out, stamps.shared(codes))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--page", default=str(HERE / "orbslam3.md"))
    parser.add_argument("--summaries-from", metavar="LOG_DIR",
                        help="first write flights_orbslam3_mono_summaries.json from the logs the "
                             "monocular campaign kept")
    args = parser.parse_args(argv)
    page = Path(args.page)
    if not page.is_file():
        parser.error(f"--page {page} does not exist (its generated block is replaced in place)")
    if args.summaries_from:
        summaries = summaries_from(Path(args.summaries_from))
        if not stamps.unstamp(summaries):  # an empty file would replace the published one
            parser.error(f"--summaries-from {args.summaries_from} holds no seed-0 flight log "
                         "(*.npz)")
        write_json(page.parent / "flights_orbslam3_mono_summaries.json", summaries)
    replace_section(page, BEGIN, END, lambda: page_markdown(page.parent))
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
