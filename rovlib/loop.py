"""The closed loop of the paper's Fig. 11 in the simulator: stereo frames in, thruster commands out.

Every period (0.2 s, the paper's loop): render the stereo pair at the vehicle's pose → the vision
pipeline (``rovlib.pipeline``) → surge through the camera mount (eqs. 17–20) and distance from the
bottom → the paper's Kalman filters (eqs. 21–25) → three fuzzy PD controllers (heading on the
compass, surge and distance on the filtered vision measurements) → thruster mixing → the vehicle
for one period with the commands held. ``measurement="truth"`` feeds the controllers the true
values instead (no rendering: fast, for tuning).

Safety: when the vision gives no valid estimate the filters predict and the controllers receive
their filtered values; a controller whose measurement is missing holds its last command
(``rovlib.fuzzy``); nothing non-finite reaches a thruster (``rovlib.control``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from rovlib import control, filters, fuzzy, motion, pipeline
from rovlib.errors import RovlibError, require_positive
from rovlib.sim import recording
from rovlib.sim.disturbances import TetherDrag
from rovlib.sim.scenarios import Scenario
from rovlib.sim.sensors import Compass
from rovlib.sim.vehicle import PARAMETER_SETS, Vehicle

LOG_COLUMNS = ("t", "heading_setpoint_deg", "surge_setpoint_m_s", "distance_setpoint_m",
               "heading_deg", "surge_m_s", "distance_m", "compass_deg", "surge_raw_m_s",
               "surge_filtered_m_s", "distance_raw_m", "distance_filtered_m", "vision_valid",
               "yaw_command", "surge_command", "heave_command", "loop_ms")


@dataclass(frozen=True)
class LoopSettings:
    """How the loop runs: period (s), measurement source, vehicle, rig, pipeline, factors."""

    period_s: float = 0.2
    measurement: str = "stereo"  # or "truth"
    method: str = "stereo"  # the vision method: "stereo" (the paper's) or "stereo-vo" (baseline)
    vehicle: str = "videoray"
    rig: recording.Rig = recording.Rig()
    pipeline: pipeline.PipelineConfig = pipeline.FAST
    factors: dict = field(default_factory=dict)  # controller name -> (ke, kd, ku) overrides
    seed: int = 0


@dataclass
class Log:
    """One row per loop, columns as ``LOG_COLUMNS`` (arrays after ``finish``)."""

    columns: dict = field(default_factory=lambda: {c: [] for c in LOG_COLUMNS})

    def add(self, **values):
        for key in LOG_COLUMNS:
            self.columns[key].append(values[key])

    def __getitem__(self, key: str) -> np.ndarray:
        return np.asarray(self.columns[key], float)

    def __len__(self) -> int:
        return len(self.columns["t"])


def controllers(settings: LoopSettings) -> dict[str, fuzzy.FuzzyPD]:
    """The three fuzzy PD controllers with the paper's factors, or the settings' overrides."""
    made = {}
    for name, preset in (("heading", fuzzy.HEADING), ("surge", fuzzy.SURGE),
                         ("distance", fuzzy.DISTANCE)):
        factors = settings.factors.get(name)
        made[name] = preset.controller(settings.period_s) if factors is None else \
            preset.controller(settings.period_s, scaling=tuple(factors))
    return made


def run(scenario: Scenario, duration: float | None = None, settings: LoopSettings = LoopSettings(),
        progress: bool = False) -> Log:
    """Fly ``scenario`` in closed loop and return the log (see the module docstring)."""
    duration = scenario.duration_s if duration is None else require_positive("duration", duration)
    if settings.measurement not in ("stereo", "truth"):
        raise RovlibError(f"measurement must be 'stereo' or 'truth', got {settings.measurement!r}")
    if settings.vehicle not in PARAMETER_SETS:
        raise RovlibError(f"unknown vehicle {settings.vehicle!r}; known: {', '.join(PARAMETER_SETS)}")
    period = require_positive("period", settings.period_s)
    camera = recording.build_camera(settings.rig, settings.seed)
    vehicle = Vehicle(PARAMETER_SETS[settings.vehicle], dt=recording.PHYSICS_DT_S,
                      eta0=recording.start_pose(camera, scenario),
                      tether=TetherDrag(anchor_ned=(0.0, 0.0, 0.0), seed=settings.seed))
    layout = vehicle.layout
    compass = Compass(seed=settings.seed)
    vision = _vision(settings, camera.calibration, period) \
        if settings.measurement == "stereo" else None
    surge_filter = filters.PaperFilter(filters.SURGE, period)
    distance_filter = filters.PaperFilter(filters.DISTANCE, period)
    pd = controllers(settings)
    substeps = max(1, round(period / recording.PHYSICS_DT_S))
    log = Log()
    steps = int(math.floor(duration / period + 1e-9)) + 1
    for k in tqdm(range(steps), desc=scenario.name, disable=not progress):
        t = k * period
        eta, nu = vehicle.eta, vehicle.nu
        setpoints = scenario.setpoints(t)
        started = time.perf_counter()
        true_distance = recording.axis_distance(camera, eta)
        true_surge = float(nu[0])
        if vision is not None:
            left, right, _ = camera.render(eta)
            started = time.perf_counter()  # rendering is the world, not the loop
            estimate = vision.process(left, right)
            valid = estimate.valid
            surge_raw = float(motion.body_twist(estimate.twist, settings.rig.tilt_rad)[0]) \
                if valid else math.nan
            distance_raw = estimate.distance_m if estimate.distance_valid else math.nan
        else:
            valid, surge_raw, distance_raw = True, true_surge, true_distance
        surge = surge_filter.step(None if math.isnan(surge_raw) else surge_raw)
        distance = distance_filter.step(None if math.isnan(distance_raw) else distance_raw)
        heading_deg = math.degrees(compass.read(t, eta, nu).heading)
        yaw = pd["heading"].command(math.degrees(setpoints.heading_rad), heading_deg)
        surge_cmd = pd["surge"].command(setpoints.surge_m_s,
                                        surge if surge_filter.started else None)
        # distance error = setpoint - measured > 0: too close to the bottom -> rise (heave < 0)
        heave = -pd["distance"].command(setpoints.distance_m,
                                        distance if distance_filter.started else None)
        commands = control.normalised_mix(layout, surge_cmd, yaw, heave)
        loop_ms = (time.perf_counter() - started) * 1e3
        log.add(t=t, heading_setpoint_deg=math.degrees(setpoints.heading_rad),
                surge_setpoint_m_s=setpoints.surge_m_s, distance_setpoint_m=setpoints.distance_m,
                heading_deg=math.degrees(eta[5]), surge_m_s=true_surge, distance_m=true_distance,
                compass_deg=heading_deg, surge_raw_m_s=surge_raw, surge_filtered_m_s=surge,
                distance_raw_m=distance_raw, distance_filtered_m=distance,
                vision_valid=float(valid), yaw_command=yaw, surge_command=surge_cmd,
                heave_command=heave, loop_ms=loop_ms)
        for _ in range(substeps):
            vehicle.step(commands, kind="commands")
    return log


VISION_METHODS = ("stereo", "stereo-vo")


def _vision(settings: LoopSettings, calibration, period: float):
    """The vision front end of ``settings.method`` (``rovlib.baselines`` for the comparisons)."""
    if settings.method == "stereo":
        return pipeline.VisionPipeline(calibration, settings.pipeline, 1.0 / period)
    if settings.method == "stereo-vo":
        from rovlib.baselines.stereo_vo import StereoOdometry

        # keyframe matching needs every frame's descriptors: a tracking config (the default
        # FAST) gives way to the descriptor front end
        config = settings.pipeline if settings.pipeline.tracker == "descriptor" else \
            pipeline.DESCRIPTOR
        return StereoOdometry(calibration, config, 1.0 / period)
    raise RovlibError(f"unknown method {settings.method!r}; available: {', '.join(VISION_METHODS)}")


def iae(log: Log, quantity: str) -> float:
    """Integral of the absolute error, ∫|setpoint − true value| dt, over the log (paper §3).

    ``heading`` in degree-seconds (the error wrapped to ±180°), ``surge`` in metres
    ((m/s)·s), ``distance`` in metre-seconds.
    """
    columns = {"heading": ("heading_setpoint_deg", "heading_deg"),
               "surge": ("surge_setpoint_m_s", "surge_m_s"),
               "distance": ("distance_setpoint_m", "distance_m")}
    if quantity not in columns:
        raise RovlibError(f"unknown quantity {quantity!r}; known: {', '.join(columns)}")
    setpoint, value = (log[c] for c in columns[quantity])
    error = setpoint - value
    if quantity == "heading":
        error = (error + 180.0) % 360.0 - 180.0
    t = log["t"]
    return float(np.sum(np.abs(error[:-1]) * np.diff(t)))
