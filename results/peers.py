"""Write the real ORB-SLAM3 section of results/orbslam3.md: the three real set-ups beside rovlib's columns.

    python results/peers.py [--page results/orbslam3.md]

Reads seed 0 of rovlib's six columns from ``flights.csv`` (the campaign), ``orbslam3-stereo`` from
``flights_orbslam3.csv`` and the two monocular columns from ``flights_orbslam3_mono.csv``, with the
monocular flights' run summaries (``flights_orbslam3_mono_summaries.json``: the initialisation
phase's length), and replaces what lies between ``<!-- peers:begin -->`` and ``<!-- peers:end -->``
with: Tables 2–5 as their 9 flights for every column (seed 0; the paper's value of the column's
paper method in brackets where it scored that IAE), each peer flight's valid share and initialisation, where the paper's ranking (its stereo
method below each SLAM set-up) holds against the real set-up, and Table 6 from the same flights.
Every number is computed here; each flights file must come from one code version, which the page
names. The page is rewritten through a temporary file, so a failed run leaves it as it was.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from rovlib.studies import comparison_columns, experiments, stamps, verdicts

sys.path.insert(0, str(Path(__file__).resolve().parent))
from publish import replace_section  # noqa: E402  (results/publish.py, a script beside this one)

HERE = Path(__file__).resolve().parent
BEGIN, END = "<!-- peers:begin -->", "<!-- peers:end -->"
SOURCES = (("flights.csv", None), ("flights_orbslam3.csv", ("orbslam3-stereo",)),
           ("flights_orbslam3_mono.csv", ("orbslam3-mono-laser", "orbslam3-mono-imu")))
PEERS = ("orbslam3-stereo", "orbslam3-mono-laser", "orbslam3-mono-imu")
# ORB-SLAM3 is not deterministic: one seed flown twice differed by 3-8 % in IAE
# (results/orbslam3.md), so a smaller difference from one seed is no ranking
TIE = 0.08


def read(path: Path, columns=None) -> list[dict]:
    with open(path, newline="") as f:
        flights = [{k: ("nan" if v == "" and k != "duration_s" else v) for k, v in row.items()}
                   for row in csv.DictReader(f)]
    flights = [f for f in flights if int(f["seed"]) == 0 and (columns is None or f["column"] in
                                                              columns)]
    codes = sorted({f["code"] for f in flights})
    if len(codes) > 1:
        raise SystemExit(f"{path.name} mixes {len(codes)} code versions ({', '.join(codes)})")
    return flights


def ranking_markdown(flights: list[dict]) -> str:
    """Per real set-up and IAE: the flights where the paper's stereo method (its own
    configuration, ``stereo-paper``) has the lower IAE, the higher, or within ``TIE``."""
    lines = [f"| real set-up (paper's name) | IAE | stereo-paper lower | higher | within "
             f"{100 * TIE:.0f} % | flights |", "|---|---|---|---|---|---|"]
    for peer in PEERS:
        ranking = verdicts.one_seed_ranking(flights, "stereo-paper", peer, TIE)
        paper = experiments.PAPER_NAMES[comparison_columns.COLUMNS[peer].paper]
        for quantity in experiments.QUANTITIES:
            n = ranking[quantity]
            lines.append(f"| {peer} ({paper}) | {quantity} | {n['lower']} | {n['higher']} | "
                         f"{n['within']} | {n['flights']} |")
    return "\n".join(lines)


def peer_flights_markdown(flights: list[dict], summaries: dict) -> str:
    lines = ["| column | scenario | speed [m/s] | valid share | initialisation [s] | bottom contacts |",
             "|---|---|---|---|---|---|"]
    for f in flights:
        if f["column"] not in PEERS:
            continue
        summary = summaries.get(f"{f['column']} {f['scenario']} {float(f['speed_m_s']):g}", {})
        start = summary.get("initialisation_s")
        started = "–" if start is None else \
            f"{start:.1f}" + ("" if summary.get("initialised") else " (not initialised)")
        lines.append(f"| {f['column']} | {f['scenario']} | {float(f['speed_m_s']):g} | "
                     f"{100 * float(f['vision_valid_fraction']):.1f} % | {started} | "
                     f"{int(float(f['bottom_contacts']))} |")
    return "\n".join(lines)


def page_markdown(folder: Path = HERE) -> str:
    flights, codes = [], []
    for name, columns in SOURCES:
        part = read(folder / name, columns)
        flights += part
        codes.append(f"`{name}`: {len(part)} seed-0 flights, code "
                     f"`{part[0]['code'] if part else '–'}`")
    summaries_path = folder / "flights_orbslam3_mono_summaries.json"
    summaries = stamps.unstamp(json.loads(summaries_path.read_text())) \
        if summaries_path.exists() else {}
    times = experiments.loop_times(flights)
    return "\n".join([
        "Seed 0 of every column, full length; " + "; ".join(codes) + ".", "",
        verdicts.side_by_side(flights), "",
        "### The real set-ups' flights", "",
        "Valid share: loops with a valid velocity. Initialisation: the open-loop phase before the "
        "run that the monocular set-ups need (docs/design.md, § Methods: the real ORB-SLAM3 monocular).", "",
        peer_flights_markdown(flights, summaries), "",
        "### Does the paper's ranking hold against the real ORB-SLAM3?", "",
        "The paper has its stereo method ahead of every SLAM set-up in every row. Here, IAE by "
        "IAE: the flights where `stereo-paper` (the paper's configuration) has the lower IAE than "
        f"the real set-up, the higher, or within {100 * TIE:.0f} % (ORB-SLAM3's own run-to-run "
        "spread; one seed, so no test).", "",
        ranking_markdown(flights), "",
        "### Table 6 from the same flights", "",
        "The flights were flown on a shared machine (other flights and tests beside them): compare "
        "ratios between columns. A monocular peer tracks four frames per loop; their wall time is "
        "in its loop time and their CPU in its peer CPU per loop.", "",
        experiments.table6_markdown(times)])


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
    if args.summaries_from:
        target = HERE / "flights_orbslam3_mono_summaries.json"
        target.write_text(json.dumps(summaries_from(Path(args.summaries_from)), indent=1) + "\n")
    page = Path(args.page)
    replace_section(page, BEGIN, END, lambda: page_markdown(page.parent))
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
