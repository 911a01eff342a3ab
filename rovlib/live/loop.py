"""The closed loop of the paper's Fig. 11: stereo frames in, thruster commands out, every period.

One loop (``Pilot.step``), every ``period_s`` (0.2 s, the paper's): the latest stereo frame →
the vision method (``rovlib.vision.pipeline`` or a comparison method of ``rovlib.methods``) → surge
through the camera mount (eqs. 17–20) and distance from the bottom → the paper's Kalman filters
(eqs. 21–25) → three fuzzy PD controllers (heading on the compass, surge and distance on the
filtered vision measurements; Table 1) → thruster mixing (``rovlib.control.mixing``). ``fly`` runs it
against any stereo source (``rovlib.live.sources``: simulator, two cameras, a recording) and any
vehicle with the ``VehicleInterface`` shape (``rovlib.control.vehicles``); ``run`` builds the simulated
ones (``rovlib.live.sources.SimulatedSource``, ``rovlib.sim.simulated_vehicle``) for a scenario. Only
``run`` loads the simulator (and, for a peer method, ``with_peer_vocabulary``'s rendered training
frames): ``fly`` on a real vehicle does
not. On any vehicle but the simulator's the mission's heading setpoints are relative to the
heading at arming (``fly``, ``headings``).

Timing: the loop's own work (vision + filters + controllers; not rendering, which is the world)
is timed every loop and compared with the period — a deadline monitor that counts overruns. With
``realtime=True`` loops are paced by the wall clock; a late loop is never caught up by queueing:
the next loop takes whatever frame is newest (the source's ``read`` never blocks) and missed
ticks are counted. In simulation without ``realtime`` the world waits for the loop (lockstep), so
the results do not depend on the machine, and overruns are still counted from the measured times.

Degradation and safety, in order:

1. a frame missing, unsynchronised or giving no valid estimate: the filters predict, the surge
   and distance controllers hold their last command (``rovlib.control.fuzzy``: for 1 s, then 0);
   heading control goes on from the compass;
2. no valid velocity for ``vision_timeout_s``: the safe state — surge 0 and, with
   ``safe_mode="hold-depth"``, the depth when the distance was last valid (before any, the depth
   of the start) held on the pressure sensor (``"stop"``: all thrusters 0); status ``"safe: …"``.
   Vision coming back leaves it. A valid velocity but no valid distance for the timeout (the IMU
   method before its scale converges) keeps surge control and holds the depth instead (status
   ``"holding depth: …"``; with ``"stop"`` it is the safe state);
3. a NaN/inf sensor value is a missing reading (its controller holds, then 0);
4. nothing non-finite reaches a thruster (``rovlib.control.mixing.normalised_mix``; asserted every loop).

The run log (``rovlib.recordings.runlog``) is written as the loop runs, one flushed row per loop.

A peer method (``PEER_METHODS``: the real ORB-SLAM3 stereo, ``rovlib.methods.orbslam3``) runs in its own
process; the loop waits for its reply, so that wait is in the loop's vision time (``ms_vision``,
``ms_peer``; the peer's CPU per frame is ``ms_peer_cpu``). A peer that dies or hangs gives
invalid estimates (the degradation above, never NaN), and the process is ended with the run,
however the run ends (an error, ``KeyboardInterrupt``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
from tqdm.auto import tqdm

from rovlib.control import mixing as control, fuzzy, preset as rovlib_control
from rovlib.core import config
from rovlib.estimation import filters
from rovlib.vision import motion, pipeline
from rovlib.control.allocation import LAYOUTS
from rovlib.core.errors import RovlibError, require_non_negative, require_positive
from rovlib.calibration.geometry import mount_rotation
from rovlib.estimation.imu_noise import DATASHEET, ImuNoise
from rovlib.core.measurements import InertialSample
from rovlib.control.missions import Scenario, Setpoints
from rovlib.calibration.rig import Lasers, Mount
# the vehicle side (and, loaded only when asked for, the simulator's SimulatedVehicle and
# BOTTOM_CLEARANCE_M: ``__getattr__`` below)
from rovlib.control.vehicles import Readings, VehicleInterface
# Nothing of the simulator (``rovlib.sim``) is imported here at the top: ``run`` loads it, so that
# a run on a real vehicle (``fly`` with a MAVLink vehicle and cameras) loads no simulator module
# (tests/test_real_run_imports.py).
if TYPE_CHECKING:  # the simulated rig's type, for readers and type checkers only
    from rovlib.sim import recording

VISION_METHODS = ("stereo", "laser", "stereo-vo", "imu")  # the paper's four, in its order
# methods run by an external peer process: the real ORB-SLAM3 stereo, the paper's
# "SLAM stereo" itself (``rovlib.methods.orbslam3``; needs ``make peers``), beside the analogue stereo-vo
PEER_METHODS = ("orbslam3-stereo", "orbslam3-mono-laser", "orbslam3-mono-imu")
# methods whose vehicle carries the two laser pointers, and those fed the accelerometer and gyro
LASER_METHODS = ("laser", "orbslam3-mono-laser")
INERTIAL_METHODS = ("imu", "orbslam3-mono-imu")
SAFE_MODES = ("hold-depth", "stop")
# heading setpoints: the mission's plus the heading at arming, or as they are ("absolute": the
# simulator's); ``fly``'s docstring
HEADING_REFERENCES = ("arming", "absolute")
ARMING_HEADING_WAIT_S = 1.0  # at most, for the first finite compass reading after arming
ARMING_HEADING_POLL_S = 0.05  # between readings meanwhile (each NaN one is counted by a vehicle)
INTEGRAL_LIMIT = 0.5  # the integral term's share of the surge command, at most
FUZZY_ENGINES = ("lookup", "skfuzzy")
STAGE_COLUMNS = tuple(f"ms_{s}" for s in pipeline.STAGES) + ("ms_vision", "ms_filters",
                                                              "ms_control")
# a peer method's round trip through the pipe (wall, inside ms_vision) and the peer's CPU time for
# the frame over all its threads; NaN for the in-process methods
PEER_COLUMNS = ("ms_peer", "ms_peer_cpu")
LOG_COLUMNS = ("t", "wall_s", "heading_setpoint_deg", "surge_setpoint_m_s",
               "distance_setpoint_m", "heading_deg", "surge_m_s", "distance_m", "compass_deg",
               "depth_sensor_m", "surge_raw_m_s", "surge_filtered_m_s", "distance_raw_m",
               "distance_filtered_m", "vision_valid", "distance_valid", "frame_ok", "safe",
               "overrun", "yaw_command", "surge_command", "heave_command", "n_features",
               "n_tracked", "loop_ms", "loop_cpu_ms") + STAGE_COLUMNS + PEER_COLUMNS + ("status",)


@dataclass(frozen=True)
class LoopSettings:
    """How the loop runs. ``measurement="truth"`` feeds the controllers the true values (no
    rendering: fast, for tuning); ``fuzzy="skfuzzy"`` evaluates scikit-fuzzy live each loop
    (the paper's way) instead of the lookup surface."""

    period_s: float = config.LOOP_PERIOD_S
    measurement: str = "stereo"  # or "truth"
    method: str = "stereo"  # a VISION_METHODS or PEER_METHODS name
    vehicle: str = "videoray"  # its thruster layout, a rovlib.control.allocation.LAYOUTS name
    # the simulated rig (``rovlib.sim.recording.Rig``: baseline, tilt, water, condition) that
    # ``run`` flies; None: its default. Only the simulator reads it: a real run's camera sits
    # where its mount says (``fly(mount=)``, else the source's camera's)
    rig: recording.Rig | None = None
    pipeline: pipeline.PipelineConfig = pipeline.FAST
    factors: dict = field(default_factory=dict)  # controller name -> (ke, kd, ku) overrides
    seed: int = 0
    fuzzy: str = "lookup"
    vision_timeout_s: float = 2.0
    safe_mode: str = "hold-depth"
    max_speed_m_s: float = 1.5  # above the top speed of inspection-class ROVs (Pro III: 1.3 m/s)
    surge_integral: float = 0.0  # k_i (command per m): integral action on surge, beyond the paper
    imu_filter: dict = field(default_factory=dict)  # ScaleFilter overrides for the IMU method
    # the inertial unit's datasheet noise the IMU methods are given (``rovlib.estimation.imu_noise``; the
    # simulator's unit keeps its own, the world's); ``imu_filter`` overrides it for the analogue
    imu_noise: ImuNoise = DATASHEET
    vocabulary: str | None = None  # ORB-SLAM3's DBoW2 file for a peer method (run resolves it)
    # the frames/s a peer method sees (a whole multiple of the loop's rate; None: the loop's for
    # orbslam3-stereo, 20 for the monocular peers, ``rovlib.methods.orbslam3_mono``)
    peer_rate_hz: float | None = None
    # "paper": the paper's three fuzzy PD controllers (Tables 2-5 as published here); "rovlib":
    # gyro-aided heading, fuzzy PD + I with feedforward, no setpoint kicks (rovlib.control.preset)
    controller: str = "paper"
    gains: dict = field(default_factory=dict)  # rovlib preset: rovlib_control.Gains overrides
    # rovlib preset: the plant model it is given (rovlib.control.vehicle_model.VehicleModel, the user's
    # file): its gains and feedforwards come from it; None: default gains, no feedforward.
    # Never the simulator's own parameters: ``vehicle`` names the simulated hull only.
    model: object = None

    def check(self) -> "LoopSettings":
        require_positive("period", self.period_s)
        if self.controller not in rovlib_control.PRESETS:
            raise RovlibError(f"unknown controller preset {self.controller!r}; known: "
                              f"{', '.join(rovlib_control.PRESETS)}")
        if self.controller == "rovlib":
            rovlib_control.gains(self.gains)
        if self.model is not None:
            self.model.check()
        require_non_negative("vision timeout", self.vision_timeout_s)
        require_non_negative("surge integral gain", self.surge_integral)
        for name, value, known in (("measurement", self.measurement, ("stereo", "truth")),
                                   ("method", self.method, VISION_METHODS + PEER_METHODS),
                                   ("vehicle", self.vehicle, tuple(LAYOUTS)),
                                   ("fuzzy engine", self.fuzzy, FUZZY_ENGINES),
                                   ("safe mode", self.safe_mode, SAFE_MODES)):
            if value not in known:
                raise RovlibError(f"unknown {name} {value!r}; known: {', '.join(known)}")
        if not isinstance(self.imu_noise, ImuNoise):
            raise RovlibError("imu_noise must be a rovlib.estimation.imu_noise.ImuNoise (imu_noise.load "
                              f"reads a Kalibr imu.yaml), got {type(self.imu_noise).__name__}")
        return self


def _nan(*shape):
    return lambda: np.full(shape, math.nan)


@dataclass(frozen=True)
class Decision:
    """What one loop decided, and why: commands, measurements, status, stage times (ms).

    The last six fields are what a sensor for an autopilot sends (a vehicle with ``sense``,
    ``rovlib.live.mavlink_sensor``; docs/ardusub.md), all NaN where the loop has none: the processed
    frame's time on the source's clock and the interval its velocity spans (s); the left
    camera's twist in body axes (u, v, w, p, q, r; m/s, rad/s: ``motion.body_twist`` through the
    mount's tilt, without the lever arm, which the autopilot takes as the sensor's position)
    when the velocity is valid, and its least-squares covariance (6 x 6, ``motion.
    body_covariance``) where the method gives one; the range (m) from the camera to the bottom
    along body z (down, what a downward rangefinder at the camera reads: ``pipeline.BottomPlane.
    range_along``) when the distance is valid, and its standard error."""

    commands: np.ndarray
    yaw: float
    surge: float
    heave: float
    surge_raw: float
    surge_filtered: float
    distance_raw: float
    distance_filtered: float
    vision_valid: bool
    distance_valid: bool
    safe: bool
    status: str
    n_features: int
    n_tracked: int
    timings_ms: dict
    frame_t: float = math.nan
    interval_s: float = math.nan
    body_twist: np.ndarray = field(default_factory=_nan(6))
    body_covariance: np.ndarray = field(default_factory=_nan(6, 6))
    bottom_range_m: float = math.nan
    bottom_range_std_m: float = math.nan


def controllers(settings: LoopSettings) -> dict[str, fuzzy.FuzzyPD]:
    """The three fuzzy PD controllers (+ the safe state's depth hold) with the paper's factors,
    or the settings' overrides; evaluated by the lookup surface or scikit-fuzzy live."""
    evaluate = None
    if settings.fuzzy == "skfuzzy":
        simulation = fuzzy.reference_controller()

        def evaluate(e, de):
            return fuzzy.reference_output(e, de, simulation)
    made = {}
    for name, preset in (("heading", fuzzy.HEADING), ("surge", fuzzy.SURGE),
                         ("distance", fuzzy.DISTANCE), ("depth", fuzzy.DISTANCE)):
        overrides = {"evaluate": evaluate}
        factors = settings.factors.get(name)
        if factors is not None:
            overrides["scaling"] = tuple(factors)
        if name == "depth":
            overrides.update(setpoint_range=None, name="depth hold")
        made[name] = preset.controller(settings.period_s, **overrides)
    return made


class Pilot:
    """One loop of the method (see the module docstring): ``step(t, frame, readings, setpoints)``.

    ``vision`` is the method's front end (``process(left, right) -> Estimate``); None measures
    nothing (``measurement="truth"``: pass ``truth=(surge, distance)`` to ``step``). In
    ``realtime`` a peer method is given up on after the vision timeout less one period (its
    ``timeout_s``; 10 s in lockstep, where the world waits for it), so that a hung peer brings
    the safe state within the vision timeout instead of holding the last command for 10 s.
    """

    def __init__(self, settings: LoopSettings, calibration, layout, mount: Mount | None = None,
                 realtime: bool = False):
        self.settings = settings.check()
        self.layout = layout
        # the left camera's mount: its tilt turns the camera's twist into the body's surge
        self.mount = mount or default_mount(settings)
        self.vision = None if settings.measurement == "truth" else \
            vision_method(settings, calibration, self.mount)
        if realtime and hasattr(self.vision, "timeout_s"):
            self.vision.timeout_s = min(self.vision.timeout_s,
                                        max(settings.vision_timeout_s - settings.period_s,
                                            settings.period_s))
        self.rejected_samples = 0
        self.surge_filter = filters.PaperFilter(filters.SURGE, settings.period_s)
        self.distance_filter = filters.PaperFilter(filters.DISTANCE, settings.period_s)
        self.pd = controllers(settings)
        self._last_valid_t = None  # of a valid velocity
        self._last_distance_t = None  # of a valid velocity and distance
        self._hold_depth = math.nan
        self._last_depth = math.nan
        self._last_images = None
        self._processed_t = None
        self._integral = 0.0  # ∫ surge error dt, for the optional integral action
        self._last_inertial_t = None  # the last inertial sample's time (rovlib preset's heading)
        # the gyro's samples since the last processed frame, for a pipeline that takes its rates
        # (``pipeline.FAST_GYRO``: ``settings.pipeline.gyro_std`` > 0)
        self._gyro_samples = [] if settings.pipeline.gyro_std > 0 and \
            isinstance(self.vision, pipeline.VisionPipeline) else None
        self.rovlib = rovlib_control.RovlibController(settings.period_s, settings.gains,
                                                      model=settings.model) \
            if settings.controller == "rovlib" else None

    def close(self) -> None:
        """End the vision method's resources (a peer method's process); idempotent."""
        close = getattr(self.vision, "close", None)
        if close is not None:
            close()

    def report(self) -> dict:
        """What the vision method says of itself for the run's summary (a peer's failure, lost
        frames, times), or {}."""
        report = getattr(self.vision, "report", None)
        return report() if report is not None else {}

    def _surge_integral(self, setpoint: float, measured: float | None, command: float) -> float:
        """The fuzzy PD's surge command plus k_i ∫e dt (``surge_integral``; 0, the paper's PD,
        by default). A PD must leave a steady error to push against the drag; the integral
        removes it. It integrates only on a valid measurement and is clamped to ±``INTEGRAL_
        LIMIT`` of the command (anti-windup)."""
        ki = self.settings.surge_integral
        if ki <= 0:
            return command
        if measured is not None:
            self._integral += (setpoint - measured) * self.settings.period_s
            self._integral = float(np.clip(self._integral, -INTEGRAL_LIMIT / ki,
                                           INTEGRAL_LIMIT / ki))
        return float(np.clip(command + ki * self._integral, -1.0, 1.0))

    def observe(self, sample) -> None:
        """A sensor sample for the vision method, if it takes them (the IMU methods)."""
        observe = getattr(self.vision, "observe", None)
        if observe is None:
            return
        try:
            observe(sample)
        except RovlibError:  # a NaN reading is a missing one: skipped and counted
            self.rejected_samples += 1

    def _interval_gyro(self, first: bool) -> np.ndarray | None:
        """The left camera's mean angular rate (rad/s, its own axes) since the last processed
        frame: the inertial unit's samples that arrived meanwhile (by arrival, not by their
        stamps: a vehicle's inertial clock need not be the cameras'), turned through the mount
        (ω_c = R_bcᵀ ω_b, eq. 17); None (vision alone) on the first frame or without a finite
        sample."""
        samples, self._gyro_samples = self._gyro_samples, []
        rates = [s.angular_rate for s in samples if np.all(np.isfinite(s.angular_rate))]
        if first or not rates:
            return None
        return mount_rotation(self.mount.tilt_rad).T @ np.mean(rates, axis=0)

    def _stuck(self, frame) -> str:
        """"left/right camera stuck" when an image repeats the last one byte for byte: a live
        camera's sensor noise never does, and a frozen image would give a confident wrong
        disparity (a wrong depth and speed) rather than no estimate."""
        if frame is None:
            return ""
        images = (frame.left, frame.right)
        previous, self._last_images = self._last_images, images
        if previous is None:
            return ""
        for side, image, before in zip(("left", "right"), images, previous):
            repeats = image is before or (image.shape == before.shape and
                                          np.array_equal(image, before))
            if repeats and image.size and image.min() != image.max():  # blank: vision says so
                return f"{side} camera stuck (image repeats)"
        return ""

    def step(self, t: float, frame, readings: Readings, setpoints: Setpoints,
             truth: tuple[float, float] | None = None, missing: str = "no frame") -> Decision:
        """One loop at time ``t``: ``frame`` (None if the source delivered none; ``missing``
        says why), the sensor ``readings``, the ``setpoints``; ``truth`` = (surge, distance) is
        used only with ``measurement="truth"``."""
        clock, cpu_clock = time.perf_counter(), time.process_time()
        settings = self.settings
        timings = {}
        estimate, frame_status = None, missing
        if self.vision is not None:
            for sample in readings.samples:
                self.observe(sample)
            if self._gyro_samples is not None:
                self._gyro_samples.extend(s for s in readings.samples
                                          if isinstance(s, InertialSample))
            stuck = self._stuck(frame)
            if frame is not None and frame.synchronised and not stuck:
                # after a missing frame the motion spans more than one period: the velocity is
                # the displacement over the time actually elapsed (the frames' own clock)
                self.vision.dt = settings.period_s if self._processed_t is None else \
                    max(float(frame.t) - self._processed_t, 1e-3)
                first = self._processed_t is None
                self._processed_t = float(frame.t)
                if getattr(self.vision, "timestamps", False):
                    estimate = self.vision.process(frame.left, frame.right, t=float(frame.t))
                elif self._gyro_samples is not None:
                    estimate = self.vision.process(frame.left, frame.right,
                                                   gyro=self._interval_gyro(first))
                else:
                    estimate = self.vision.process(frame.left, frame.right)
                timings.update(estimate.timings_ms)
                frame_status = estimate.reason
            elif frame is not None:
                frame_status = stuck or "unsynchronised pair"
        vision_done = time.perf_counter()
        if estimate is not None:
            valid, distance_ok = estimate.valid, estimate.distance_valid
            surge_raw = float(motion.body_twist(estimate.twist, self.mount.tilt_rad)[0]) \
                if valid else math.nan
            distance_raw = estimate.distance_m if distance_ok else math.nan
            # a measurement the vehicle cannot physically produce is a vision failure (e.g.
            # features matched across a gap too long to overlap), not a speed to chase
            if valid and abs(surge_raw) > settings.max_speed_m_s:
                valid, surge_raw = False, math.nan
                frame_status = f"implausible surge (> {settings.max_speed_m_s:g} m/s)"
        elif self.vision is None and truth is not None:
            valid = distance_ok = True
            surge_raw, distance_raw = truth
        else:
            valid = distance_ok = False
            surge_raw = distance_raw = math.nan
        surge = self.surge_filter.step(None if not valid else surge_raw)
        distance = self.distance_filter.step(None if not distance_ok else distance_raw)
        filters_done = time.perf_counter()
        if math.isfinite(readings.depth_m):
            self._last_depth = readings.depth_m
        if valid:
            self._last_valid_t = t
        if valid and distance_ok:
            self._last_distance_t = t
            self._hold_depth = self._last_depth
        elif not math.isfinite(self._hold_depth):
            self._hold_depth = self._last_depth  # no distance yet: hold the depth of the start
        timeout = settings.vision_timeout_s + 1e-9
        since = t - (self._last_valid_t if self._last_valid_t is not None else 0.0)
        since_distance = t - (self._last_distance_t if self._last_distance_t is not None else 0.0)
        can_hold_depth = settings.safe_mode == "hold-depth" and math.isfinite(self._hold_depth)
        safe = since > timeout or (since_distance > timeout and not can_hold_depth)
        heading_deg = math.degrees(readings.heading_rad)
        rov = self.rovlib
        if rov is None:
            yaw = self.pd["heading"].command(math.degrees(setpoints.heading_rad), heading_deg)
        else:
            yaw = rov.yaw(setpoints.heading_rad, readings.heading_rad, _yaw_rate(readings),
                          gyro_heading_change(readings, self._last_inertial_t))
            self._last_inertial_t = _last_inertial_time(readings, self._last_inertial_t)
        if safe:
            surge_cmd = 0.0
            self._integral = 0.0
            self.pd["surge"].reset()
            self.pd["distance"].reset()
            if rov is not None:
                rov.reset_surge_distance()
            if can_hold_depth:
                # too shallow (depth < held depth) -> positive error -> go down (heave > 0)
                heave = self.pd["depth"].command(self._hold_depth, readings.depth_m)
            else:
                heave = 0.0
            yaw = yaw if settings.safe_mode == "hold-depth" else 0.0
            status = f"safe: no valid vision for {max(since, since_distance):.1f} s ({frame_status})"
        else:
            measured = surge if valid and self.surge_filter.started else None
            if rov is None:
                surge_cmd = self.pd["surge"].command(setpoints.surge_m_s, measured)
                surge_cmd = self._surge_integral(setpoints.surge_m_s, measured, surge_cmd)
            else:
                surge_cmd = rov.surge_command(setpoints.surge_m_s, measured)
            if since_distance > timeout:
                # a velocity but no distance for the timeout (e.g. the IMU method's scale not yet
                # converged): go on surging and hold the depth on the pressure sensor
                self.pd["distance"].reset()
                if rov is not None:
                    rov.distance.reset()
                heave = self.pd["depth"].command(self._hold_depth, readings.depth_m)
                status = f"holding depth: no valid distance for {since_distance:.1f} s " \
                         f"({frame_status})"
            else:
                self.pd["depth"].reset()
                # distance error = setpoint - measured > 0: too close -> rise (heave < 0)
                known = distance if distance_ok and self.distance_filter.started else None
                if rov is None:
                    heave = -self.pd["distance"].command(setpoints.distance_m, known)
                else:
                    heave = -rov.up_command(setpoints.distance_m, known)
                status = "ok" if valid and distance_ok else f"holding: {frame_status}"
        if rov is None:
            commands = control.normalised_mix(self.layout, surge_cmd, yaw, heave)
        else:
            commands = rovlib_control.mix(self.layout, surge_cmd, yaw, heave,
                                          rov.gains.yaw_share)
        if not np.all(np.isfinite(commands)):  # normalised_mix guarantees it; a bug otherwise
            raise RovlibError("non-finite thruster command")
        done = time.perf_counter()
        # a peer fed frames between loops did that work for this loop (``_apply``)
        between = timings.get("between", 0.0)
        timings.update(ms_vision=(vision_done - clock) * 1e3 + between,
                       ms_filters=(filters_done - vision_done) * 1e3,
                       ms_control=(done - filters_done) * 1e3,
                       loop=(done - clock) * 1e3 + between,
                       # this process's CPU time for the same work (all its threads): unlike
                       # the wall time, it does not grow when other processes share the cores
                       loop_cpu=(time.process_time() - cpu_clock) * 1e3)
        return Decision(commands, yaw, surge_cmd, heave, surge_raw, surge, distance_raw,
                        distance, bool(valid), bool(distance_ok), bool(safe), status,
                        estimate.n_features if estimate else 0,
                        estimate.n_tracked if estimate else 0, timings,
                        **_sensor_fields(estimate, valid, distance_ok, self.mount.tilt_rad,
                                         self._processed_t, getattr(self.vision, "dt", None)))


def _sensor_fields(estimate, valid: bool, distance_ok: bool, tilt_rad: float,
                   frame_t: float | None, interval_s: float | None) -> dict:
    """``Decision``'s sensor fields (its docstring) of this loop's ``estimate`` (None: no frame
    was processed), its velocity and distance validity as the loop judged them."""
    if estimate is None:
        return {}
    fields = {"frame_t": math.nan if frame_t is None else float(frame_t),
              "interval_s": math.nan if interval_s is None else float(interval_s)}
    if valid:
        fields["body_twist"] = motion.body_twist(estimate.twist, tilt_rad)
        covariance = getattr(estimate, "covariance", None)
        if covariance is not None:
            fields["body_covariance"] = motion.body_covariance(covariance, tilt_rad)
    bottom = getattr(estimate, "bottom", None)
    if distance_ok and bottom is not None:
        down = mount_rotation(tilt_rad).T[:, 2]  # body z (down) in the camera's frame
        fields["bottom_range_m"], fields["bottom_range_std_m"] = bottom.range_along(down)
    return fields


def gyro_heading_change(readings: Readings, since: float | None) -> float | None:
    """The heading change (rad) the inertial unit's gyro samples in ``readings`` integrate to
    since time ``since`` (the last loop's last sample): ψ̇ = (q sin φ + r cos φ) / cos θ (the
    Euler-angle rate of the body rates, Fossen 2011, eq. 2.29) over each sample's interval;
    None without samples (the unit is not fitted, or the first loop) or with a NaN."""
    samples = [s for s in readings.samples if isinstance(s, InertialSample)]
    if not samples or since is None:
        return None
    total, previous = 0.0, since
    for s in samples:
        rate = _heading_rate(s)
        if not math.isfinite(rate):
            return None
        total += rate * (s.time - previous)
        previous = s.time
    return total


def _heading_rate(sample: InertialSample) -> float:
    """ψ̇ of one gyro sample: (q sin φ + r cos φ) / cos θ (Fossen 2011, eq. 2.29)."""
    _, q, r = (float(v) for v in sample.angular_rate)
    return (q * math.sin(sample.roll) + r * math.cos(sample.roll)) / math.cos(sample.pitch)


def _last_inertial_time(readings: Readings, previous: float | None) -> float | None:
    times = [s.time for s in readings.samples if isinstance(s, InertialSample)]
    return times[-1] if times else previous


def _yaw_rate(readings: Readings) -> float | None:
    """The gyro's heading rate (rad/s) now: the latest inertial unit sample's, else the latest
    ``ImuSample``'s yaw rate, or None."""
    for sample in reversed(readings.samples):
        if isinstance(sample, InertialSample):
            rate = _heading_rate(sample)
            return rate if math.isfinite(rate) else None
    for sample in reversed(readings.samples):
        rate = getattr(sample, "yaw_rate", None)
        if rate is not None:
            return float(rate) if math.isfinite(rate) else None
    return None


def default_mount(settings: LoopSettings) -> Mount:
    """The left camera's mount when no one says: the simulated rig's tilt if ``settings`` name
    one (``LoopSettings.rig``), else level (``rovlib.calibration.rig.Mount()``, the default rig's)."""
    rig = settings.rig
    return Mount() if rig is None else Mount(tilt_rad=rig.tilt_rad)


def vision_method(settings: LoopSettings, calibration, mount: Mount | None = None):
    """The vision front end of ``settings.method``: the paper's stereo pipeline or one of the
    comparison methods of ``rovlib.methods`` (laser + mono, stereo VO, IMU + mono).
    ``mount`` is the left camera's mount (default: ``default_mount``). The IMU methods are given
    the unit's datasheet noise, ``settings.imu_noise`` (``rovlib.estimation.imu_noise``)."""
    rate = 1.0 / settings.period_s
    mount = mount or default_mount(settings)
    if settings.method == "orbslam3-stereo":
        # the real ORB-SLAM3 in its own process; the vocabulary is a file (``run`` and
        # ``experiments.campaign`` build the project's own, ``with_peer_vocabulary``)
        from rovlib.methods import orbslam3

        if not settings.vocabulary:
            raise RovlibError("orbslam3-stereo needs ORB-SLAM3's vocabulary file "
                              "(LoopSettings.vocabulary; rovlib.live.loop.with_peer_vocabulary "
                              "builds the project's own)")
        return orbslam3.OrbSlam3Stereo(calibration, settings.vocabulary, rate,
                                       camera_rate_hz=settings.peer_rate_hz)
    if settings.method in ("orbslam3-mono-laser", "orbslam3-mono-imu"):
        from rovlib.methods import orbslam3_mono

        if not settings.vocabulary:
            raise RovlibError(f"{settings.method} needs ORB-SLAM3's vocabulary file "
                              "(LoopSettings.vocabulary; rovlib.live.loop.with_peer_vocabulary "
                              "builds the project's own)")
        camera_rate = settings.peer_rate_hz or orbslam3_mono.MONO_CAMERA_RATE_HZ
        if settings.method == "orbslam3-mono-laser":
            return orbslam3_mono.OrbSlam3MonoLaser(
                calibration, settings.vocabulary, rate, camera_rate_hz=camera_rate,
                tilt_rad=mount.tilt_rad, separation_m=Lasers().separation_m)
        # the unit's datasheet noise, not the simulated unit's (the world's)
        return orbslam3_mono.OrbSlam3MonoImu(calibration, settings.vocabulary,
                                             settings.imu_noise, rate,
                                             camera_rate_hz=camera_rate, mount=mount)
    if settings.method == "stereo":
        return pipeline.VisionPipeline(calibration, settings.pipeline, rate)
    # keyframe and monocular matching need every frame's descriptors: a tracking config (the
    # default FAST) gives way to the descriptor front end for the comparison methods
    config = settings.pipeline if settings.pipeline.tracker == "descriptor" else \
        pipeline.DESCRIPTOR
    if settings.method == "stereo-vo":
        from rovlib.methods.stereo_vo import StereoOdometry

        return StereoOdometry(calibration, config, rate)
    if settings.method == "laser":
        from rovlib.methods.laser_mono import LaserMonoOdometry

        return LaserMonoOdometry(calibration, config, rate, tilt_rad=mount.tilt_rad,
                                 separation_m=Lasers().separation_m)
    if settings.method == "imu":
        from rovlib.methods.imu_mono import ImuMonoOdometry

        # the same datasheet noise as ORB-SLAM3's inertial column (its accelerometer's part:
        # the scale filter has no gyro state); ``imu_filter`` overrides it
        noise = {"accel_noise_density": settings.imu_noise.accel_noise_density,
                 "accel_bias_walk": settings.imu_noise.accel_bias_walk}
        return ImuMonoOdometry(calibration, config, rate, mount=mount,
                               **{**noise, **settings.imu_filter})
    raise RovlibError(f"unknown method {settings.method!r}; available: "
                      f"{', '.join(VISION_METHODS + PEER_METHODS)}")


def with_peer_vocabulary(settings: LoopSettings) -> LoopSettings:
    """``settings`` with ORB-SLAM3's vocabulary resolved when its method needs one and has none:
    the project's own, built by the peer (``rovlib.methods.orbslam3.peer_vocabulary``) from
    ``rovlib.sim.vocabulary_frames.training_images`` and cached under ``build/peers/``. Without
    the peer's environment: a ``RovlibError`` naming ``make peers``."""
    if settings.method not in PEER_METHODS or settings.measurement != "stereo" or \
            settings.vocabulary:
        return settings
    from rovlib.methods import orbslam3
    from rovlib.sim.vocabulary_frames import training_images

    return dataclasses.replace(settings,
                               vocabulary=str(orbslam3.peer_vocabulary(training_images)))


@dataclass
class Log:
    """One row per loop, columns as ``LOG_COLUMNS`` (``log[name]`` gives an array)."""

    columns: dict = field(default_factory=lambda: {c: [] for c in LOG_COLUMNS})
    summary: dict = field(default_factory=dict)

    def add(self, **values):
        for key in LOG_COLUMNS:
            self.columns[key].append(values.get(key, math.nan))

    def __getitem__(self, key: str) -> np.ndarray:
        values = self.columns[key]
        return np.asarray(values, object if key == "status" else float)

    def __contains__(self, key: str) -> bool:
        return key in self.columns

    def __len__(self) -> int:
        return len(self.columns["t"])


def fly(source, vehicle: VehicleInterface, setpoints: Callable[[float], Setpoints],
        duration: float, settings: LoopSettings = LoopSettings(), calibration=None, *,
        log_path=None, metadata: dict | None = None, realtime: bool = False,
        progress: bool = False, name: str = "loop", on_loop=None,
        mount: Mount | None = None, initialisation: Initialisation | None = None,
        headings: str | None = None) -> Log:
    """Run the loop for ``duration`` s: ``source`` (None with ``measurement="truth"``) →
    ``Pilot`` → ``vehicle``; ``setpoints(t)`` may change at any time. Returns the ``Log`` with a
    ``summary``; with ``log_path`` the run log is also written as it goes (``rovlib.recordings.runlog``).
    ``on_loop(row, frame, pilot)``, if given, is called after every loop (live displays).
    ``mount`` is the left camera's mount on the body (default: the source's camera's, else
    ``default_mount``).
    A method that must move to start (``needs_initialisation``: the monocular SLAM peers) first
    flies ``initialisation`` (default: the method's ``initialisation``, else ``INITIALISATION``);
    the summary says how long it took.

    ``headings`` (``HEADING_REFERENCES``; default: the vehicle's ``headings`` attribute, else
    ``"arming"``): with ``"arming"`` every heading setpoint is the mission's plus the heading at
    arming, the first finite compass reading after ``vehicle.start()`` (polled for at most
    ``ARMING_HEADING_WAIT_S`` on a vehicle that starts; wrapped into [0°, 360°)), so that a pilot's
    vehicle holds the heading it was armed at rather than turning to the mission's north; without
    a compass reading the mission's headings stand. The run log's metadata and the summary say
    which (``heading_reference``, ``heading_at_arming_deg``). ``"absolute"``: the mission's
    headings as they are, north = 0° (the simulator's, whose world has the missions' north). The
    depth needs no such offset: the safe state's depth hold and the "holding depth" state hold the
    pressure depth of the start (or of the last valid distance), a difference on the vehicle's own
    sensor, and the distance setpoint is from the bottom, measured by vision."""
    settings = settings.check()
    duration = require_positive("duration", duration)
    reference = headings or getattr(vehicle, "headings", "arming")
    if reference not in HEADING_REFERENCES:
        raise RovlibError(f"unknown heading reference {reference!r}; known: "
                          f"{', '.join(HEADING_REFERENCES)}")
    period = settings.period_s
    camera = getattr(source, "camera", None)
    pilot = Pilot(settings, calibration if calibration is not None else
                  getattr(camera, "reported_calibration", getattr(camera, "calibration", None)),
                  vehicle.layout,
                  mount=mount or getattr(camera, "mount", None), realtime=realtime)
    truth_of = getattr(vehicle, "truth", None)
    log = Log()
    writer = None
    steps = int(math.floor(duration / period + 1e-9)) + 1
    overruns = missed_ticks = 0
    started = {}
    try:  # the pilot's resources (a peer process) end with the run, however it ends
        if getattr(pilot.vision, "needs_initialisation", False) and source is not None:
            preferred = getattr(pilot.vision, "initialisation", None)
            phase = initialisation or (Initialisation(**preferred) if preferred else
                                       INITIALISATION)
            started = _initialise(pilot, source, vehicle, phase, period)
        if log_path:
            from rovlib.recordings import runlog

            # the log is opened after arming, when the heading at arming its metadata records is
            # known; a log that cannot be written stops the run before the vehicle arms
            if Path(log_path).exists() or not Path(log_path).parent.is_dir():
                runlog.RunLog(log_path, LOG_COLUMNS)  # raises its one-line error, touching nothing
        if hasattr(vehicle, "start"):  # a real vehicle arms here, just before the first loop
            vehicle.start()
        offset, pending = None, ()
        if reference == "arming":
            offset, pending = _heading_at_arming(
                vehicle, ARMING_HEADING_WAIT_S if hasattr(vehicle, "start") else 0.0)
        heading_note = _heading_summary(reference, offset)
        metadata = {**(metadata or {}), **heading_note}
        if settings.method in INERTIAL_METHODS:  # what the IMU method was told of its unit
            metadata["imu_noise"] = dataclasses.asdict(settings.imu_noise)
        if log_path:
            writer = runlog.RunLog(log_path, LOG_COLUMNS, metadata)
        start = time.monotonic()
        for k in tqdm(range(steps), desc=name, disable=not progress):
            t = k * period
            if realtime:
                late = time.monotonic() - start - t
                if late > period:  # never queue up: skip the ticks that are already gone
                    missed_ticks += int(late // period)
                    continue
                time.sleep(max(0.0, -late))
            wall = time.monotonic() - start
            readings = vehicle.readings()
            if pending:  # the samples read with the heading at arming are the first loop's
                readings = dataclasses.replace(readings, samples=pending + tuple(readings.samples))
                pending = ()
            wanted = setpoints(t)
            if offset is not None:  # relative to the heading at arming (docstring)
                wanted = dataclasses.replace(
                    wanted, heading_rad=(wanted.heading_rad + offset) % (2.0 * math.pi))
            truth = truth_of() if truth_of is not None else None
            frame = None
            if source is not None and not source.finished:
                frame = source.read()
            missing = f"source finished: {source.status}" if source is not None and \
                source.finished else "no frame"
            decision = pilot.step(t, frame, readings, wanted,
                                  truth=None if truth is None else truth[1:], missing=missing)
            overrun = decision.timings_ms["loop"] > period * 1e3
            overruns += overrun
            if hasattr(vehicle, "sense"):  # a sensor for the autopilot: measurements, no commands
                vehicle.sense(t, decision)
            elif hasattr(vehicle, "demand"):  # an autopilot that mixes its own thrusters
                vehicle.demand(decision.surge, decision.yaw, decision.heave, decision.safe)
            else:
                _apply(vehicle, source, pilot, decision.commands, period, realtime)
            row = _row(t, wall, wanted, truth, readings, decision, overrun)
            said = getattr(vehicle, "status", "")
            if said:  # the vehicle's own trouble (a lost link, ...) beside the loop's status
                row["status"] = f"{row['status']}; vehicle: {said}"
            log.add(**row)
            if writer is not None:
                writer.write(row)
            if on_loop is not None:
                on_loop(row, frame, pilot)
    except KeyboardInterrupt:
        vehicle.stop()
        raise
    finally:
        if writer is not None:
            writer.close()
        pilot.close()
    vehicle.stop()
    log.summary = summarise(log, period, overruns=overruns, missed_ticks=missed_ticks,
                            source_stats=_stats(source),
                            nan_readings=getattr(vehicle, "nan_readings", 0),
                            bottom_contacts=getattr(vehicle, "bottom_contacts", 0))
    log.summary.update(pilot.report())
    log.summary.update(started)
    if reference == "arming":  # (the simulator's summary stays as it was)
        log.summary.update(heading_note)
    if hasattr(vehicle, "report"):
        log.summary.update(vehicle.report())
    return log


def _heading_at_arming(vehicle, wait_s: float) -> tuple[float | None, tuple]:
    """The first finite compass reading (rad) after the vehicle's start, polled for at most
    ``wait_s`` (a real link's ATTITUDE comes at 10 Hz: there at once, or soon), or None; and the
    sensor samples those readings carried, which the first loop is given (nothing is lost)."""
    samples, deadline = (), time.monotonic() + wait_s
    while True:
        readings = vehicle.readings()
        samples += tuple(readings.samples)
        if math.isfinite(readings.heading_rad):
            return float(readings.heading_rad) % (2.0 * math.pi), samples
        if time.monotonic() >= deadline:
            return None, samples
        time.sleep(ARMING_HEADING_POLL_S)


def _heading_summary(reference: str, offset: float | None) -> dict:
    """What the run log's metadata and the summary say of the heading setpoints."""
    if reference == "absolute":
        return {}
    return {"heading_reference": reference,
            "heading_at_arming_deg": None if offset is None else round(math.degrees(offset), 6)}


@dataclass(frozen=True)
class Initialisation:
    """The phase a monocular SLAM peer flies before the run: it initialises only while the camera
    moves, and the loop's safe state (no surge without valid vision) would never move it. Open
    loop at ``surge_command`` (about 0.1 m/s on the VideoRay), heading and depth held on the
    compass and the pressure sensor, until the method gives a valid velocity and distance for
    ``settle_s`` (at most ``max_s``); then surge 0 until the method itself measures the vehicle at
    rest (|surge| < ``rest_m_s`` for ``settle_s``; at most ``rest_max_s``), so that the run starts
    from rest as every other method's does. The run's clock, setpoints and log start after it."""

    surge_command: float = 0.02
    settle_s: float = 1.0
    max_s: float = 60.0
    rest_m_s: float = 0.005
    rest_max_s: float = 20.0
    # the command swings by this fraction of itself over ``swing_period_s`` (a visual-inertial
    # method needs accelerations to observe its scale; 0: a steady command)
    swing: float = 1.0
    swing_period_s: float = 4.0

    def command(self, t: float) -> float:
        return self.surge_command * (1.0 + self.swing * math.sin(2 * math.pi * t /
                                                                 self.swing_period_s))


INITIALISATION = Initialisation()


def _apply(vehicle, source, pilot, commands, period: float, realtime: bool) -> None:
    """The commands for one period; a peer that sees more frames than the loop
    (``frames_per_loop``) is given the frames in between, with the inertial samples before
    each, as the vehicle gets there (lockstep only: in real time the loop's frames alone)."""
    vision = pilot.vision
    count = getattr(vision, "frames_per_loop", 1)
    if count <= 1 or source is None or realtime:
        vehicle.apply(commands, period)
        return
    drain = getattr(vehicle, "inertial_samples", None)
    for j in range(count):
        vehicle.apply(commands, period / count)
        if j == count - 1 or source.finished:
            continue
        for sample in drain() if drain is not None else ():
            pilot.observe(sample)
        frame = source.read()
        if frame is not None and frame.synchronised:
            vision.track_between(frame.left, frame.right, t=float(frame.t))


def _initialise(pilot, source, vehicle, phase: Initialisation, period: float) -> dict:
    """Fly ``phase`` (see ``Initialisation``): move until the method is valid, then come to rest;
    what it took, for the run's summary."""
    heading = depth = None
    settled = resting = 0.0
    moving, k, stopped_at = True, 0, None
    for k in range(int(math.ceil((phase.max_s + phase.rest_max_s) / period))):
        readings = vehicle.readings()
        heading = readings.heading_rad if heading is None else heading
        depth = readings.depth_m if depth is None or not math.isfinite(depth) else depth
        for sample in readings.samples:
            pilot.observe(sample)
        frame = None if source.finished else source.read()
        if frame is not None and frame.synchronised:
            pilot.vision.dt = period
            estimate = pilot.vision.process(frame.left, frame.right, t=float(frame.t))
            ok = estimate.valid and estimate.distance_valid
            settled = settled + period if ok else 0.0
            # at rest by the method's own measurement (the world's truth is not the loop's)
            surge = float(motion.body_twist(estimate.twist, pilot.mount.tilt_rad)[0])
            resting = resting + period if ok and abs(surge) < phase.rest_m_s else 0.0
        if moving and settled >= phase.settle_s - 1e-9:
            moving, stopped_at = False, k  # initialised: now come to rest, as the run starts
        if not moving and (resting >= phase.settle_s - 1e-9
                           or (k - stopped_at) * period >= phase.rest_max_s):
            break
        if moving and k * period >= phase.max_s:
            break
        yaw = pilot.pd["heading"].command(math.degrees(heading),
                                          math.degrees(readings.heading_rad))
        heave = pilot.pd["depth"].command(depth, readings.depth_m) \
            if math.isfinite(depth) else 0.0
        surge_command = phase.command(k * period) if moving else 0.0
        commands = control.normalised_mix(pilot.layout, surge_command, yaw, heave)
        _apply(vehicle, source, pilot, commands, period, realtime=False)
    for name in ("heading", "depth"):
        pilot.pd[name].reset()
    # the frame of the loop that ended the phase was the method's; the run's first comes next
    _apply(vehicle, source, pilot, control.normalised_mix(pilot.layout, 0.0, 0.0, 0.0), period,
           realtime=False)
    return {"initialisation_s": (k + 1) * period, "initialised": not moving,
            "initialisation_rest": not moving and resting >= phase.settle_s - 1e-9}


def _stats(source) -> dict:
    stats = getattr(source, "stats", None)
    if stats is None:
        return {}
    return dataclasses.asdict(stats) if dataclasses.is_dataclass(stats) else dict(stats)


def _row(t, wall, wanted, truth, readings, decision: Decision, overrun: bool) -> dict:
    nan = math.nan
    heading, surge, distance = truth if truth is not None else (nan, nan, nan)
    row = dict(t=t, wall_s=wall, heading_setpoint_deg=math.degrees(wanted.heading_rad),
               surge_setpoint_m_s=wanted.surge_m_s, distance_setpoint_m=wanted.distance_m,
               heading_deg=heading, surge_m_s=surge, distance_m=distance,
               compass_deg=math.degrees(readings.heading_rad), depth_sensor_m=readings.depth_m,
               surge_raw_m_s=decision.surge_raw, surge_filtered_m_s=decision.surge_filtered,
               distance_raw_m=decision.distance_raw,
               distance_filtered_m=decision.distance_filtered,
               vision_valid=float(decision.vision_valid),
               distance_valid=float(decision.distance_valid),
               frame_ok=float(decision.status == "ok"), safe=float(decision.safe),
               overrun=float(overrun), yaw_command=decision.yaw, surge_command=decision.surge,
               heave_command=decision.heave, n_features=decision.n_features,
               n_tracked=decision.n_tracked, loop_ms=decision.timings_ms["loop"],
               loop_cpu_ms=decision.timings_ms["loop_cpu"], status=decision.status)
    for stage in pipeline.STAGES:
        row[f"ms_{stage}"] = decision.timings_ms.get(stage, nan)
    for stage in ("ms_vision", "ms_filters", "ms_control"):
        row[stage] = decision.timings_ms[stage]
    row["ms_peer"] = decision.timings_ms.get("peer", nan)
    row["ms_peer_cpu"] = decision.timings_ms.get("peer_cpu", nan)
    return row


def run(scenario: Scenario, duration: float | None = None, settings: LoopSettings = LoopSettings(),
        progress: bool = False, *, log_path=None, frame_faults: dict | None = None,
        sensor_faults: dict | None = None, realtime: bool = False,
        setpoints: Callable[[float], Setpoints] | None = None, on_loop=None) -> Log:
    """Fly ``scenario`` in closed loop in the simulator and return the log.

    ``frame_faults`` (keyword arguments of ``rovlib.live.sources.FaultySource``: dropped, black,
    stuck frames) and ``sensor_faults`` (see ``SimulatedVehicle``) inject faults; ``setpoints``
    replaces the scenario's profile (e.g. a setpoint change mid-run).
    """
    # the simulator, loaded here only (module docstring of the imports at the top)
    from rovlib.live import sources
    from rovlib.sim import conditions, recording
    from rovlib.sim.simulated_vehicle import SimulatedVehicle

    duration = scenario.duration_s if duration is None else require_positive("duration", duration)
    settings = with_peer_vocabulary(settings.check())
    rig = settings.rig if settings.rig is not None else recording.Rig()
    if settings.method in LASER_METHODS and settings.measurement == "stereo":
        rig = dataclasses.replace(rig, lasers=True)  # the laser pointers are on this vehicle
    camera = recording.build_camera(rig, settings.seed)
    vehicle = SimulatedVehicle(settings, camera, recording.start_pose(camera, scenario),
                               sensor_faults)
    source = None
    if settings.measurement == "stereo":
        source = sources.SimulatedSource(camera, vehicle.pose, clock=lambda: vehicle.t,
                                         twist=vehicle.twist if camera.timed else None)
        if frame_faults:
            source = sources.FaultySource(source, seed=settings.seed, **frame_faults)
    metadata = {"scenario": scenario.name, "speed_m_s": scenario.speed, "duration_s": duration,
                "period_s": settings.period_s, "method": settings.method,
                "measurement": settings.measurement, "vehicle": settings.vehicle,
                "seed": settings.seed, "fuzzy": settings.fuzzy}
    if settings.controller == "rovlib":  # what the controller was told of the vehicle
        metadata["model"] = settings.model.source if settings.model is not None else "none"
    condition = conditions.condition(rig.condition).name
    if condition != "pool":  # (the default's log stays as it was)
        metadata["condition"] = condition
    # the calibration the method is given: a calibration condition's, else the true one; the
    # headings absolute: the simulated world's north is the missions' (its vehicle starts at 0°)
    return fly(source, vehicle, setpoints or scenario.setpoints, duration, settings,
               camera.reported_calibration, log_path=log_path, metadata=metadata, realtime=realtime,
               progress=progress, name=scenario.name, on_loop=on_loop, mount=camera.mount,
               headings="absolute")


def summarise(log, period_s: float, **counts) -> dict:
    """IAE per quantity, loop-time percentiles, overruns, vision/safe fractions, fault counts."""
    loop_ms = np.asarray(log["loop_ms"], float)
    commands = np.column_stack([log[c] for c in ("yaw_command", "surge_command",
                                                 "heave_command")])
    summary = {"loops": len(log), "period_ms": period_s * 1e3}
    for quantity in ("heading", "surge", "distance"):
        summary[f"iae_{quantity}"] = iae(log, quantity) if len(log) > 1 else math.nan
    if len(loop_ms):
        for p in (50, 95, 99):
            summary[f"loop_ms_p{p}"] = float(np.percentile(loop_ms, p))
        summary["loop_ms_max"] = float(loop_ms.max())
    summary.update(overruns=int(counts.pop("overruns", 0)),
                   missed_ticks=int(counts.pop("missed_ticks", 0)),
                   vision_valid_fraction=float(np.mean(log["vision_valid"])) if len(log) else 0.0,
                   safe_loops=int(np.sum(log["safe"])),
                   non_finite_commands=int(np.sum(~np.isfinite(commands))),
                   nan_sensor_readings=int(counts.pop("nan_readings", 0)),
                   bottom_contacts=int(counts.pop("bottom_contacts", 0)))
    for key, value in counts.pop("source_stats", {}).items():
        summary[f"frames_{key}"] = value
    return summary


def describe_summary(summary: dict) -> str:
    """The summary of a run as a few readable lines."""
    s = summary
    lines = [f"{s['loops']} loops of {s['period_ms']:.0f} ms: IAE heading {s['iae_heading']:.3f} "
             f"deg s, surge {s['iae_surge']:.4f} m, distance {s['iae_distance']:.4f} m s"]
    if "loop_ms_p50" in s:
        lines.append(f"loop time median {s['loop_ms_p50']:.1f} ms, p95 {s['loop_ms_p95']:.1f}, "
                     f"p99 {s['loop_ms_p99']:.1f}, max {s['loop_ms_max']:.1f}; overruns "
                     f"{s['overruns']}, missed ticks {s['missed_ticks']}")
    frames = ", ".join(f"{k.removeprefix('frames_')} {v}" for k, v in s.items()
                       if k.startswith("frames_"))
    lines.append(f"vision valid {s['vision_valid_fraction']:.0%} of loops; safe state "
                 f"{s['safe_loops']} loops; bottom touched in {s['bottom_contacts']} loops; "
                 f"NaN sensor readings {s['nan_sensor_readings']}; "
                 f"non-finite commands {s['non_finite_commands']}"
                 + (f"; frames: {frames}" if frames else ""))
    if "peer_failure" in s:
        lines.append(f"ORB-SLAM3 peer: {s['peer_frames']} frames, {s['peer_lost_frames']} not "
                     f"tracked; loaded in {s['peer_load_s']:.1f} s; per frame median "
                     f"{s['peer_wall_ms_median']:.0f} ms wall, {s['peer_cpu_ms_median']:.0f} ms "
                     f"CPU; " + (f"failed: {s['peer_failure']}" if s["peer_failure"]
                                 else "no failure"))
    if "heading_reference" in s:
        at = s["heading_at_arming_deg"]
        lines.append("heading setpoints: the mission's " + (
            f"+ {at:.1f}°, the heading at arming" if at is not None else
            "as they are (absolute): no compass reading at arming"))
    if "vehicle" in s:
        lines.append(f"vehicle {s['vehicle']}: " + (
            f"dry run, {s['vehicle_not_sent']} commands not sent" if s["vehicle_dry_run"] else
            f"{s['vehicle_commands_sent']} MANUAL_CONTROL sent") +
            f"; now {s['vehicle_mode']}, {'armed' if s['vehicle_armed'] else 'disarmed'}" +
            "".join(f"\n  {event}" for event in s["vehicle_events"]))
    return "\n".join(lines)


def iae(log, quantity: str) -> float:
    """Integral of the absolute error, ∫|setpoint − true value| dt, over the log (paper §3).

    ``heading`` in degree-seconds (the error wrapped to ±180°), ``surge`` in metres
    ((m/s)·s), ``distance`` in metre-seconds.
    """
    setpoint, value = _setpoint_and_value(log, quantity)
    error = setpoint - value
    if quantity == "heading":
        error = _wrap_deg(error)
    t = np.asarray(log["t"], float)
    return float(np.sum(np.abs(error[:-1]) * np.diff(t)))


def step_overshoot(log, quantity: str) -> float:
    """The largest overshoot of the true value past a new setpoint, over every step of
    ``quantity``'s setpoint in the log (degrees, m/s or m; headings wrapped to ±180°): how far
    the value goes beyond the setpoint in the direction of the step, until the next step. 0 if
    it never passes it or the setpoint never steps."""
    setpoint, value = _setpoint_and_value(log, quantity)
    jump = np.diff(setpoint)
    if quantity == "heading":
        jump = _wrap_deg(jump)
    steps = np.flatnonzero(np.abs(jump) > 1e-9) + 1
    worst = 0.0
    for start, end, direction in zip(steps, [*steps[1:], len(setpoint)], np.sign(jump[steps - 1])):
        past = value[start:end] - setpoint[start]
        if quantity == "heading":
            past = _wrap_deg(past)
        worst = max(worst, float(np.nanmax(past * direction, initial=0.0)))
    return worst


def _setpoint_and_value(log, quantity: str) -> tuple[np.ndarray, np.ndarray]:
    columns = {"heading": ("heading_setpoint_deg", "heading_deg"),
               "surge": ("surge_setpoint_m_s", "surge_m_s"),
               "distance": ("distance_setpoint_m", "distance_m")}
    if quantity not in columns:
        raise RovlibError(f"unknown quantity {quantity!r}; known: {', '.join(columns)}")
    return tuple(np.asarray(log[c], float) for c in columns[quantity])


def _wrap_deg(degrees: np.ndarray) -> np.ndarray:
    return (degrees + 180.0) % 360.0 - 180.0


def __getattr__(name: str):
    # the simulator's vehicle, importable from here as before, loaded only when asked for
    if name in ("SimulatedVehicle", "BOTTOM_CLEARANCE_M"):
        from rovlib.sim import simulated_vehicle

        return getattr(simulated_vehicle, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
