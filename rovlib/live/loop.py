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
is timed every loop and compared with the period — a deadline monitor that counts overruns. Its
CPU time is logged beside its wall time (``loop_cpu_ms``: this process's, and a peer process's for
the loop's frames, ``ms_peer_cpu`` of it): wall time also counts the time other processes hold
the cores (Table 6, docs/design.md, § Tables). With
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

What the loop is told is ``rovlib.live.loop_settings.LoopSettings``; one loop is
``rovlib.live.piloting.Pilot``; a flown loop's summary and IAE are ``rovlib.live.scoring``.

A peer method (``PEER_METHODS``: the real ORB-SLAM3 stereo, ``rovlib.methods.orbslam3``) runs in its own
process; the loop waits for its reply, so that wait is in the loop's vision time (``ms_vision``,
``ms_peer``; the peer's CPU for the loop's frames is ``ms_peer_cpu``, and is in ``loop_cpu_ms``). A peer that dies or hangs gives
invalid estimates (the degradation above, never NaN), and the process is ended with the run,
however the run ends (an error, ``KeyboardInterrupt``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm.auto import tqdm

from rovlib.control import mixing as control
from rovlib.vision import motion, pipeline
from rovlib.core.errors import RovlibError, require_positive
from rovlib.control.missions import Scenario, Setpoints
from rovlib.calibration.rig import Mount
# the vehicle side (and, loaded only when asked for, the simulator's SimulatedVehicle and
# BOTTOM_CLEARANCE_M: ``__getattr__`` below)
from rovlib.control.vehicles import VehicleInterface
from rovlib.live.loop_settings import INERTIAL_METHODS, LASER_METHODS, LoopSettings
from rovlib.live.piloting import Decision, Pilot, with_peer_vocabulary
from rovlib.live.scoring import summarise

# Nothing of the simulator (``rovlib.sim``) is imported here at the top: ``run`` loads it, so that
# a run on a real vehicle (``fly`` with a MAVLink vehicle and cameras) loads no simulator module
# (tests/test_real_run_imports.py).

# heading setpoints: the mission's plus the heading at arming, or as they are ("absolute": the
# simulator's); ``fly``'s docstring
HEADING_REFERENCES = ("arming", "absolute")
ARMING_HEADING_WAIT_S = 1.0  # at most, for the first finite compass reading after arming
ARMING_HEADING_POLL_S = 0.05  # between readings meanwhile (each NaN one is counted by a vehicle)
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
                    missed_ticks += 1  # this tick; the next is judged on its own turn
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


def __getattr__(name: str):
    # the simulator's vehicle, importable from here as before, loaded only when asked for
    if name in ("SimulatedVehicle", "BOTTOM_CLEARANCE_M"):
        from rovlib.sim import simulated_vehicle

        return getattr(simulated_vehicle, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
