"""Do the committed figures equal what the code draws?

After ``make reproduce`` has redrawn ``figures/``, ``make check-figures`` (``python -m
rovlib.studies.figures_check``) compares every PNG there, pixel by pixel, with the one committed at ``HEAD``
(``git show HEAD:figures/NAME.png``) and lists the figures that differ, the ones drawn but not
committed and the ones committed but not drawn. matplotlib's Agg output is deterministic for the
same data and versions, so a small tolerance (anti-aliasing rounding) is all that is allowed.

Figures whose content is a measured time differ from run to run and machine to machine by nature;
they are listed in :data:`TIMING_FIGURES`, the one place they are named, each with the reason, and
are reported but never counted as a difference.
"""

from __future__ import annotations

import argparse
import io
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TOP = Path(__file__).resolve().parents[2]

#: Figures whose content is a timing, with the reason: exempt from the comparison.
TIMING_FIGURES: dict[str, str] = {
    "01_correct_matches_vs_time": "its x axis is the detect + describe + match time per frame measured in the run",
    "08_operating_envelope": "its CPU ms/frame column is the time per frame measured in the run (and ORB-SLAM3 "
                             "stereo, in its cells, is not deterministic from run to run)",
}

#: A pixel differs when one of its channels differs by more than this (of 255).
PIXEL_TOLERANCE = 2
#: A figure differs when more than this share of its pixels differ.
SHARE_TOLERANCE = 1e-4


def decode(png: bytes) -> np.ndarray:
    """The RGBA pixels of a PNG file's bytes, as a (rows, columns, 4) uint8 array."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as image:
        return np.asarray(image.convert("RGBA"))


def difference(a: np.ndarray, b: np.ndarray, pixel_tolerance: int = PIXEL_TOLERANCE,
               share_tolerance: float = SHARE_TOLERANCE) -> str | None:
    """Why images ``a`` and ``b`` differ, or None if they agree within the tolerances."""
    if a.shape != b.shape:
        return f"size {a.shape[1]}x{a.shape[0]} against {b.shape[1]}x{b.shape[0]}"
    gap = np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=-1)
    share = float(np.mean(gap > pixel_tolerance))
    if share > share_tolerance:
        return f"{share:.2%} of the pixels differ (by up to {int(gap.max())} of 255)"
    return None


@dataclass
class Report:
    """The outcome of a comparison; ``ok`` when nothing but timing figures differs."""

    same: list[str] = field(default_factory=list)
    differ: dict[str, str] = field(default_factory=dict)
    only_drawn: list[str] = field(default_factory=list)
    only_committed: list[str] = field(default_factory=list)
    not_redrawn: list[str] = field(default_factory=list)
    exempt: dict[str, str] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not (self.differ or self.only_drawn or self.only_committed or self.not_redrawn)

    def lines(self) -> list[str]:
        out = [f"{len(self.same)} figures equal the committed ones"]
        out += [f"DIFFERS            {name}: {why}" for name, why in sorted(self.differ.items())]
        out += [f"NOT COMMITTED      {name}" for name in sorted(self.only_drawn)]
        out += [f"NOT DRAWN          {name} (committed, but no run drew it)" for name in sorted(self.only_committed)]
        out += [f"NOT REDRAWN        {name} (older than the last make reproduce)" for name in sorted(self.not_redrawn)]
        out += [f"exempt (a timing)  {name}: {why}" for name, why in sorted(self.exempt.items())]
        return out


def compare(drawn: dict[str, bytes], committed: dict[str, bytes],
            exempt: dict[str, str] | None = None, pixel_tolerance: int = PIXEL_TOLERANCE,
            share_tolerance: float = SHARE_TOLERANCE) -> Report:
    """Compare figures by name (without ``.png``): ``drawn`` by a fresh run, ``committed`` in git."""
    exempt = TIMING_FIGURES if exempt is None else exempt
    report = Report()
    for name in sorted(set(drawn) | set(committed)):
        if name in exempt:
            report.exempt[name] = exempt[name]
        elif name not in committed:
            report.only_drawn.append(name)
        elif name not in drawn:
            report.only_committed.append(name)
        else:
            why = difference(decode(drawn[name]), decode(committed[name]), pixel_tolerance, share_tolerance)
            if why is None:
                report.same.append(name)
            else:
                report.differ[name] = why
    return report


def folder_figures(folder: Path, prefixes: tuple[str, ...] = ()) -> dict[str, bytes]:
    """The PNGs of ``folder`` by name, optionally only those whose name starts with one of ``prefixes``."""
    return {p.stem: p.read_bytes() for p in sorted(Path(folder).glob("*.png"))
            if not prefixes or p.stem.startswith(prefixes)}


def git_figures(ref: str = "HEAD", folder: str = "figures", repo: Path = TOP,
                prefixes: tuple[str, ...] = ()) -> dict[str, bytes]:
    """The PNGs committed under ``folder`` at ``ref``, by name."""
    listing = subprocess.run(["git", "ls-tree", "--name-only", f"{ref}:{folder}"], cwd=repo,
                             check=True, capture_output=True, text=True).stdout.split()
    out = {}
    for entry in listing:
        name = entry.removesuffix(".png")
        if entry.endswith(".png") and (not prefixes or name.startswith(prefixes)):
            out[name] = subprocess.run(["git", "show", f"{ref}:{folder}/{entry}"], cwd=repo,
                                       check=True, capture_output=True).stdout
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rovlib.studies.figures_check", description=__doc__.split("\n\n")[0])
    parser.add_argument("--drawn", type=Path, default=TOP / "figures",
                        help="folder of freshly drawn figures (default: figures/, after make reproduce)")
    parser.add_argument("--ref", default="HEAD", help="git revision holding the committed figures (default HEAD)")
    parser.add_argument("--against", type=Path, help="compare with this folder instead of git")
    parser.add_argument("--only", nargs="*", default=(), metavar="PREFIX",
                        help="only figures whose names start with these prefixes, e.g. 00_ 01_")
    parser.add_argument("--redrawn-since", type=Path, metavar="STAMP",
                        help="also flag drawn figures older than this file (make reproduce touches one)")
    args = parser.parse_args(argv)
    prefixes = tuple(args.only)
    drawn = folder_figures(args.drawn, prefixes)
    committed = folder_figures(args.against, prefixes) if args.against else git_figures(args.ref, prefixes=prefixes)
    report = compare(drawn, committed)
    if args.redrawn_since is not None and args.redrawn_since.exists():
        started = args.redrawn_since.stat().st_mtime
        report.not_redrawn = [name for name in drawn if name not in report.exempt
                              and os.path.getmtime(args.drawn / f"{name}.png") < started]
    against = args.against or f"git {args.ref}"
    print(f"figures in {args.drawn} against {against}:")
    print("\n".join("  " + line for line in report.lines()))
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
