"""The run log of the live loop: one CSV row per period, written as the loop runs.

Format (v1)::

    # rovlib run log v1 {"scenario": "combined", ...}     <- one line of JSON metadata
    t,heading_setpoint_deg,...                            <- CSV header
    0,90,...                                              <- one row per loop period

Each row is written and flushed in one piece, so a killed process loses at most the row in flight
(flushed to the operating system, not fsync-ed: a power cut may lose more). ``read_log`` drops a
last line without its newline (a killed run) and says so (``truncated``). Non-finite numbers are
written as ``nan``. ``plot_log`` draws the paper's Figs 15–20 (setpoint and measured against time)
from the column names of ``rovlib.live.loop.LOG_COLUMNS``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import numbers
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rovlib.core.errors import RovlibError

MAGIC = "# rovlib run log v1 "
QUANTITIES = ("heading", "surge", "distance")


class RunLog:
    """Writer of a run log at ``path`` with ``columns``; ``metadata`` (JSON-able) goes on the
    first line. An existing file is refused (nothing touched) unless ``overwrite``; a missing
    folder is an error (the run log is not where the user thinks it is)."""

    def __init__(self, path: str | os.PathLike, columns, metadata: dict | None = None,
                 overwrite: bool = False):
        self.path = Path(path)
        self.columns = tuple(str(c) for c in columns)
        if not self.columns:
            raise RovlibError(f"run log {self.path}: no columns given")
        bad = [c for c in self.columns if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", c)]
        if bad:
            raise RovlibError(f"run log {self.path}: column names must be identifiers, got {bad}")
        if len(set(self.columns)) != len(self.columns):
            raise RovlibError(f"run log {self.path}: repeated column names")
        if not self.path.parent.is_dir():
            raise RovlibError(f"folder {self.path.parent} for the run log does not exist")
        try:
            header = MAGIC + json.dumps(metadata or {}, default=str, allow_nan=False)
        except (TypeError, ValueError) as error:
            raise RovlibError(f"run log {self.path}: metadata is not JSON: {error}") from None
        try:
            self._file = open(self.path, "w" if overwrite else "x", newline="")
        except FileExistsError:
            raise RovlibError(f"run log {self.path} already exists: choose another file or "
                              f"overwrite it") from None
        except OSError as error:
            raise RovlibError(f"cannot write run log {self.path}: {error.strerror}") from None
        self.rows = 0
        self._file.write(f"{header}\n{','.join(self.columns)}\n")
        self._file.flush()

    def write(self, row: dict) -> None:
        """Append ``row`` (every column, no other key) and flush it."""
        if self._file is None:
            raise RovlibError(f"run log {self.path} is closed")
        keys = set(row)
        if keys != set(self.columns):
            unknown = sorted(keys - set(self.columns))
            missing = [c for c in self.columns if c not in keys]
            raise RovlibError(f"run log {self.path}: row has unknown columns {unknown} and lacks "
                              f"{missing}")
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(
            [_cell(c, row[c], self.path) for c in self.columns])
        self._file.write(buffer.getvalue())  # the whole line in one write
        self._file.flush()
        self.rows += 1

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _cell(name: str, value, path: Path) -> str:
    if isinstance(value, str):
        if "\n" in value or "\r" in value:  # one row per line: what makes truncation detectable
            raise RovlibError(f"run log {path}: column {name} text must be one line")
        return value
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        value = float(value)
        return f"{value:.10g}" if math.isfinite(value) else "nan"
    raise RovlibError(f"run log {path}: column {name} must be a number or text, got "
                      f"{type(value).__name__}")


@dataclass(frozen=True, eq=False)
class RunRecord:
    """A run log read back: metadata, columns (float arrays; text columns str arrays), and
    whether a truncated last line was dropped. ``record["t"]`` as ``rovlib.live.loop.Log``."""

    path: Path
    metadata: dict
    columns: dict = field(default_factory=dict)
    truncated: bool = False

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self.columns:
            raise RovlibError(f"run log {self.path} has no column {key!r}")
        return self.columns[key]

    def __contains__(self, key: str) -> bool:
        return key in self.columns

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0


def read_log(path: str | os.PathLike) -> RunRecord:
    """The run log at ``path`` (see the module docstring), or a RovlibError naming the file."""
    path = Path(path)
    try:
        with open(path, newline="") as file:
            text = file.read()
    except OSError as error:
        raise RovlibError(f"cannot read run log {path}: {error.strerror}") from None
    except UnicodeDecodeError:
        raise RovlibError(f"{path} is not a rovlib run log (not text)") from None
    if not text:
        raise RovlibError(f"run log {path} is empty")
    lines = text.split("\n")  # a complete file ends in "\n": the last piece is ""
    if not lines[0].startswith(MAGIC):
        raise RovlibError(f"{path} is not a rovlib run log (no '{MAGIC.strip()}' first line)")
    try:
        metadata = json.loads(lines[0][len(MAGIC):])
    except json.JSONDecodeError as error:
        raise RovlibError(f"run log {path}: metadata line is not JSON: {error}") from None
    truncated = lines[-1] != ""
    complete = lines[:-1]
    if len(complete) < 2:
        raise RovlibError(f"run log {path} has no header line (killed before it was written?)")
    names = next(csv.reader([complete[1]]))
    rows = list(csv.reader(complete[2:]))
    for number, row in enumerate(rows, start=3):
        if len(row) != len(names):
            raise RovlibError(f"run log {path} line {number}: {len(row)} values for "
                              f"{len(names)} columns")
    if not rows:
        raise RovlibError(f"run log {path} has no complete rows")
    columns = {}
    for k, name in enumerate(names):
        values = [row[k] for row in rows]
        try:
            columns[name] = np.array([float(v) if v else math.nan for v in values])
        except ValueError:
            columns[name] = np.array(values, dtype=str)
    return RunRecord(path, metadata, columns, truncated)


PLOTTED = {
    "heading": ("heading_setpoint_deg", (("heading_deg", "true"), ("compass_deg", "compass")),
                "heading [deg]"),
    "surge": ("surge_setpoint_m_s", (("surge_m_s", "true"), ("surge_raw_m_s", "raw"),
                                     ("surge_filtered_m_s", "filtered")), "surge [m/s]"),
    "distance": ("distance_setpoint_m", (("distance_m", "true"), ("distance_raw_m", "raw"),
                                         ("distance_filtered_m", "filtered")),
                 "distance from the bottom [m]"),
}
STYLES = {"true": dict(lw=1.2), "compass": dict(lw=0.8, alpha=0.8),
          "raw": dict(lw=0, marker=".", ms=2, alpha=0.5), "filtered": dict(lw=0.9)}


def plot_log(record, quantity: str, ax=None):
    """Setpoint and measured ``quantity`` (heading | surge | distance) against time on ``ax``
    (a new figure if None), as the paper's Figs 15–20: heading with the compass, surge and
    distance true, raw and filtered where the log has them. Headings are unwrapped (no jump at
    360°), the compass drawn on the branch of the true heading. Returns the axes."""
    import matplotlib.pyplot as plt

    if quantity not in PLOTTED:
        raise RovlibError(f"unknown quantity {quantity!r}; known: {', '.join(QUANTITIES)}")
    setpoint_name, measured, label = PLOTTED[quantity]
    present = [(name, kind) for name, kind in measured if name in record]
    if "t" not in record or setpoint_name not in record or not present:
        raise RovlibError(f"run log {getattr(record, 'path', '')} lacks the columns for "
                          f"{quantity}: t, {setpoint_name} and one of "
                          f"{', '.join(n for n, _ in measured)}")
    if ax is None:
        _, ax = plt.subplots(figsize=(8, 3))
    t = np.asarray(record["t"], float)
    setpoint = np.asarray(record[setpoint_name], float)
    series = {name: np.asarray(record[name], float) for name, _ in present}
    if quantity == "heading":
        setpoint = _unwrap(setpoint)
        reference = setpoint
        if "heading_deg" in series:
            true = _unwrap(series["heading_deg"])
            first = np.flatnonzero(np.isfinite(true) & np.isfinite(setpoint))
            if first.size:  # the true heading on the setpoint's branch at the start
                k = first[0]
                true = true + 360.0 * np.round((setpoint[k] - true[k]) / 360.0)
            series["heading_deg"] = reference = true
        if "compass_deg" in series:
            series["compass_deg"] = reference + (series["compass_deg"] - reference + 180) % 360 - 180
    ax.plot(t, setpoint, "k--", lw=1, label="setpoint")
    for name, kind in present:
        ax.plot(t, series[name], label=kind, **STYLES[kind])
    ax.set_xlabel("time [s]")
    ax.set_ylabel(label)
    ax.legend(fontsize=7, loc="best")
    return ax


def plot_run(record):
    """A figure with the heading, surge and distance panels of ``record``."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for ax, quantity in zip(axes, QUANTITIES):
        plot_log(record, quantity, ax)
        if ax is not axes[-1]:
            ax.set_xlabel("")
    title = (getattr(record, "metadata", None) or {}).get("scenario")
    if title:
        fig.suptitle(str(title))
    fig.tight_layout()
    return fig


def _unwrap(degrees: np.ndarray) -> np.ndarray:
    """np.unwrap over the finite samples (NaN gaps kept)."""
    out = degrees.copy()
    finite = np.isfinite(out)
    out[finite] = np.unwrap(out[finite], period=360.0)
    return out


def check_log_path(path: str | os.PathLike) -> Path:
    """``path`` as a new run log's path, checked before a run starts: a .csv file in an existing
    folder that does not exist yet (a run log is never overwritten)."""
    from rovlib.core.tables import check_output_path

    path = check_output_path(path, ".csv", "run log")
    if path.exists():
        raise RovlibError(f"run log {str(path)!r} exists already: choose a new name")
    return path


def save_run_plot(record, path: str | os.PathLike) -> Path:
    """``plot_run(record)`` written to ``path`` (PNG) atomically."""
    import matplotlib.pyplot as plt

    from rovlib.core.plots import save_atomically

    fig = plot_run(record)
    try:
        return save_atomically(fig, Path(path))
    finally:
        plt.close(fig)
