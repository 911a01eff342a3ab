"""Where the real data lives: ``data/`` at the top of the repository (or ``$ROVLIB_DATA``).

Nothing is ever downloaded: a fresh clone carries every file the notebooks and tests use, each
folder with its licence (see data/README.md).
"""

from __future__ import annotations

import os
from pathlib import Path

from rovlib.core.errors import RovlibError


def data_path(*parts: str) -> Path:
    """Path of a data folder or file, e.g. ``data_path("opencv_stereo_chessboard")``."""
    root = Path(os.environ.get("ROVLIB_DATA", Path(__file__).resolve().parents[2] / "data"))
    path = root.joinpath(*parts)
    if not path.exists():
        raise RovlibError(f"data {path} is missing: rovlib's data/ folder comes with the repository")
    return path


# The SUBVO frames carry a burnt-in date and time at the top left (x, y, w, h at 1280 x 720):
# detections there would match perfectly between frames and fake a static camera.
SUBVO_OVERLAY = (0, 0, 200, 30)  # text spans x 15-168, y 2-12; the margin keeps descriptor patches off it


def subvo_frames(size: tuple[int, int] | None = None, count: int | None = None):
    """The SUBVO pool-floor frames in time order (``rovlib.core.images.Frame``), overlay masked out."""
    from rovlib.core.images import load_frames

    paths = sorted(data_path("subvo_pool", "images").glob("frame_*.jpg"))[:count]
    return load_frames(paths, size, ignore_boxes=[SUBVO_OVERLAY])


def euvp_frames(size: tuple[int, int] | None = None, count: int | None = None, kind: str = "raw"):
    """The EUVP underwater photographs (``rovlib.core.images.Frame``), as taken (``raw``) or
    as the data set's reference enhancement (``reference``), in numeric order."""
    from rovlib.core.images import load_frames

    if kind not in ("raw", "reference"):
        raise RovlibError(f"EUVP kind must be 'raw' or 'reference', got {kind!r}")
    paths = sorted(data_path("underwater_euvp", kind).glob("*.jpg"), key=lambda p: int(p.stem))
    return load_frames(paths[:count], size)
