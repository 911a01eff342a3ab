"""Visual odometry over a recorded stereo sequence: the vision pipeline, the body transform and the
paper's Kalman filters, one row per frame interval (the contract of the simulator's truth.csv).

Row k describes the interval k -> k+1: t = k / rate; u, v, w, p, q, r, the left camera's mean twist
over it in its own frame (OpenCV axes; m/s, rad/s); ``distance_m``, the distance from the bottom
along the left optical axis at frame k; ``n_points``, the tracked points the velocity rests on;
``valid``; then the surge speed (body x, through the camera tilt, ``rovlib.motion.body_twist``) and
the distance after the paper's filters (eqs. 21–25), which predict only when a frame gives nothing.
Invalid rows carry zeros, never NaN.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable

import numpy as np
from tqdm.auto import tqdm

from rovlib import config, filters, motion, tables
from rovlib.calibration import StereoCalibration
from rovlib.errors import RovlibError, require_positive
from rovlib.geometry import mount_rotation
from rovlib.images import read_gray
from rovlib.pipeline import FAST, STAGES, PipelineConfig, VisionPipeline

COLUMNS = ("t", "u", "v", "w", "p", "q", "r", "distance_m", "n_points", "valid",
           "surge_filtered_m_s", "distance_filtered_m")
EXTRA = ("surge_m_s", "distance_valid", "altitude_m", "n_features", "n_stereo", "n_tracked",
         "reason", "loop_ms")


def run(pairs: Iterable, calibration: StereoCalibration, rate: float = config.FRAME_RATE_HZ,
        settings: PipelineConfig = FAST, tilt_rad: float = 0.0, progress: bool = False,
        on_skip: Callable[[str], None] | None = None, total: int | None = None,
        gyro: np.ndarray | None = None) -> list[dict]:
    """Rows (see the module docstring) for stereo ``pairs``: (left, right) arrays or file paths.

    An unreadable file is reported through ``on_skip`` and its frame counts as one without an
    estimate (the filters predict across it). ``gyro``: the left camera's mean rate over each
    interval (``interval_gyro``), for a configuration that takes one (``pipeline.FAST_GYRO``).
    """
    rate = require_positive("rate", rate)
    pipeline = VisionPipeline(calibration, settings, rate)
    surge_filter = filters.PaperFilter(filters.SURGE, 1.0 / rate)
    distance_filter = filters.PaperFilter(filters.DISTANCE, 1.0 / rate)
    note = on_skip or (lambda message: None)
    rows, previous = [], None
    for k, (left, right) in enumerate(tqdm(pairs, total=total, desc="odometry",
                                           disable=not progress)):
        try:
            if not isinstance(left, np.ndarray):
                left, right = read_gray(left), read_gray(right)
            rates = gyro[k - 1] if gyro is not None and 0 < k <= len(gyro) else None
            estimate = pipeline.process(left, right, gyro=rates)
        except RovlibError as error:
            note(f"frame {k}: {error}")
            pipeline.reset()
            estimate = None
        if k > 0:
            rows.append(_row(k - 1, rate, previous, estimate, tilt_rad, surge_filter,
                             distance_filter))
        previous = estimate
    return rows


def interval_gyro(imu: np.ndarray, frames: int, rate: float, tilt_rad: float = 0.0) -> np.ndarray:
    """The left camera's mean angular rate over each interval k -> k+1 (frames - 1 rows, rad/s, in
    its own axes) from gyro samples ``imu`` (rows t, gx, gy, gz in body axes on the frames' clock,
    t = k / rate: imu.csv, ``rovlib.sim.recording.IMU_COLUMNS``): the mean of the samples within
    the interval, turned through the mount (ω_c = R_bcᵀ ω_b, eq. 17); NaN (vision alone) where
    an interval has none."""
    imu = np.asarray(imu, float)
    if imu.ndim != 2 or imu.shape[1] < 4 or not np.isfinite(imu[:, :4]).all():
        raise RovlibError("gyro samples must be finite rows (t, gx, gy, gz, ...)")
    R_bc = mount_rotation(tilt_rad)
    edges = np.arange(frames) / require_positive("rate", rate)
    which = np.searchsorted(edges, imu[:, 0], side="right") - 1
    out = np.full((max(frames - 1, 0), 3), np.nan)
    for k in range(frames - 1):
        inside = imu[which == k, 1:4]
        if len(inside):
            out[k] = R_bc.T @ inside.mean(axis=0)
    return out


def _row(k, rate, first, second, tilt_rad, surge_filter, distance_filter):
    valid = second is not None and second.valid
    twist = second.twist if valid else np.zeros(6)
    surge = float(motion.body_twist(twist, tilt_rad)[0]) if valid else 0.0
    distance_ok = first is not None and first.distance_valid
    distance = first.distance_m if distance_ok else 0.0
    return {
        "t": k / rate, **dict(zip("uvwpqr", map(float, twist))), "distance_m": distance,
        "n_points": second.n_inliers if valid else 0, "valid": bool(valid),
        "surge_filtered_m_s": surge_filter.step(surge if valid else None),
        "distance_filtered_m": distance_filter.step(distance if distance_ok else None),
        "surge_m_s": surge, "distance_valid": bool(distance_ok),
        "altitude_m": first.altitude_m if distance_ok else 0.0,
        "n_features": second.n_features if second else 0,
        "n_stereo": second.n_stereo if second else 0,
        "n_tracked": second.n_tracked if second else 0,
        "reason": second.reason if second else "unreadable frame",
        "loop_ms": second.timings_ms["total"] if second else 0.0,
    }


def write(rows: list[dict], path: str | os.PathLike):
    """The estimate CSV, contract columns first, written atomically."""
    return tables.write_csv(rows, path, COLUMNS + EXTRA)


def stage_times(estimates) -> dict[str, np.ndarray]:
    """Per-stage times (ms) of a list of pipeline ``Estimate``s, as arrays."""
    return {stage: np.array([e.timings_ms[stage] for e in estimates])
            for stage in (*STAGES, "total")}
