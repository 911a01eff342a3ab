"""Fly a scenario in the simulator and record what the stereo rig sees, with ground truth.

``simulate`` writes a folder that the vision pipeline reads like a real recording:

    left/0000.png ...    right/0000.png ...    calib.yaml    truth.csv    imu.csv

``truth.csv`` has one row per frame interval k -> k+1, with t = k / rate and the left camera's own
velocity over that interval, in its own frame (OpenCV axes: x right, y down, z forward along the
optical axis): u, v, w (m/s) and p, q, r (rad/s), and ``distance_m``, the distance from the bottom
along the left optical axis at frame k. The velocity is the mean over the interval, from the
camera's poses at k and k+1 (R world <- camera, p the optical centre): the twist that carries camera
k to camera k+1 in Δt if it is held constant, the logarithm of their relative pose in SE(3),

    ω = log(R_kᵀ R_{k+1}) / Δt,    v = V(ω Δt)⁻¹ R_kᵀ (p_{k+1} − p_k) / Δt,

with V(θ) = I + (1 − cos|θ|)/|θ|² [θ]× + (|θ| − sin|θ|)/|θ|³ [θ]×² (a rotating camera's displacement
curves; Barfoot, "State Estimation for Robotics", 2017, §7.1.3). It is what a frame-to-frame
estimate such as the paper's eq. (16) with the mean Jacobian measures. Without V⁻¹, R_kᵀ Δp / Δt
(the mean velocity in camera k's axes) differs from it by ½ ω × v Δt: 3 mm/s in a 13°/s turn at
0.15 m/s, 30 mm/s in the 52°/s heading steps. Further columns give the vehicle's state and the
setpoints at frame k. ``imu.csv`` is the accelerometer and gyro of the vehicle's inertial unit
(``rovlib.sim.sensors.InertialUnit``, 100 Hz, body axes, specific force; ``write_imu``), the stream
ORB-SLAM3's monocular-inertial mode is fed.

The vehicle is flown by the simulator's reference autopilot on the true state
(``rovlib.sim.autopilot``), updated once per frame like the paper's 200 ms loop, with the physics
integrated at 10 ms. The output folder appears only when complete (written under a temporary name
and renamed), so an interrupted run leaves no partial recording behind.
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from rovlib.core import config, kinematics
from rovlib.core.errors import RovlibError, require_non_negative, require_positive
from rovlib.control.missions import Scenario
# truth.csv's reader lives with the truth contract (a recording's file, not the simulator's);
# kept importable from here
from rovlib.recordings.sequences import csv_numbers as _numbers, read_truth  # noqa: F401 (kept importable)
from rovlib.sim.autopilot import Autopilot
from rovlib.sim.optics import CLEAR_WATER, POOL, TURBID
from rovlib.sim.camera import Lasers, Mount, StereoCamera, simulated_calibration
from rovlib.sim.disturbances import TetherDrag
from rovlib.sim.scene import Seabed, euvp_texture
from rovlib.sim.sensors import InertialUnit
from rovlib.sim.vehicle import PARAMETER_SETS, Vehicle

PHYSICS_DT_S = 0.01
# the pool: a flat bottom 2.0 m below the surface (the paper's pool depth is not given; any depth
# deeper than the vehicle's envelope behaves the same for a downward camera)
POOL_DEPTH_M = 2.0
WATER = {"clear": CLEAR_WATER, "pool": POOL, "turbid": TURBID}
TRUTH_COLUMNS = ("t", "u", "v", "w", "p", "q", "r", "distance_m")
IMU_COLUMNS = ("t", "gx", "gy", "gz", "ax", "ay", "az")
EXTRA_COLUMNS = ("x_m", "y_m", "depth_m", "roll_deg", "pitch_deg", "heading_deg", "surge_m_s",
                 "heading_setpoint_deg", "surge_setpoint_m_s", "distance_setpoint_m")


@dataclass(frozen=True)
class Rig:
    """How the stereo rig is built: baseline (m), tilt (rad), water preset name, whether the
    left camera carries the two parallel laser pointers (``rovlib.sim.camera.Lasers()``), and the
    simulated condition (``rovlib.sim.conditions``: a name such as ``"relief"`` or
    ``"relief+blur-10ms"``, or a ``Condition``; ``"pool"`` changes nothing)."""

    baseline_m: float = config.STEREO_BASELINE_M
    tilt_rad: float = 0.0
    water: str = "pool"
    lasers: bool = False
    condition: object = "pool"


@dataclass
class Frame:
    """One frame of a flight: time, vehicle state, setpoints, left camera pose, distance."""

    t: float
    eta: np.ndarray
    nu: np.ndarray
    setpoints: object
    left_rotation: np.ndarray
    left_position: np.ndarray
    distance_m: float
    images: tuple[np.ndarray, np.ndarray] | None = None


def build_camera(rig: Rig | None = Rig(), seed: int = 0,
                 seabed: Seabed | None = None) -> StereoCamera:
    """The simulated stereo camera over the pool floor (EUVP texture) for ``rig`` (None: the
    default ``Rig()``, as ``rovlib.live.loop_settings.LoopSettings.rig`` leaves it), with its condition applied
    (``rovlib.sim.conditions``): the floor (unless ``seabed`` is given), the optics, the
    calibration reported to the method (``StereoCamera.reported_calibration``; the images are
    rendered with the true one), the exposure time and the trigger skew."""
    from rovlib.sim.conditions import condition as named_condition

    rig = Rig() if rig is None else rig
    if rig.water not in WATER:
        raise RovlibError(f"unknown water {rig.water!r}; known: {', '.join(WATER)}")
    condition = named_condition(rig.condition)
    if seabed is None:
        floor = {"texture": euvp_texture(seed=seed)}
        if condition.floor is not None:
            floor.update(condition.floor(seed))
        seabed = Seabed(depth=POOL_DEPTH_M, **floor)
    calibration = simulated_calibration(baseline=rig.baseline_m)
    optics = WATER[rig.water]
    if condition.optics is not None:
        optics = condition.optics(optics)
    reported = None if condition.calibration is None else condition.calibration(calibration, seed)
    return StereoCamera(calibration, seabed, Mount(tilt_rad=rig.tilt_rad), optics,
                        seed=seed, lasers=Lasers() if rig.lasers else None,
                        exposure_s=condition.exposure_s, trigger_skew_s=condition.trigger_skew_s,
                        reported_calibration=reported)


def axis_distance(camera: StereoCamera, eta: np.ndarray) -> float:
    """Distance from the left optical centre to the bottom along its optical axis (m)."""
    (R, p), _ = camera.poses(eta)
    axis = R[:, 2]
    if axis[2] <= 1e-6:
        raise RovlibError("the left optical axis points at or above the horizon")
    t = (camera.seabed.depth_at(p[0], p[1]) - p[2]) / axis[2]
    for _ in range(6):  # fixed point on a relief: the bottom depth where the axis now lands
        x, y = p[:2] + t * axis[:2]
        t = (camera.seabed.depth_at(x, y) - p[2]) / axis[2]
    return float(t)


def start_pose(camera: StereoCamera, scenario: Scenario) -> np.ndarray:
    """Vehicle pose at rest at the first setpoints: heading, and the first distance."""
    first = scenario.setpoints(0.0)
    eta = np.array([0.0, 0.0, 0.0, 0.0, 0.0, first.heading_rad])
    for _ in range(4):  # depth such that the optical-axis distance equals the setpoint
        eta[2] += axis_distance(camera, eta) - first.distance_m
    return eta


def fly(scenario: Scenario, duration: float | None = None, rate_hz: float = config.FRAME_RATE_HZ,
        rig: Rig = Rig(), seed: int = 0, render: bool = True, params: str = "videoray",
        camera: StereoCamera | None = None, inertial: InertialUnit | None = None
        ) -> Iterator[Frame]:
    """Frames of the vehicle flying ``scenario`` under the reference autopilot, one per 1/rate_hz s.

    With ``render`` the stereo pair of each frame comes along (``Frame.images``). ``inertial``,
    if given, is sampled at every physics step (``drain`` it for the samples since a frame).
    """
    duration = scenario.duration_s if duration is None else require_positive("duration", duration)
    rate_hz = require_positive("frame rate", rate_hz)
    if params not in PARAMETER_SETS:
        raise RovlibError(f"unknown vehicle {params!r}; known: {', '.join(PARAMETER_SETS)}")
    camera = camera or build_camera(rig, seed)
    eta0 = start_pose(camera, scenario)
    vehicle = Vehicle(PARAMETER_SETS[params], dt=PHYSICS_DT_S, eta0=eta0,
                      tether=TetherDrag(anchor_ned=(0.0, 0.0, 0.0), seed=seed))
    autopilot = Autopilot()
    period = 1.0 / rate_hz
    substeps = max(1, round(period / PHYSICS_DT_S))
    frames = int(math.floor(duration * rate_hz + 1e-9)) + 1
    previous_distance = None
    for k in range(frames):
        t = k * period
        eta, nu = vehicle.eta, vehicle.nu
        setpoints = scenario.setpoints(t)
        (R, p), _ = camera.poses(eta)
        images = None
        if render:  # the renderer measures the distance as it traces the rays
            left, right, truth = camera.render(eta, nu=nu)
            images, distance = (left, right), truth.distance_m
        else:
            distance = axis_distance(camera, eta)
        yield Frame(t, eta.copy(), nu.copy(), setpoints, R, p, distance, images)
        rate_of_distance = 0.0 if previous_distance is None else \
            (distance - previous_distance) / period
        previous_distance = distance
        surge, yaw, heave = autopilot.demands(setpoints, eta[5], nu[5], nu[0], distance,
                                              rate_of_distance, period)
        commands = vehicle.layout.mix(surge=surge, yaw=yaw, heave=heave)
        for _ in range(substeps):
            before = vehicle.nu
            vehicle.step(commands, kind="commands")
            if inertial is not None:  # ν̇ over the step, for the specific force
                inertial.read(vehicle.t, vehicle.eta, vehicle.nu,
                              (vehicle.nu - before) / PHYSICS_DT_S)


def interval_twist(first: Frame, second: Frame) -> np.ndarray:
    """(u, v, w, p, q, r) of the left camera from frame ``first`` to ``second``, in its own
    frame at ``first`` (see the module docstring; ``rovlib.core.kinematics.interval_twist``)."""
    return kinematics.interval_twist(first.left_rotation, first.left_position,
                                     second.left_rotation, second.left_position,
                                     second.t - first.t)


def truth_rows(frames: list[Frame]) -> list[dict]:
    """The rows of truth.csv for consecutive frames."""
    rows = []
    for first, second in zip(frames, frames[1:]):
        twist = interval_twist(first, second)
        eta, s = first.eta, first.setpoints
        rows.append({
            **dict(zip(TRUTH_COLUMNS, (first.t, *twist, first.distance_m))),
            "x_m": eta[0], "y_m": eta[1], "depth_m": eta[2],
            "roll_deg": math.degrees(eta[3]), "pitch_deg": math.degrees(eta[4]),
            "heading_deg": math.degrees(eta[5]) % 360.0, "surge_m_s": first.nu[0],
            "heading_setpoint_deg": math.degrees(s.heading_rad) % 360.0,
            "surge_setpoint_m_s": s.surge_m_s, "distance_setpoint_m": s.distance_m})
    return rows


def check_output_folder(out: str | os.PathLike) -> Path:
    """The folder a recording can be written to (absent or empty), or a RovlibError why not."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise RovlibError(f"{out} already exists and is not an empty folder: choose another --out")
    if not out.parent.is_dir():
        raise RovlibError(f"folder {out.parent} for the recording does not exist")
    return out


