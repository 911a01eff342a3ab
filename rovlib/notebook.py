"""What the first cell of every notebook calls: style, seed and the reduced-work switch.

The switch follows RussTedrake/manipulation's ``running_as_notebook``: people get full-size runs;
``make test`` sets ``ROVLIB_QUICK=1`` so that nbval executes the same notebooks on reduced work.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from rovlib.plots import use_style


@dataclass(frozen=True)
class Session:
    """``full``: run at full size (False under test). ``rng``: the notebook's only randomness."""

    full: bool
    rng: np.random.Generator


def quick_mode() -> bool:
    """True when the environment asks for reduced work (``ROVLIB_QUICK`` set and not 0)."""
    return os.environ.get("ROVLIB_QUICK", "0") not in ("", "0")


def setup(seed: int = 0) -> Session:
    """Set the figure style and return the run size and a seeded random generator."""
    use_style()
    np.set_printoptions(precision=4, suppress=True)
    return Session(full=not quick_mode(), rng=np.random.default_rng(seed))
