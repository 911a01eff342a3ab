"""Figure style and the one place figures are written.

Every figure goes through :func:`savefig`, which writes ``figures/<name>.png`` with a deterministic
name and no time stamp in the file, so regenerated figures diff cleanly (the pattern of
petercorke/RVC3-python: one named file per figure). ``ROVLIB_FIGURES`` redirects the folder; the
test run points it at a scratch folder so that reduced-size runs never overwrite committed figures.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt

from rovlib.core.errors import RovlibError

STYLE = {
    "figure.figsize": (6.4, 4.0),
    "figure.dpi": 100,
    "savefig.dpi": 120,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": False,
    "font.size": 10,
}


def use_style() -> None:
    """Apply rovlib's figure style to matplotlib."""
    matplotlib.rcParams.update(STYLE)


def figures_dir() -> Path:
    """``$ROVLIB_FIGURES`` if set, else ``figures/`` at the top of the repository."""
    configured = os.environ.get("ROVLIB_FIGURES")
    if configured:
        return Path(configured)
    return Path(__file__).resolve().parents[2] / "figures"


def savefig(fig: plt.Figure, name: str) -> Path:
    """Write ``fig`` to ``figures_dir()/name.png`` (``name``: letters, digits, ``_`` and ``-``)."""
    if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
        raise RovlibError(f"figure name {name!r} may use only letters, digits, '_' and '-'")
    folder = figures_dir()
    folder.mkdir(parents=True, exist_ok=True)
    return save_atomically(fig, folder / f"{name}.png")


def save_atomically(fig: plt.Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG at ``path``, deterministically (no software tag in the file)."""
    path = Path(path)
    # Written beside the target and renamed, so an interrupted run never leaves half a PNG.
    partial = path.with_suffix(".png.partial")
    fig.savefig(partial, format="png", bbox_inches="tight", metadata={"Software": None})
    partial.replace(path)
    return path
