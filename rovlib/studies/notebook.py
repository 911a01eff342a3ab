"""What the first cell of every notebook calls: style, seed and the reduced-work switch.

The switch follows RussTedrake/manipulation's ``running_as_notebook``: people get full-size runs;
``make test`` sets ``ROVLIB_QUICK=1`` so that nbval executes the same notebooks on reduced work.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from rovlib.core.errors import RovlibError
from rovlib.core.plots import use_style


@dataclass(frozen=True)
class Session:
    """``full``: run at full size (False under test). ``rng``: the notebook's only randomness."""

    full: bool
    rng: np.random.Generator


def quick_mode() -> bool:
    """True when the environment asks for reduced work (``ROVLIB_QUICK`` set and not 0)."""
    return os.environ.get("ROVLIB_QUICK", "0") not in ("", "0")


def seeds(full_size: int) -> int:
    """How many paired seeds a campaign notebook flies at full size: ``ROVLIB_SEEDS`` if set (a
    whole number >= 1; ``make reproduce`` sets 1, ``make campaign`` the notebook's own number),
    else ``full_size``. A malformed value is a one-line RovlibError naming it."""
    text = os.environ.get("ROVLIB_SEEDS", "").strip()
    if not text:
        return int(full_size)
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise RovlibError(f"ROVLIB_SEEDS must be a whole number of seeds, at least 1; got {text!r}")
    return value


def setup(seed: int = 0) -> Session:
    """Set the figure style and return the run size and a seeded random generator."""
    use_style()
    np.set_printoptions(precision=4, suppress=True)
    return Session(full=not quick_mode(), rng=np.random.default_rng(seed))


def stated(claims: dict, enforce: bool = True, any_size=()) -> None:
    """Each number a notebook's prose states beside the one measured in this run; with ``enforce``
    (``session.full``) any that disagree raise one AssertionError naming them all.

    ``claims`` maps a description to ``(measured, stated, tolerance)`` (within ``tolerance`` of
    ``stated``), ``(measured, (low, high))`` (inside the closed range) or ``(measured, stated)``
    (equal). ``any_size`` names the claims that a reduced run measures on the same inputs as the
    full run (a calibration on the committed images, a number read from ``results/``): those are
    checked whatever ``enforce`` says; a name that is not a claim is a RovlibError. Prints one
    line per claim, marking those that disagree and those this run does not check (returns
    nothing, so that a notebook cell ending with it shows only the table).
    """
    always = set(any_size)
    if always - set(claims):
        raise RovlibError(f"any_size names no claim: {', '.join(sorted(map(str, always - set(claims))))}")
    wrong, unchecked = [], 0
    print(f"{'stated in the text':58s} {'stated':>14s} {'measured':>12s}")
    for claim, spec in claims.items():
        measured, expected, *tolerance = spec
        if tolerance:
            ok, shown = abs(measured - expected) <= tolerance[0], f"{_fmt(expected)} ± {_fmt(tolerance[0])}"
        elif isinstance(expected, tuple) and len(expected) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in expected):
            ok, shown = expected[0] <= measured <= expected[1], f"{_fmt(expected[0])} to {_fmt(expected[1])}"
        else:
            ok, shown = measured == expected, _fmt(expected)
        ok, checked = bool(ok), enforce or claim in always
        if not ok and checked:
            wrong.append(claim)
        unchecked += not checked
        print(f"{claim:58s} {shown:>14s} {_fmt(measured):>12s}  {'ok' if ok else 'DIFFERS'}"
              + ("" if checked else ", not checked"))
    if unchecked:
        print("(a reduced run: the numbers marked 'not checked' are stated for the full run)")
    if wrong:
        raise AssertionError("the text states numbers this run does not give: " + "; ".join(wrong))


def _fmt(value) -> str:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return str(value)
    return f"{value:.4g}"
