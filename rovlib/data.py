"""Where the real data lives: ``data/`` at the top of the repository (or ``$ROVLIB_DATA``).

Nothing is ever downloaded: a fresh clone carries every file the notebooks and tests use, each
folder with its licence (see data/README.md).
"""

from __future__ import annotations

import os
from pathlib import Path

from rovlib.errors import RovlibError


def data_path(*parts: str) -> Path:
    """Path of a data folder or file, e.g. ``data_path("opencv_stereo_chessboard")``."""
    root = Path(os.environ.get("ROVLIB_DATA", Path(__file__).resolve().parents[1] / "data"))
    path = root.joinpath(*parts)
    if not path.exists():
        raise RovlibError(f"data {path} is missing: rovlib's data/ folder comes with the repository")
    return path
