"""Trajectories out, in the TUM format that evo and the SLAM papers score (Sturm et al., "A
benchmark for the evaluation of RGB-D SLAM systems", IROS 2012): one pose per line,
``timestamp tx ty tz qx qy qz qw`` (seconds, metres, unit quaternion with w last).

- ``odometry_poses``: the left camera's poses from ``rovlib odometry``'s rows, relative to its
  pose at the first frame (camera axes of that frame, OpenCV: x right, y down, z forward). Each
  interval's twist (v, ω) is the one ``truth.csv`` defines, the SE(3) logarithm of the relative
  pose over Δt (``rovlib.core.kinematics.interval_twist``), so it is undone exactly:
  R_{k+1} = R_k exp([ω Δt]×), p_{k+1} = p_k + R_k J_l(ω Δt) v Δt. An invalid interval (zeros in
  the rows) adds no motion: the pose is held across it.
- ``run_log_poses``: the vehicle's dead-reckoned track from a live run log: the filtered surge
  along the compass heading in the horizontal plane (NED, from the first loop), the pressure depth
  (from the first loop's) as z, the heading as the only rotation (roll and pitch are not in the
  log). A loop without a compass or surge adds no motion. A track from what the loop measured,
  not a pose estimate.
- ``ape_rmse`` / ``rpe_rmse``: rovlib's own scores, as evo defines them for the translation part
  without alignment (both trajectories start at the identity): APE = RMS of ‖p_est − p_ref‖; RPE
  over ``delta`` frames = RMS of the translation of (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j), j = i + delta.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from rovlib.core.errors import RovlibError
from rovlib.core.kinematics import left_jacobian


def odometry_poses(rows, rate_hz: float | None) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(t, R, p) of the left camera at every frame: the first at t = 0, then one per row; each
    interval 1 / ``rate_hz`` long, or, with ``rate_hz`` None, its row's own ``t`` and ``dt`` (a
    recording with stamps, ``rovlib.estimation.odometry.run``)."""
    R, p = np.eye(3), np.zeros(3)
    poses = [(float(rows[0]["t"]) if rate_hz is None and rows else 0.0, R, p)]
    for k, row in enumerate(rows):
        dt = 1.0 / rate_hz if rate_hz is not None else float(row["dt"])
        v = np.array([row["u"], row["v"], row["w"]], float)
        omega = np.array([row["p"], row["q"], row["r"]], float)
        if not (row["valid"] and np.all(np.isfinite(v)) and np.all(np.isfinite(omega))):
            v, omega = np.zeros(3), np.zeros(3)
        theta = omega * dt
        p = p + R @ (left_jacobian(theta) @ v) * dt
        R = R @ Rotation.from_rotvec(theta).as_matrix()
        poses.append(((k + 1) * dt if rate_hz is not None else float(row["t"]) + dt, R, p))
    return poses


def run_log_poses(record) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(t, R, p) of the vehicle from a run log (``rovlib.recordings.runlog.read_log``; module docstring)."""
    t = np.asarray(record["t"], float)
    heading = np.radians(np.asarray(record["compass_deg"], float))
    surge = np.asarray(record["surge_filtered_m_s"], float)
    depth = np.asarray(record["depth_sensor_m"], float)
    finite_depth = depth[np.isfinite(depth)]
    start_depth = finite_depth[0] if finite_depth.size else 0.0
    x = y = 0.0
    last_heading = heading[0] if np.isfinite(heading[0]) else 0.0
    poses = []
    for k in range(len(t)):
        if k:
            step = t[k] - t[k - 1]
            if np.isfinite(surge[k - 1]) and np.isfinite(heading[k - 1]):
                x += surge[k - 1] * math.cos(heading[k - 1]) * step
                y += surge[k - 1] * math.sin(heading[k - 1]) * step
        if np.isfinite(heading[k]):
            last_heading = heading[k]
        z = depth[k] - start_depth if np.isfinite(depth[k]) else (poses[-1][2][2] if poses else 0)
        poses.append((float(t[k]), Rotation.from_euler("z", last_heading).as_matrix(),
                      np.array([x, y, z])))
    return poses


def write_tum(poses, path: str | os.PathLike) -> Path:
    """``poses`` (t, R, p) as a TUM trajectory file; the folder must exist."""
    path = Path(path)
    if not path.parent.is_dir():
        raise RovlibError(f"folder {path.parent} for the TUM trajectory does not exist")
    lines = []
    for t, R, p in poses:
        q = Rotation.from_matrix(R).as_quat()  # x, y, z, w
        lines.append(" ".join(repr(float(v)) for v in (t, *p, *q)))
    partial = path.with_name(path.name + ".partial")
    partial.write_text("\n".join(lines) + "\n")
    partial.replace(path)
    return path


def read_tum(path: str | os.PathLike) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """A TUM trajectory file as (t, R, p); comment lines (#) are skipped."""
    poses = []
    for number, line in enumerate(Path(path).read_text().splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        values = line.split()
        if len(values) != 8:
            raise RovlibError(f"TUM trajectory {path} line {number}: {len(values)} values, not 8")
        t, x, y, z, qx, qy, qz, qw = map(float, values)
        poses.append((t, Rotation.from_quat([qx, qy, qz, qw]).as_matrix(), np.array([x, y, z])))
    return poses


def ape_rmse(estimate, reference) -> float:
    """RMS absolute translation error, pose by pose (same length, same times, no alignment)."""
    _same_times(estimate, reference)
    errors = [np.linalg.norm(p - q) for (_, _, p), (_, _, q) in zip(estimate, reference)]
    return float(np.sqrt(np.mean(np.square(errors))))


def rpe_rmse(estimate, reference, delta: int = 1) -> float:
    """RMS relative translation error over ``delta`` frames (evo's RPE, translation part)."""
    _same_times(estimate, reference)
    errors = []
    for i in range(len(estimate) - delta):
        j = i + delta
        relative = [_relative(poses[i], poses[j]) for poses in (estimate, reference)]
        (Re, pe), (Rr, pr) = relative
        errors.append(np.linalg.norm(Rr.T @ (pe - pr)))
    return float(np.sqrt(np.mean(np.square(errors))))


def _relative(first, second) -> tuple[np.ndarray, np.ndarray]:
    (_, R1, p1), (_, R2, p2) = first, second
    return R1.T @ R2, R1.T @ (p2 - p1)


def _same_times(estimate, reference) -> None:
    if len(estimate) != len(reference) or not np.allclose([e[0] for e in estimate],
                                                          [r[0] for r in reference], atol=1e-6):
        raise RovlibError("the trajectories must have the same poses' times to be compared")


__all__ = ["ape_rmse", "odometry_poses", "read_tum", "rpe_rmse", "run_log_poses", "write_tum"]
