"""Writing result tables as CSV, atomically: a partial file never replaces a good one."""

from __future__ import annotations

import csv
import math
import os
import tempfile
from pathlib import Path

from rovlib.core.errors import RovlibError


def check_output_path(path: str | os.PathLike, suffix: str, what: str) -> Path:
    """The path a ``suffix`` file can be written to, or a RovlibError saying why not."""
    path = Path(path)
    if path.suffix.lower() != suffix:
        raise RovlibError(f"{what} {path} must end in {suffix}")
    if not path.parent.is_dir():
        raise RovlibError(f"folder {path.parent} for the {what} does not exist")
    return path


def check_csv_path(path: str | os.PathLike, what: str = "results file") -> Path:
    """The path a CSV can be written to, or a RovlibError saying why not."""
    return check_output_path(path, ".csv", what)


def write_csv(rows: list[dict], path: str | os.PathLike, columns=()) -> Path:
    """Write ``rows`` with ``columns`` first (then any other keys), through a temporary file."""
    path = check_csv_path(path)
    columns = list(columns) + [k for k in (rows[0] if rows else {}) if k not in columns]
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
    try:
        with os.fdopen(handle, "w", newline="") as file:
            writer = csv.DictWriter(file, columns)
            writer.writeheader()
            for row in rows:
                writer.writerow({k: _cell(v) for k, v in row.items()})
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise
    return path


def _cell(value):
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.9g}"
    return value
