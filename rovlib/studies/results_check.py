"""Which published result was made by other code than the code that is here?

``make check-results`` (``python -m rovlib.studies.results_check``) reads every result file under
``results/`` and prints one line for each: **fresh** (every row, or the file's stamp, carries the
code version of now, ``rovlib.studies.cache.code_version``), **stale** (some carry another: which
versions, how many rows of each) or **unstamped** (the file, or some of its rows, says nothing of
the code that made it), then a one-line summary. The exit status is 1 while any file is stale,
unstamped or unreadable, 0 when all are fresh. It is not part of ``make test``: a published
result goes stale with every change of code until its campaign is flown again, which takes hours
(docs/reproducing.md, "Is a published result fresh?").

How a file carries its stamp, by kind (the writers that stamp are named in the line):

- CSV: a ``code`` column, one version a row (the flights files of ``rovlib experiment --flights``);
- JSON Lines: a ``"code"`` in each row (``benchmarks/hull_transfer.py``);
- JSON: a ``"code"`` at the top of the document (``rovlib bench --json``);
- Markdown: the versions it names as ``code version `X``` or ``code `X``` (X 16 hex digits: the
  pages ``results/publish.py`` and ``results/peers.py`` write name the flights' versions so);
- anything else (YAML, ...): unstamped.

The scripts beside the results (``*.py``) are not results and are left out. The version compared
is the code's alone: a peer column's rows also rest on the peer's version and the libraries',
which the result files do not carry.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

TOP = Path(__file__).resolve().parents[2]
RESULTS = TOP / "results"
VERSION = re.compile(r"[0-9a-f]{16}")
# how a Markdown page names a code version: "code version `X`", "code `X`", "code_version X"
MARKDOWN_STAMP = re.compile(r"\bcode(?:[ _]version)?\s+`?([0-9a-f]{16})\b")
NOT_RESULTS = (".py", ".pyc")
# what an unstamped file of each kind would need, for its line
WANTED = {".csv": "wanted: a code column", ".jsonl": 'wanted: a "code" in each row',
          ".json": 'wanted: a "code" at the top', ".md": "wanted: a code version `X` it names"}


@dataclass
class Stamps:
    """The code versions a result file carries: rows (or mentions) per version, and how many
    rows carry none."""

    name: str
    kind: str
    versions: Counter = field(default_factory=Counter)
    unstamped_rows: int = 0
    unreadable: str | None = None

    def status(self, code: str) -> str:
        if self.unreadable is not None:
            return "unreadable"
        if any(v != code for v in self.versions):
            return "stale"
        if self.unstamped_rows or not self.versions:
            return "unstamped"
        return "fresh"

    def line(self, code: str) -> str:
        status = self.status(code)
        if status == "unreadable":
            detail = self.unreadable
        elif not self.versions and not self.unstamped_rows:
            other = f"no stamp is read from a {self.kind or 'suffixless'} file"
            detail = f"no code stamp ({WANTED.get(self.kind, other)})"
        else:
            unit = {".md": "mention", ".json": "stamp"}.get(self.kind, "row")
            parts = [f"{n} {unit}{'s' * (n != 1)} of {v}" + (" (this code)" if v == code else "")
                     for v, n in sorted(self.versions.items(), key=lambda item: -item[1])]
            if self.unstamped_rows:
                parts.append(f"{self.unstamped_rows} row{'s' * (self.unstamped_rows != 1)} "
                             f"without a code stamp")
            detail = ", ".join(parts)
        return f"{status:<10s} {self.name}: {detail}"


def stamps_of(path: Path, name: str | None = None) -> Stamps:
    """The code versions the result file at ``path`` carries (``Stamps``), by its kind."""
    kind = path.suffix.lower()
    found = Stamps(name or path.name, kind)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        found.unreadable = f"cannot be read ({error})"
        return found
    try:
        if kind == ".csv":
            _csv(text, found)
        elif kind == ".jsonl":
            for line in text.splitlines():
                if line.strip():
                    _row(json.loads(line), found)
        elif kind == ".json":
            document = json.loads(text)
            code = document.get("code") if isinstance(document, dict) else None
            if isinstance(code, str) and VERSION.fullmatch(code):
                found.versions[code] += 1
        elif kind == ".md":
            found.versions.update(MARKDOWN_STAMP.findall(text))
    except (ValueError, csv.Error) as error:
        found.unreadable = f"not a readable {kind[1:]} file ({error})"
    return found


def _csv(text: str, found: Stamps) -> None:
    rows = csv.DictReader(text.splitlines())
    if "code" not in (rows.fieldnames or ()):
        return
    for row in rows:
        _row(row, found)


def _row(row, found: Stamps) -> None:
    code = row.get("code") if isinstance(row, dict) else None
    if isinstance(code, str) and VERSION.fullmatch(code.strip()):
        found.versions[code.strip()] += 1
    else:
        found.unstamped_rows += 1


def result_files(folder: Path) -> list[Path]:
    """Every result file under ``folder`` (its subfolders too), the scripts left out."""
    return sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix not in NOT_RESULTS
                  and "__pycache__" not in p.parts)


def check(folder: Path, code: str) -> list[Stamps]:
    """The stamps of every result file under ``folder``; ``Stamps.status(code)`` says which is
    fresh against code version ``code``."""
    return [stamps_of(p, p.relative_to(folder).as_posix()) for p in result_files(folder)]


def summary(found: list[Stamps], code: str, folder: Path) -> str:
    counts = Counter(s.status(code) for s in found)
    parts = [f"{counts[k]} {k}" for k in ("fresh", "stale", "unstamped", "unreadable")
             if counts[k] or k != "unreadable"]
    return f"{folder}: {', '.join(parts)} of {len(found)} result files against code version {code}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rovlib.studies.results_check",
                                     description="Which result file under results/ was made by "
                                                 "other code than this (stale), or does not say "
                                                 "(unstamped)? Exit status 1 if any.")
    parser.add_argument("--folder", type=Path, default=RESULTS,
                        help="the folder of result files (default: results/ of the checkout)")
    parser.add_argument("--code", help="the code version to compare with (default: this "
                                       "code's, rovlib.studies.cache.code_version)")
    args = parser.parse_args(argv)
    if not args.folder.is_dir():
        parser.exit(2, f"{parser.prog}: error: --folder {args.folder}: no such folder\n")
    if args.code is not None and not VERSION.fullmatch(args.code):
        parser.exit(2, f"{parser.prog}: error: --code wants a code version, 16 hex digits "
                       f"(as in the flights files' code column), got {args.code!r}\n")
    if args.code is None:
        from rovlib.studies import cache

        code = cache.code_version()
    else:
        code = args.code
    found = check(args.folder, code)
    for stamps in found:
        print(stamps.line(code))
    print(summary(found, code, args.folder))
    return 0 if found and all(s.status(code) == "fresh" for s in found) else 1


if __name__ == "__main__":
    sys.exit(main())
