"""One loop of the paper's Fig. 11 (``Pilot.step``): vision → filters → controllers → mixing.

The ``Pilot`` holds the vision method (``vision_method``: the stereo pipeline, an analogue of
``rovlib.methods`` or an ORB-SLAM3 peer client), the Kalman filters, the three fuzzy PD
controllers and the safety rules of ``rovlib.live.loop``'s docstring, and turns each stereo frame
and the vehicle's readings into a ``Decision``: thruster demands, the measured and filtered
values, the status. ``rovlib.live.loop.fly`` calls it every period.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from rovlib.control import mixing as control, preset as rovlib_control
from rovlib.estimation import filters
from rovlib.vision import motion, pipeline
from rovlib.core.errors import RovlibError
from rovlib.calibration.geometry import mount_rotation
from rovlib.core.measurements import InertialSample
from rovlib.control.missions import Setpoints
from rovlib.calibration.rig import Lasers, Mount
from rovlib.control.vehicles import Readings
from rovlib.live.loop_settings import LoopSettings, PEER_METHODS, VISION_METHODS, controllers


INTEGRAL_LIMIT = 0.5  # the integral term's share of the surge command, at most


@dataclass(frozen=True)
class Excitation:
    """What the loop flies while the vision method says it is *converging*: it tracked the
    features, but the scale of its velocity is not yet known well enough for the velocity to be
    valid (``converging`` True: ``rovlib.methods.imu_mono``, a monocular camera scaled by an IMU).

    Not the safe state. The safe state stops the surge; but that method sees its scale only while
    the camera accelerates (``rovlib.methods.inertial``), so with the vehicle stopped the scale
    would converge only on the braking and the restarts, one at a time. Flown so
    (``benchmarks/imu_validity.py``: the safe state in place of this behaviour; 60 s of constant
    surge at 0.2 m/s, seeds 0–2, 900 loops), the velocity was valid in 14.6 % of the loops and
    the vehicle in the safe state in 19.7 %; with it, in 43.2 % and 0 %, 0.5 % of the valid
    velocities off by more than the tolerance (3.1 % without). Instead: the surge command is the
    cruise command (the mean of the commands given while the velocity had been valid for
    ``cruise_time_constant_s`` or longer, exponentially over that time; 0 before any: a valid
    velocity comes first at low speed, where the controller is still pushing, and a mean over
    such moments would drive the vehicle ever faster) plus a swing of ``swing_command``
    (thruster units) with period ``swing_period_s``, accelerating and braking the vehicle about
    its recent speed; heading on the compass, and the distance on vision if it is valid, else
    the depth held on the pressure sensor, as the safe state's ``hold-depth`` does. For at most
    ``max_s`` at a time: then the safe state, as for any invalid velocity."""

    # thruster units: |du/dt| 0.24 m/s² (p90) on the simulated VideoRay while exciting (the
    # first 30 s of benchmarks/imu_validity.py's flights)
    swing_command: float = 0.2
    # short, so that the speed swings little for the accelerations: the acceleration is set by
    # the swing's thrust, the speed's excursion by the thrust times the period
    swing_period_s: float = 2.0
    cruise_time_constant_s: float = 2.0
    max_s: float = 30.0

    def command(self, elapsed_s: float, cruise: float) -> float:
        """The surge command ``elapsed_s`` into an excitation about ``cruise``, within ±1."""
        swing = self.swing_command * math.sin(2 * math.pi * elapsed_s / self.swing_period_s)
        return float(np.clip(cruise + swing, -1.0, 1.0))


EXCITATION = Excitation()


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
        self.excitation = EXCITATION
        self._cruise = 0.0  # the mean surge command on a valid velocity (``Excitation``)
        self._converging_since = None  # of the method's present ``converging`` spell
        self._last_converging_t = None
        self._valid_since = None  # of the present run of valid velocities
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
            # the first row first: a live image's noise already differs there, and the whole
            # frame's comparison cost ~0.1 ms a side of the loop (docs/benchmarks.md)
            repeats = image is before or (image.shape == before.shape and
                                          np.array_equal(image[:1], before[:1]) and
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
        # the method tracked but its scale is short (``Excitation``): a spell that a valid
        # velocity ends, flown through brief dropouts (the vision timeout), for at most max_s
        if valid:
            self._converging_since = None
            self._valid_since = t if self._valid_since is None else self._valid_since
        else:
            self._valid_since = None
            if estimate is not None and getattr(self.vision, "converging", False):
                self._last_converging_t = t
                if self._converging_since is None:
                    self._converging_since = t
        exciting = self._converging_since is not None and not valid and \
            t - self._last_converging_t <= settings.vision_timeout_s + 1e-9 and \
            t - self._converging_since <= self.excitation.max_s + 1e-9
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
        safe = (since > timeout and not exciting) or \
            (since_distance > timeout and not can_hold_depth)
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
            if exciting:
                surge_cmd = self.excitation.command(t - self._converging_since, self._cruise)
            elif valid and t - self._valid_since >= self.excitation.cruise_time_constant_s - 1e-9:
                self._cruise += (surge_cmd - self._cruise) * min(
                    1.0, settings.period_s / self.excitation.cruise_time_constant_s)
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
            if exciting:
                status = f"exciting the scale for {t - self._converging_since:.1f} s: {status}"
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
        # the CPU time of the same work: this process's (all its threads; with the frames fed
        # between loops) and a peer process's for this loop's frames (all its threads, as the peer
        # reports it; NaN once it is gone, when it does no work). Unlike the wall time, it does
        # not grow when other processes share the cores (Table 6, docs/design.md, § Tables)
        peer_cpu = timings.get("peer_cpu", math.nan)
        loop_cpu = (time.process_time() - cpu_clock) * 1e3 + timings.get("between_cpu", 0.0) \
            + (peer_cpu if math.isfinite(peer_cpu) else 0.0)
        timings.update(ms_vision=(vision_done - clock) * 1e3 + between,
                       ms_filters=(filters_done - vision_done) * 1e3,
                       ms_control=(done - filters_done) * 1e3,
                       loop=(done - clock) * 1e3 + between, loop_cpu=loop_cpu)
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
        # ``campaigns.campaign`` build the project's own, ``with_peer_vocabulary``)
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
