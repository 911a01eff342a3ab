"""A stereo recording with real frame times: what a ROS bag (``rovlib.recordings.bags``) or a dataset folder
(``rovlib.recordings.datasets``: KITTI, EuRoC) gives ``rovlib odometry``, in one form.

A ``StereoSequence`` holds the stereo pairs in time order, each pair's stamp in integer
nanoseconds (the left frame's; integers, so that every interval's dt is one exact difference and
an evenly stamped recording reproduces ``--rate`` bit for bit, ``rovlib.estimation.odometry.run``), the rig's
calibration when the recording carries one, the left camera's true poses when it has ground
truth, and how many frames were skipped for want of a partner.

Ground truth is given out in rovlib's contract (``truth.csv``, as ``rovlib simulate`` writes it):
one row per interval k -> k+1 with t (s from the first frame), the left camera's mean twist
u, v, w, p, q, r over it in its own axes at frame k (``rovlib.core.kinematics.interval_twist``: the
SE(3) logarithm of the relative pose over Δt), and ``distance_m``, the distance from the bottom
along the optical axis, which a dataset's poses do not give (NaN); then ``dt``. Rows whose
poses are unknown (ground truth that starts late or ends early) are NaN, never left out, so row
k is always interval k.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from rovlib.core import tables
from rovlib.core.errors import RovlibError
from rovlib.core.kinematics import interval_twist

TRUTH_COLUMNS = ("t", "u", "v", "w", "p", "q", "r", "distance_m")  # rovlib.sim.recording's


@dataclass
class StereoSequence:
    """Stereo ``pairs`` ((left, right) file paths or grey arrays, or an iterable of them with a
    length), ``stamps_ns`` (int64, one per pair), the ``calibration`` if the recording has one,
    the left camera's ``poses`` ((R world <- camera, optical centre) per pair, None where
    unknown; None: no ground truth), ``unpaired`` frames skipped and a one-line ``source``."""

    pairs: Sequence
    stamps_ns: np.ndarray
    calibration: object = None
    poses: list | None = None
    unpaired: int = 0
    source: str = ""
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.stamps_ns)


def pair_stamps(left_ns, right_ns, max_skew_ns: int) -> tuple[list[tuple[int, int]], int]:
    """Left and right frames paired by their stamps: (indices (i, j) of each pair in time order,
    frames left without a partner). Both lists must be in time order; a left and a right frame
    pair when their stamps differ by at most ``max_skew_ns``, the earlier of two that do not is
    skipped (it has no partner: a dropped frame on the other side). Exact for a skew under half
    the frame period, which a stereo rig's pairing needs anyway."""
    left, right = np.asarray(left_ns, np.int64), np.asarray(right_ns, np.int64)
    pairs, i, j = [], 0, 0
    while i < len(left) and j < len(right):
        if abs(int(right[j]) - int(left[i])) <= max_skew_ns:
            pairs.append((i, j))
            i, j = i + 1, j + 1
        elif left[i] < right[j]:
            i += 1
        else:
            j += 1
    return pairs, len(left) + len(right) - 2 * len(pairs)


def truth_rows(stamps_ns, poses) -> list[dict]:
    """The ground truth's rows in rovlib's contract (module docstring) for frames at
    ``stamps_ns`` with the left camera's ``poses`` (R, p) (None where unknown)."""
    stamps = np.asarray(stamps_ns, np.int64)
    rows = []
    for k in range(len(stamps) - 1):
        dt = float(stamps[k + 1] - stamps[k]) / 1e9
        first, second = poses[k], poses[k + 1]
        twist = np.full(6, np.nan) if first is None or second is None else \
            interval_twist(first[0], first[1], second[0], second[1], dt)
        rows.append({"t": float(stamps[k] - stamps[0]) / 1e9,
                     **dict(zip("uvwpqr", map(float, twist))), "distance_m": float("nan"),
                     "dt": dt})
    return rows


def write_truth(rows: list[dict], path: str | os.PathLike):
    """``truth_rows`` as a truth.csv (contract columns first), written atomically; an unknown
    value as ``nan`` (an empty cell would not read back as a number)."""
    spelled = [{k: "nan" if isinstance(v, float) and np.isnan(v) else v for k, v in row.items()}
               for row in rows]
    return tables.write_csv(spelled, path, TRUTH_COLUMNS)


def csv_numbers(path, number: int, row: list[str], count: int) -> list[float]:
    """A CSV row of ``count`` numbers, else a RovlibError naming the file and line."""
    if len(row) != count:
        raise RovlibError(f"{path} line {number}: {len(row)} values for {count} columns "
                          f"(a torn last line?)")
    try:
        return [float(v) for v in row]
    except ValueError as error:
        raise RovlibError(f"{path} line {number}: {error}") from None


def read_truth(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """A truth.csv (this module's contract, as ``rovlib simulate`` and ``write_truth`` write it)
    as columns of floats; one line naming the file and line on a fault."""
    with open(path, newline="") as file:
        reader = csv.reader(file)
        header = next(reader, [])
        rows = [csv_numbers(path, number, row, len(header))
                for number, row in enumerate(reader, start=2)]
    if not rows:
        raise RovlibError(f"{path} has no rows")
    if len(set(header)) != len(header) or not all(header):
        raise RovlibError(f"{path} line 1: the header {','.join(header)!r} has blank or "
                          f"repeated column names")
    return {key: np.array([row[k] for row in rows]) for k, key in enumerate(header)}


__all__ = ["StereoSequence", "TRUTH_COLUMNS", "csv_numbers", "pair_stamps", "read_truth",
           "truth_rows", "write_truth"]
