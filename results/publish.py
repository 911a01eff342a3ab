"""Write the campaign part of results/README.md from a flights file (``rovlib experiment --flights``).

    python results/publish.py results/flights.csv [--readme results/README.md] [--tables results/tables.csv]

Replaces what lies between ``<!-- campaign:begin -->`` and ``<!-- campaign:end -->`` in the README
with: the seeds flown per column and table, Tables 2–5 as the 9 flights they are, one row per
flight and one table per IAE (mean ± 95 % half-width, the paper's value in brackets where it
scored it, each column against the paper's configuration by a Holm-adjusted paired test:
``rovlib.studies.verdicts``), the sentences those tests give (the paper's key claim first), every
comparison with its p-values, and Table 6 (CPU time per loop, wall time beside it) from the same
flights; and writes the flight rows (``experiments.flight_table``, the columns of ``rovlib
experiment --out``) to ``--tables``. Every number and every sentence is computed here from the
flights file; nothing is typed. The flights must all come from one code version (the ``code``
column), which is printed in the page. The README is rewritten through a temporary file, so a
failed run leaves it as it was.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import tempfile
from pathlib import Path

from rovlib.core import tables
from rovlib.studies import experiments, verdicts

BEGIN, END = "<!-- campaign:begin -->", "<!-- campaign:end -->"


def seeds_markdown(flights: list[dict]) -> str:
    """Per column and table: the seeds of its fewest-seeded flight, and whether others have more."""
    flights = experiments.unique_flights(flights)
    columns = list(dict.fromkeys(f["column"] for f in flights))
    lines = ["| column | " + " | ".join(f"Table {t}" for t in experiments.TABLES) + " |",
             "|---|" + "---|" * len(experiments.TABLES)]
    for c in columns:
        cells = []
        for table in experiments.TABLES:
            per_flight = []
            for spec in experiments.flights_of((table,)):
                per_flight.append(sorted(int(f["seed"]) for f in flights if f["column"] == c
                                         and f["scenario"] == spec.scenario
                                         and float(f["speed_m_s"]) == spec.speed))
            per_flight = [p for p in per_flight if p]
            if not per_flight:
                cells.append("–")
                continue
            fewest = min(per_flight, key=len)
            cells.append(", ".join(map(str, fewest)) + ("" if all(p == fewest for p in per_flight)
                                                        else " (some flights more)"))
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def comparisons_markdown(flights: list[dict]) -> str:
    """Every comparison of the page, family by family, each in a folded block."""
    columns = list(dict.fromkeys(f["column"] for f in flights))
    reference = verdicts.reference_of(columns)
    families = [(f"{q} IAE: every column against {reference}",
                 verdicts.table_family(flights, q, reference, columns))
                for q in experiments.QUANTITIES]
    first = verdicts.KEY_CLAIM[0]
    families += [(f"{first} against {second}: {verdicts.claim_name(second)}",
                  verdicts.claim_family(flights, first, second))
                 for second in verdicts.SLAM_ANALOGUES if {first, second} <= set(columns)]
    parts = []
    for title, family in families:
        if family:
            parts += [f"<details><summary>{title} ({family[0]['m']} tests in the family)</summary>",
                      "", verdicts.comparison_markdown(family), "", "</details>", ""]
    return "\n".join(parts)


def campaign_markdown(flights: list[dict]) -> str:
    codes = sorted({f["code"] for f in flights})
    if len(codes) != 1:
        raise SystemExit(f"the flights come from {len(codes)} code versions ({', '.join(codes)}); "
                         "publish one campaign at a time")
    unique = experiments.unique_flights(flights)
    times = experiments.loop_times(flights)
    cpu_missing = [m for m, t in times.items() if t["cpu_ms"] != t["cpu_ms"]]
    parts = [f"{len(unique)} flights ({len(flights)} rows in the file), code version `{codes[0]}` "
             "(`rovlib.studies.cache.code_version`).",
             "", "Seeds flown per column and table (a cell averages exactly these):", "",
             seeds_markdown(flights), "", "### Tables 2–5 as the flights they are", "",
             verdicts.side_by_side(flights), "",
             "### What the flights show", "",
             "Generated from the tests below (`rovlib.studies.verdicts`): a paired t-test on log "
             "IAE over the seeds, flight by flight, Holm-adjusted within its family (each IAE's "
             "comparisons against the paper's configuration; each claim's comparisons over every "
             "IAE of every flight). *Not shown to differ* means that: no evidence either way at "
             "this number of seeds, not evidence of equality.", "",
             "\n".join(verdicts.sentences(flights)), "",
             "### Every comparison", "",
             "Ratio: the geometric mean of the first column's IAE over the second's, over the "
             "paired seeds; p: the paired t-test's; Holm-adjusted p: over the family named.", "",
             comparisons_markdown(flights),
             "### Table 6, the loop's own time per column (same flights)", "",
             "CPU time per loop first: the process time of the loop's own work (vision + filters "
             "+ controllers; rendering excluded) and, for an ORB-SLAM3 column, the peer "
             "process's; then the wall time per loop, which grows when other work shares the "
             "cores (the machine was shared: compare ratios between columns, not values)."
             + (f" CPU time was not measured by the code that flew {', '.join(cpu_missing)} "
                "(\"–\")." if cpu_missing else ""), "",
             experiments.table6_markdown(times)]
    return "\n".join(parts)


def section(page: Path, begin: str, end: str) -> str:
    """What the page holds between its one ``begin`` and one ``end`` line now."""
    text = page.read_text()
    if text.count(begin) != 1 or text.count(end) != 1:
        raise SystemExit(f"{page} needs one {begin} and one {end} line")
    return text.split(begin, 1)[1].split(end, 1)[0].strip("\n")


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
    try:
        with os.fdopen(handle, "w") as out:
            out.write(new)
        os.chmod(temporary, 0o644)  # mkstemp's 0600 would keep the page from the others
        os.replace(temporary, page)
    except BaseException:  # the old page stays, and no .partial beside it
        os.unlink(temporary)
        raise


def sections_main(argv, description: str, default_page: Path, sections, source: str,
                  script: str) -> int:
    """The command line of a script that writes blocks of a page: ``--readme PAGE`` (default
    ``default_page``) and ``--check``. ``sections``: (begin, end, body) for each block, ``body()``
    its text now; ``source`` names what they are written from, ``script`` the script's path."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--readme", default=str(default_page))
    parser.add_argument("--check", action="store_true",
                        help=f"only say whether the page's blocks equal what {source} give")
    args = parser.parse_args(argv)
    page = Path(args.readme)
    if not page.is_file():
        parser.error(f"--readme {page} does not exist (its blocks are replaced in place)")
    if args.check:
        same = all(section(page, begin, end) == body() for begin, end, body in sections)
        print(f"{page}: {'up to date' if same else f'differs from {source}; run python {script}'}")
        return 0 if same else 1
    for begin, end, body in sections:
        replace_section(page, begin, end, body)
    print(f"wrote {page}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("flights")
    parser.add_argument("--readme", default=str(Path(__file__).with_name("README.md")))
    parser.add_argument("--tables", default=str(Path(__file__).with_name("tables.csv")))
    args = parser.parse_args(argv)
    for path, what in ((args.flights, "flights file"), (args.readme, "--readme")):
        if not Path(path).is_file():
            parser.error(f"{what} {path} does not exist")
    if not Path(args.tables).resolve().parent.is_dir():
        parser.error(f"folder {Path(args.tables).parent} for --tables does not exist")
    with open(args.flights, newline="") as f:
        # an empty cell is a number the flight does not have (the peer's CPU time of rovlib's own
        # columns; a file from code before a column existed): NaN, as the campaign reads it
        flights = [{k: ("nan" if v == "" and k != "duration_s" else v) for k, v in row.items()}
                   for row in csv.DictReader(f)]
    if not flights:
        raise SystemExit(f"{args.flights} holds no flights")
    readme = Path(args.readme)
    replace_section(readme, BEGIN, END, lambda: campaign_markdown(flights))
    tables.write_csv(experiments.flight_table(flights), args.tables, experiments.TABLE_COLUMNS)
    print(f"wrote {readme} and {args.tables} from {len(flights)} flights")
    return 0


if __name__ == "__main__":
    sys.exit(main())
