"""Visual odometry over a recorded stereo sequence: the vision pipeline, the body transform and the
paper's Kalman filters, one row per frame interval (the contract of the simulator's truth.csv).

Row k describes the interval k -> k+1: t = k / rate and dt = 1 / rate, or, for a recording with
stamps (a bag, a dataset: ``run(..., stamps_ns=...)``), frame k's time from the first frame and the
interval's real duration; u, v, w, p, q, r, the left camera's mean twist
over it in its own frame (OpenCV axes; m/s, rad/s); ``distance_m``, the distance from the bottom
along the left optical axis at frame k; ``n_points``, the tracked points the velocity rests on;
``valid``; then the surge speed (body x, through the camera tilt, ``rovlib.vision.motion.body_twist``) and
the distance after the paper's filters (eqs. 21–25), which predict only when a frame gives nothing.
Invalid rows carry zeros, never NaN.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable

import numpy as np
from tqdm.auto import tqdm

from rovlib.core import config, tables
from rovlib.estimation import filters
from rovlib.vision import motion
from rovlib.calibration.rectification import StereoCalibration
from rovlib.core.errors import RovlibError, require_positive
from rovlib.calibration.geometry import mount_rotation
from rovlib.core.images import read_gray
from rovlib.vision.pipeline import FAST, STAGES, PipelineConfig, VisionPipeline

COLUMNS = ("t", "u", "v", "w", "p", "q", "r", "distance_m", "n_points", "valid",
           "surge_filtered_m_s", "distance_filtered_m")
EXTRA = ("dt", "surge_m_s", "distance_valid", "altitude_m", "n_features", "n_stereo", "n_tracked",
         "reason", "loop_ms")


def run(pairs: Iterable, calibration: StereoCalibration, rate_hz: float = config.FRAME_RATE_HZ,
        settings: PipelineConfig = FAST, tilt_rad: float = 0.0, progress: bool = False,
        on_skip: Callable[[str], None] | None = None, total: int | None = None,
        gyro: np.ndarray | None = None, stamps_ns=None) -> list[dict]:
    """Rows (see the module docstring) for stereo ``pairs``: (left, right) arrays or file paths.

    ``stamps_ns``: each pair's time in integer nanoseconds (any origin, increasing; a bag's
    header stamps, a dataset's frame times), for a recording whose intervals are not all
    1 / ``rate_hz``: the pipeline's velocity solve, its tests in m/s and rad/s and its prediction,
    and the filters then take each interval's own dt. Differences of integers, so an evenly
    stamped recording gives every dt, t and twist bit for bit as ``rate_hz`` does.

    An unreadable file is reported through ``on_skip`` and its frame counts as one without an
    estimate (the filters predict across it). ``gyro``: the left camera's mean rate over each
    interval (``interval_gyro``), for a configuration that takes one (``pipeline.FAST_GYRO``).
    """
    rate_hz = require_positive("frame rate", rate_hz)
    times, steps = _clock(stamps_ns, rate_hz)
    pipeline = VisionPipeline(calibration, settings, rate_hz)
    surge_filter = filters.PaperFilter(filters.SURGE, 1.0 / rate_hz)
    distance_filter = filters.PaperFilter(filters.DISTANCE, 1.0 / rate_hz)
    note = on_skip or (lambda message: None)
    rows, previous = [], None
    for k, (left, right) in enumerate(tqdm(pairs, total=total, desc="odometry",
                                           disable=not progress)):
        try:
            if not isinstance(left, np.ndarray):
                left, right = read_gray(left), read_gray(right)
            rates = gyro[k - 1] if gyro is not None and 0 < k <= len(gyro) else None
            if steps is not None and k > 0:
                # VisionPipeline reads self.dt afresh in every solve and prediction (its
                # velocity is the displacement over dt; nothing is derived from it at
                # construction), so this pair is measured over its own interval
                pipeline.dt = steps[k - 1]
            estimate = pipeline.process(left, right, gyro=rates)
        except RovlibError as error:
            note(f"frame {k}: {error}")
            pipeline.reset()
            estimate = None
        if k > 0:
            if steps is not None:
                surge_filter.retime(steps[k - 1])
                distance_filter.retime(steps[k - 1])
            t, dt = ((k - 1) / rate_hz, 1.0 / rate_hz) if steps is None else \
                (times[k - 1], steps[k - 1])
            rows.append(_row(t, dt, previous, estimate, tilt_rad, surge_filter,
                             distance_filter))
        previous = estimate
    return rows


def interval_gyro(imu: np.ndarray, frames: int, rate_hz: float, tilt_rad: float = 0.0) -> np.ndarray:
    """The left camera's mean angular rate over each interval k -> k+1 (frames - 1 rows, rad/s, in
    its own axes) from gyro samples ``imu`` (rows t, gx, gy, gz in body axes on the frames' clock,
    t = k / rate_hz: imu.csv, ``rovlib.sim.recording.IMU_COLUMNS``): the mean of the samples within
    the interval, turned through the mount (ω_c = R_bcᵀ ω_b, eq. 17); NaN (vision alone) where
    an interval has none."""
    imu = np.asarray(imu, float)
    if imu.ndim != 2 or imu.shape[1] < 4 or not np.isfinite(imu[:, :4]).all():
        raise RovlibError("gyro samples must be finite rows (t, gx, gy, gz, ...)")
    R_bc = mount_rotation(tilt_rad)
    edges = np.arange(frames) / require_positive("frame rate", rate_hz)
    which = np.searchsorted(edges, imu[:, 0], side="right") - 1
    out = np.full((max(frames - 1, 0), 3), np.nan)
    for k in range(frames - 1):
        inside = imu[which == k, 1:4]
        if len(inside):
            out[k] = R_bc.T @ inside.mean(axis=0)
    return out


def _clock(stamps_ns, rate_hz):
    """(t from the first frame, dt of each interval), in s, from integer nanosecond stamps; or
    (None, None) without stamps (t = k / rate_hz)."""
    if stamps_ns is None:
        return None, None
    stamps = np.asarray(stamps_ns)
    if stamps.ndim != 1 or not np.issubdtype(stamps.dtype, np.integer):
        raise RovlibError("frame stamps must be one integer (ns) per pair")
    steps = np.diff(stamps)
    if (steps <= 0).any():
        k = int(np.flatnonzero(steps <= 0)[0])
        raise RovlibError(f"frame stamps must increase: frame {k + 1} is at {stamps[k + 1]} ns, "
                          f"not after frame {k}'s {stamps[k]} ns")
    # integer differences, then one division: each value the float nearest the true one
    return [float(s - stamps[0]) / 1e9 for s in stamps], [float(d) / 1e9 for d in steps]


def _row(t, dt, first, second, tilt_rad, surge_filter, distance_filter):
    valid = second is not None and second.valid
    twist = second.twist if valid else np.zeros(6)
    surge = float(motion.body_twist(twist, tilt_rad)[0]) if valid else 0.0
    distance_ok = first is not None and first.distance_valid
    distance = first.distance_m if distance_ok else 0.0
    return {
        "t": t, **dict(zip("uvwpqr", map(float, twist))), "distance_m": distance,
        "n_points": second.n_inliers if valid else 0, "valid": bool(valid),
        "surge_filtered_m_s": surge_filter.step(surge if valid else None),
        "distance_filtered_m": distance_filter.step(distance if distance_ok else None),
        "dt": dt, "surge_m_s": surge, "distance_valid": bool(distance_ok),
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
