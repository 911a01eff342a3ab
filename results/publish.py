"""Write the campaign part of results/README.md from a flights file (``rovlib experiment --flights``).

    python results/publish.py results/flights.csv [--readme results/README.md] [--tables results/tables.csv]

Replaces what lies between ``<!-- campaign:begin -->`` and ``<!-- campaign:end -->`` in the README
with: the seeds flown per column and table, Tables 2–5 side by side (mean ± 95 % half-width, the
paper's value in brackets), the paired differences of the comparisons the text relies on, and
Table 6 from the same flights; and writes the table rows (``experiments.aggregate``, the columns of
``rovlib experiment --out``) to ``--tables``. Every number is computed here from the flights file; nothing is
typed. The flights must all come from one code version (the ``code`` column), which is printed
in the page. The README is rewritten through a temporary file, so a failed run leaves it as it
was.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import tempfile
from pathlib import Path

from rovlib.core import tables
from rovlib.studies import experiments

BEGIN, END = "<!-- campaign:begin -->", "<!-- campaign:end -->"
# (first, second, why the text compares them)
COMPARISONS = (
    ("stereo-descriptor", "laser", "the paper's method against SLAM lasers' analogue, same front end"),
    ("stereo-descriptor", "stereo-vo", "against SLAM stereo's analogue, same front end"),
    ("stereo-descriptor", "imu", "against SLAM IMU's analogue, same front end"),
    ("stereo-fast", "stereo-paper", "rovlib's KLT front end against the paper's configuration"),
    ("stereo-descriptor", "stereo-paper", "the descriptor front end against the paper's configuration"),
    ("stereo-fast", "laser", "rovlib's default against SLAM lasers' analogue"),
)


def seeds_markdown(flights: list[dict]) -> str:
    columns = list(dict.fromkeys(f["column"] for f in flights))
    lines = ["| column | " + " | ".join(f"Table {t}" for t in experiments.TABLES) + " |",
             "|---|" + "---|" * len(experiments.TABLES)]
    for c in columns:
        cells = []
        for rows in experiments.TABLES.values():
            per_row = []
            for r in rows:
                per_row.append(sorted(int(f["seed"]) for f in flights if f["column"] == c
                                      and f["scenario"] == r.scenario
                                      and float(f["speed_m_s"]) == r.speed))
            per_row = [p for p in per_row if p]
            if not per_row:
                cells.append("–")
                continue
            fewest = min(per_row, key=len)
            cells.append(", ".join(map(str, fewest)) + ("" if all(p == fewest for p in per_row)
                                                        else " (some rows more)"))
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def verdict_counts(differences: list[dict]) -> tuple[int, int, int, int]:
    """(lower, higher, within the spread) over the rows with at least two paired seeds, and the
    number of rows with one seed (no interval, so no verdict)."""
    paired = [d for d in differences if d["seeds"] > 1]
    lower = sum(d["significant"] and d["difference"] < 0 for d in paired)
    higher = sum(d["significant"] and d["difference"] > 0 for d in paired)
    return lower, higher, len(paired) - lower - higher, len(differences) - len(paired)


def campaign_markdown(flights: list[dict]) -> str:
    codes = sorted({f["code"] for f in flights})
    if len(codes) != 1:
        raise SystemExit(f"the flights come from {len(codes)} code versions ({', '.join(codes)}); "
                         "publish one campaign at a time")
    rows = experiments.aggregate(flights)
    parts = [f"{len(flights)} flights, code version `{codes[0]}` (`rovlib.studies.cache.code_version`).",
             "", "Seeds flown per column and table (a cell averages exactly these):", "",
             seeds_markdown(flights), "", experiments.side_by_side(rows), "",
             "### Paired differences (same seed = same world; negative: the first column has the "
             "lower IAE)", "",
             "A difference counts only where its 95 % interval (Student's t over the paired seeds) "
             "excludes zero.", ""]
    for first, second, why in COMPARISONS:
        differences = experiments.compare_columns(flights, first, second)
        if not differences:
            continue
        lower, higher, within, single = verdict_counts(differences)
        parts += [f"#### {first} − {second} ({why}): {first} lower beyond the spread in {lower} of "
                  f"{lower + higher + within} rows with paired seeds, higher in {higher}, within the "
                  f"spread in {within}" + (f"; {single} rows with one seed" if single else ""), "",
                  experiments.comparison_markdown(differences), ""]
    parts += ["### Table 6, the loop's own time per column (same flights)", "",
              "Mean over every loop of every flight, the median of the flights' medians and the worst "
              "flight's p99 (vision + filters + controllers; rendering excluded). The machine was "
              "shared, so compare ratios between columns, not values.", "",
              experiments.table6_markdown(experiments.loop_times(flights))]
    return "\n".join(parts)


def replace_section(page: Path, begin: str, end: str, body) -> None:
    """Put ``body()`` between the page's one ``begin`` and one ``end`` line, through a temporary
    file: when the markers are missing or ``body`` fails, the page is left as it was."""
    text = page.read_text()
    if text.count(begin) != 1 or text.count(end) != 1:
        raise SystemExit(f"{page} needs one {begin} and one {end} line")
    head, rest = text.split(begin)
    _, tail = rest.split(end)
    new = f"{head}{begin}\n{body()}\n{end}{tail}"
    handle, temporary = tempfile.mkstemp(dir=page.parent, suffix=".md.partial")
    with os.fdopen(handle, "w") as out:
        out.write(new)
    os.replace(temporary, page)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("flights")
    parser.add_argument("--readme", default=str(Path(__file__).with_name("README.md")))
    parser.add_argument("--tables", default=str(Path(__file__).with_name("tables.csv")))
    args = parser.parse_args(argv)
    with open(args.flights, newline="") as f:
        # an empty cell is a number the flight does not have (the peer's CPU time of rovlib's own
        # columns; a file from code before a column existed): NaN, as the campaign reads it
        flights = [{k: ("nan" if v == "" and k != "duration_s" else v) for k, v in row.items()}
                   for row in csv.DictReader(f)]
    if not flights:
        raise SystemExit(f"{args.flights} holds no flights")
    readme = Path(args.readme)
    replace_section(readme, BEGIN, END, lambda: campaign_markdown(flights))
    tables.write_csv(experiments.aggregate(flights), args.tables, experiments.CSV_COLUMNS)
    print(f"wrote {readme} and {args.tables} from {len(flights)} flights")
    return 0


if __name__ == "__main__":
    sys.exit(main())