def simulate(scenario: Scenario, out: str | os.PathLike, duration: float | None = None,
             rate_hz: float = config.FRAME_RATE_HZ, rig: Rig = Rig(), seed: int = 0,
             progress: bool = True) -> Path:
    """Fly ``scenario`` and write the recording folder ``out`` (see the module docstring)."""
    out = check_output_folder(out)
    duration = scenario.duration_s if duration is None else require_positive("duration", duration)
    rate_hz = require_positive("frame rate", rate_hz)
    camera = build_camera(rig, seed)  # before the folder: a bad condition leaves nothing behind
    temporary = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        (temporary / "left").mkdir()
        (temporary / "right").mkdir()
        camera.reported_calibration.save(temporary / "calib.yaml")  # a condition's, if any
        frames, samples = [], []
        total = int(math.floor(duration * rate_hz + 1e-9)) + 1
        unit = InertialUnit(seed=seed + 3)  # as the loop's vehicle seeds it
        for k, frame in enumerate(tqdm(fly(scenario, duration, rate_hz, rig, seed, camera=camera,
                                           inertial=unit),
                                       total=total, desc=scenario.name, disable=not progress)):
            samples += unit.drain()
            for side, image in zip(("left", "right"), frame.images):
                if not cv2.imwrite(str(temporary / side / f"{k:04d}.png"), image):
                    raise RovlibError(f"could not write {temporary / side / f'{k:04d}.png'}")
            frame.images = None  # the pixels are on disk; keep only the truth in memory
            frames.append(frame)
        write_truth(truth_rows(frames), temporary / "truth.csv")
        write_imu([x for x in samples if x.time <= frames[-1].t + 1e-9], temporary / "imu.csv")
        if out.exists():
            out.rmdir()  # empty, checked above
        os.replace(temporary, out)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return out


