"""The comparison's columns: each a measurement method on a named front end (paper §3, Tables 2–6).

A column is what one flight flies (``rovlib.studies.campaigns``) and what a table's cell is
of (``rovlib.studies.experiments``): the method of ``rovlib.live.loop`` and the pipeline
configuration its front end runs, or the ORB-SLAM3 peer's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from rovlib.live import loop_settings
from rovlib.vision import pipeline
from rovlib.core.errors import RovlibError


@dataclass(frozen=True)
class Column:
    """One column of the comparison: a measurement method on a named front end.

    ``method`` is a ``rovlib.live.loop_settings.VISION_METHODS`` name, ``config`` one of ``CONFIGS`` (the
    pipeline configuration its front end runs), ``paper`` the paper's column it reruns."""

    name: str
    method: str
    config: str
    paper: str
    description: str


CONFIGS = {"paper": pipeline.PAPER, "descriptor": pipeline.DESCRIPTOR, "fast": pipeline.FAST}
# front ends that are not rovlib's pipeline: the real ORB-SLAM3, an external GPL-3.0 peer process
# (``rovlib.methods.orbslam3``, ``make peers``) with its own ORB extractor, the project's own vocabulary
# and loop closing off
PEER_FRONT_ENDS = ("orbslam3",)
# Every column says its front end. The three comparison methods need every frame's ORB
# descriptors (keyframe and monocular matching), so they run on the descriptor front end;
# ``stereo-descriptor`` is the paper's method on that same front end, the fair comparison with
# them, and ``stereo-paper`` the paper's method exactly as it describes it (§2.3).
COLUMNS = {c.name: c for c in (
    Column("stereo-paper", "stereo", "paper", "stereo",
           "the paper's pipeline: ORB in every frame, whole-row block matching, Jacobian at the "
           "current frame"),
    Column("stereo-descriptor", "stereo", "descriptor", "stereo",
           "ORB in every frame, block matching near the last distance, mean Jacobian: the "
           "comparison methods' front end"),
    Column("stereo-fast", "stereo", "fast", "stereo",
           "rovlib's default: KLT tracking at half resolution, FAST top-up"),
    Column("laser", "laser", "descriptor", "laser", "mono ORB scaled by two laser dots (eq. 1)"),
    Column("stereo-vo", "stereo-vo", "descriptor", "stereo-vo",
           "keyframe stereo VO: PnP + RANSAC, pose differencing"),
    Column("imu", "imu", "descriptor", "imu", "mono ORB scaled by a visual-inertial filter"),
    Column("orbslam3-stereo", "orbslam3-stereo", "orbslam3", "stereo-vo",
           "the real ORB-SLAM3 1.0 stereo (external GPL-3.0 peer process, the project's own "
           "vocabulary, loop closing off): velocity from consecutive poses, distance the median "
           "depth of the tracked map points"),
    Column("orbslam3-mono-laser", "orbslam3-mono-laser", "orbslam3", "laser",
           "the real ORB-SLAM3 1.0 monocular at 20 frames/s (the loop at 5 Hz), its scale from "
           "the two laser dots (eq. 1), after an initialisation phase"),
    Column("orbslam3-mono-imu", "orbslam3-mono-imu", "orbslam3", "imu",
           "the real ORB-SLAM3 1.0 monocular-inertial at 20 frames/s (the loop at 5 Hz), fed the "
           "100 Hz accelerometer and gyro, valid 15 s after its inertial initialisation"),
)}
# the columns that need no peer process: what ``all`` means, flown anywhere rovlib installs
ROVLIB_COLUMNS = tuple(name for name, c in COLUMNS.items() if c.config not in PEER_FRONT_ENDS)
ALIASES = {"stereo": "stereo-fast"}  # the loop's own name for its default


def column(name: str) -> Column:
    """The column called ``name`` (or an alias of one); an unknown name lists the known."""
    name = ALIASES.get(name, name)
    if name not in COLUMNS:
        raise RovlibError(f"unknown method {name!r}; known: {', '.join(COLUMNS)}, "
                          f"{', '.join(ALIASES)}, all")
    return COLUMNS[name]


def column_settings(name: str, settings: loop_settings.LoopSettings = loop_settings.LoopSettings()
                    ) -> loop_settings.LoopSettings:
    """``settings`` with the method and the pipeline configuration of column ``name``."""
    c = column(name)
    return dataclasses.replace(settings, method=c.method,
                               pipeline=CONFIGS.get(c.config, settings.pipeline))


def parse_methods(text: str) -> list[str]:
    """Column names of ``COLUMNS``, comma-separated, -> the list of column names. ``all`` is
    rovlib's own columns (``ROVLIB_COLUMNS``: no peer process needed, so ``all`` means the same
    with or without ``make peers``); ``all,orbslam3-stereo`` adds the real ORB-SLAM3."""
    names = [n.strip() for n in str(text).split(",") if n.strip()] or [str(text)]
    out = []
    for name in names:
        out += list(ROVLIB_COLUMNS) if name == "all" else [column(name).name]
    return list(dict.fromkeys(out))