def write_truth(rows: list[dict], path: Path) -> None:
    """truth.csv: the contract columns, then the extra ones."""
    with open(path, "w", newline="") as file:
        writer = csv.DictWriter(file, TRUTH_COLUMNS + EXTRA_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: f"{v:.9g}" for k, v in row.items()})


def write_imu(samples, path: Path) -> None:
    """imu.csv: one row per accelerometer and gyro sample, ``IMU_COLUMNS``: time (s, the frames'
    clock), gyro (rad/s) and specific force (m/s²) in body axes (x forward, y starboard, z down;
    ``rovlib.core.measurements.InertialSample``), at the unit's rate (100 Hz)."""
    with open(path, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(IMU_COLUMNS)
        for x in samples:
            writer.writerow([f"{v:.9g}" for v in (x.time, *x.angular_rate, *x.specific_force)])


def read_imu(path: str | os.PathLike) -> np.ndarray:
    """imu.csv as an N x 7 array, rows (t, gx, gy, gz, ax, ay, az): what ORB-SLAM3's
    monocular-inertial mode takes (``rovlib.methods.orbslam3_mono``)."""
    with open(path, newline="") as file:
        reader = csv.reader(file)
        header = tuple(next(reader, ()))
        if header != IMU_COLUMNS:
            raise RovlibError(f"{path} is no imu.csv: its header is {','.join(header)!r}, not "
                              f"{','.join(IMU_COLUMNS)!r}")
        rows = []
        for number, row in enumerate(reader, start=2):
            rows.append(_numbers(path, number, row, len(IMU_COLUMNS)))
        return np.array(rows, float).reshape(-1, 7)


def fly_window(scenario: Scenario, start_s: float, frames: int,
               rate: float = config.FRAME_RATE_HZ, camera: StereoCamera | None = None,
               seed: int = 0) -> list[Frame]:
    """``frames`` rendered frames of ``scenario`` from ``start_s`` on (e.g. around a heading step).

    The flight is the same as ``fly``'s (the autopilot flies on the true state, never on images),
    so it is flown without rendering up to the window and only the window is rendered; each frame's
    distance is then the renderer's own.
    """
    if int(frames) < 1:
        raise RovlibError(f"frames must be at least 1, got {frames!r}")
    camera = camera or build_camera(seed=seed)
    first = int(round(require_non_negative("start_s", start_s) * rate))
    window = []
    for k, frame in enumerate(fly(scenario, (first + frames - 1) / rate + 1e-9, rate,
                                  seed=seed, render=False, camera=camera)):
        if k >= first:
            left, right, truth = camera.render(frame.eta, nu=frame.nu)
            frame.images, frame.distance_m = (left, right), truth.distance_m
            window.append(frame)
    return window[:frames]
