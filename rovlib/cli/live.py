"""``rovlib live``: run the closed loop (simulator) and write its run log as it goes."""

from __future__ import annotations

import argparse
import sys

from rovlib.cli.arguments import _check_first_pair, _check_tum, _seed
from rovlib.core import config
from rovlib.core.errors import RovlibError, require_positive


def add_parser(commands) -> None:
    live = commands.add_parser(
        "live", help="run the closed loop (simulator) and write its run log as it goes",
        description="Run the whole method in closed loop on the simulated vehicle: rendered "
                    "stereo frames -> vision -> Kalman filters -> fuzzy PD controllers -> "
                    "thrusters, one loop per period, and write one flushed CSV row per loop "
                    "(a killed run keeps every completed loop). Prints a summary: IAE, loop-time "
                    "percentiles, overruns, faults. With --cameras or --recording the loop runs "
                    "on them instead, with a vehicle that sends nothing, or a real one on "
                    "MAVLink (--vehicle, commanded only with --arm).")
    live.add_argument("--scenario", required=True, help="scenario name (rovlib simulate --list)")
    live.add_argument("--duration", type=float, metavar="S", help="seconds (default: the "
                      "scenario's own length)")
    live.add_argument("--log", required=True, metavar="CSV", help="run log to write (.csv)")
    live.add_argument("--rate", type=float, default=config.FRAME_RATE_HZ,
                      help="loop and frame rate, Hz (default %(default)s)")
    live.add_argument("--config", choices=("fast", "fast-gyro", "paper"), default="fast",
                      help="fast: rovlib's pipeline and the fuzzy lookup surface; fast-gyro: the "
                           "same with the rotation from the vehicle's gyro (its inertial "
                           "samples); paper: ORB every frame, whole-row search, scikit-fuzzy "
                           "live (default fast)")
    live.add_argument("--method", default="stereo",
                      help="vision method: stereo, laser, stereo-vo, imu, or the real "
                           "ORB-SLAM3 (needs make peers): orbslam3-stereo, orbslam3-mono-laser, "
                           "orbslam3-mono-imu (default stereo)")
    live.add_argument("--speed", type=float, default=0.2, help="scenario speed, m/s (default 0.2)")
    live.add_argument("--seed", type=_seed, default=0)
    live.add_argument("--condition", default="pool", metavar="NAME",
                      help="simulated condition (rovlib simulate --list), e.g. relief, blur-10ms "
                           "(default %(default)s)")
    live.add_argument("--realtime", action="store_true",
                      help="pace loops by the wall clock (default: lockstep with the simulator)")
    live.add_argument("--controller", choices=("paper", "rovlib"), default="paper",
                      help="controller preset: the paper's fuzzy PD controllers, or rovlib's "
                           "(rovlib.control.preset) (default %(default)s)")
    live.add_argument("--model", metavar="YAML",
                      help="the vehicle's plant model for the rovlib preset (rovlib identify "
                           "writes one): its gains and feedforwards come from it; without one, "
                           "the default gains and no feedforward")
    live.add_argument("--sim-vehicle", choices=("videoray", "bluerov2"), default="videoray",
                      help="the simulated hull (the controller is not told which; default "
                           "%(default)s)")
    live.add_argument("--surge-integral", type=float, default=0.0, metavar="KI",
                      help="integral action on surge, command per metre of accumulated error "
                           "(beyond the paper, whose controllers are PD; default 0)")
    live.add_argument("--vision-timeout", type=float, default=2.0, metavar="S",
                      help="seconds without valid vision before the safe state (default 2)")
    live.add_argument("--drop", type=float, default=0.0, metavar="P",
                      help="fault injection: probability a frame is dropped")
    live.add_argument("--black", type=float, default=0.0, metavar="P",
                      help="fault injection: probability a frame is black")
    live.add_argument("--stuck", type=float, default=0.0, metavar="P",
                      help="fault injection: probability a camera repeats its last image")
    live.add_argument("--nan-sensor", action="append", default=[], metavar="SENSOR@T",
                      help="fault injection: SENSOR (compass, depth, imu) reads NaN at time T s "
                           "(repeatable)")
    live.add_argument("--set", action="append", default=[], metavar="T:NAME=VALUE",
                      help="setpoint change mid-run: from T s on, NAME (heading_deg, surge, "
                           "distance) is VALUE (repeatable)")
    live.add_argument("--plot", metavar="PNG", help="also plot the run (Figs 15-20 style)")
    live.add_argument("--tum", metavar="TXT",
                      help="also write the run's dead-reckoned track (filtered surge along the "
                           "compass, pressure depth) in TUM format for evo")
    live.add_argument("--recording", nargs=2, metavar=("LEFT", "RIGHT"),
                      help="dry run on a recording instead of the simulator: two image folders "
                           "or globs, or two video files (needs --calib); commands are logged, "
                           "not sent")
    live.add_argument("--cameras", nargs=2, metavar=("LEFT", "RIGHT"),
                      help="dry run on two cameras (device numbers or URLs; needs --calib), "
                           "paced by the wall clock; commands are logged, not sent")
    live.add_argument("--calib", metavar="YAML", help="rig calibration for --recording/--cameras")
    live.add_argument("--vehicle", metavar="mavlink:CONNECTION",
                      help="with --cameras or --recording: a real vehicle on MAVLink (ArduSub), "
                           "e.g. mavlink:udpin:0.0.0.0:14550, the one submarine on the link, or "
                           "mavlink:udpin:0.0.0.0:14550?system=1 to name its system id; without "
                           "--arm a dry run (it reads the vehicle's sensors and sends only "
                           "heartbeats)")
    live.add_argument("--arm", action="store_true",
                      help="with --vehicle: set MANUAL, arm, and send the loop's commands "
                           "(MANUAL_CONTROL; ALT_HOLD in the safe state); disarm at the end")
    live.add_argument("--sensor-only", action="store_true",
                      help="with --vehicle: be ArduSub's velocity and distance sensor, where a "
                           "DVL would be: every loop VISION_POSITION_DELTA (body-frame "
                           "displacement, with a confidence from the velocity's covariance) "
                           "and a downward DISTANCE_SENSOR, invalid intervals not sent; never "
                           "arms, sets no mode, sends no MANUAL_CONTROL (ArduSub's parameters: "
                           "docs/ardusub.md)")
    live.add_argument("--imu", metavar="YAML",
                      help="the inertial unit's noise for the IMU methods (imu, "
                           "orbslam3-mono-imu): a Kalibr imu.yaml (noise densities, random "
                           "walks, update_rate; rovlib.estimation.imu_noise); default: the ICM-20602 "
                           "datasheet (a BlueROV2's Navigator)")
    live.set_defaults(run=_run_live)


def _run_live(args: argparse.Namespace) -> int:
    import dataclasses

    from rovlib.control import missions
    from rovlib.estimation import imu_noise
    from rovlib.live import loop, loop_settings, scoring
    from rovlib.recordings import runlog
    from rovlib.vision import pipeline

    _check_sensor_only(args)
    scenario = missions.scenario(args.scenario, args.speed)
    log_path = runlog.check_log_path(args.log)
    _check_tum(args.tum)
    period_s = 1.0 / require_positive("--rate", args.rate)
    settings = loop_settings.LoopSettings(
        period_s=period_s, method=args.method, seed=args.seed,
        pipeline={"fast": pipeline.FAST, "fast-gyro": pipeline.FAST_GYRO,
                  "paper": pipeline.PAPER}[args.config],
        fuzzy="skfuzzy" if args.config == "paper" else "lookup",
        vision_timeout_s=args.vision_timeout, surge_integral=args.surge_integral,
        controller=args.controller, vehicle=args.sim_vehicle, model=_model(args),
        imu_noise=imu_noise.load(args.imu) if args.imu else imu_noise.DATASHEET)
    faults = {k: getattr(args, k) for k in ("drop", "black", "stuck") if getattr(args, k)}
    sensor_faults = _sensor_faults(args.nan_sensor, period_s)
    changes = missions.with_changes(scenario, args.set)
    if args.arm and not args.vehicle:
        raise RovlibError("--arm needs a --vehicle to arm")
    if args.vehicle and not (args.recording or args.cameras):
        raise RovlibError("--vehicle needs --cameras (or --recording): the simulator flies its "
                          "own vehicle")
    if args.recording or args.cameras:
        if args.condition != "pool":
            raise RovlibError(f"--condition {args.condition} is the simulator's: a recording or "
                              "cameras show what they show")
        log = _dry_run(args, scenario, settings, changes, log_path, faults)
    else:
        # the simulator's rig and condition: loaded only here, so that a run on a recording,
        # cameras or a real vehicle loads no simulator module
        from rovlib.sim import conditions, recording

        settings = dataclasses.replace(settings, rig=recording.Rig(
            condition=conditions.condition(args.condition).name))
        log = loop.run(scenario, args.duration, settings, progress=sys.stderr.isatty(),
                       log_path=log_path, frame_faults=faults or None,
                       sensor_faults=sensor_faults or None, realtime=args.realtime,
                       setpoints=changes)
    print(scoring.describe_summary(log.summary))
    print(f"wrote {log_path}")
    if args.tum:
        from rovlib.estimation import trajectory

        print(f"wrote {trajectory.write_tum(trajectory.run_log_poses(runlog.read_log(log_path)), args.tum)}")
    if args.plot:
        figure = _plot_path(args.plot)
        runlog.save_run_plot(runlog.read_log(log_path), figure)
        print(f"wrote {figure}")
    return 0


def _dry_run(args, scenario, settings, setpoints, log_path, faults):
    """The loop on a recording or two cameras, with a vehicle that sends nothing or a vehicle
    on MAVLink (``--vehicle``; it sends commands only with ``--arm``)."""
    from rovlib.calibration import formats as calibration_io
    from rovlib.control import vehicles
    from rovlib.live import loop, piloting, sources

    if args.recording and args.cameras:
        raise RovlibError("give --recording or --cameras, not both")
    if not args.calib:
        raise RovlibError("--recording and --cameras need the rig's --calib file")
    calibration = calibration_io.load(args.calib)
    settings = piloting.with_peer_vocabulary(settings.check())  # before a camera is opened
    vehicle = vehicles.DryRunVehicle(settings.vehicle)
    if args.vehicle:  # before the cameras: no heartbeat, no run
        from rovlib.live import mavlink

        said = lambda text: print(f"vehicle: {text}", file=sys.stderr)  # noqa: E731
        if getattr(args, "sensor_only", False):  # rovlib as ArduSub's sensor, never its pilot
            from rovlib.live import mavlink_sensor

            vehicle = mavlink_sensor.MavlinkSensor(
                mavlink.parse_vehicle(args.vehicle), on_event=said,
                distance_range_m=mavlink_sensor.operating_range(settings.pipeline))
        else:
            vehicle = mavlink.MavlinkVehicle(mavlink.parse_vehicle(args.vehicle), arm=args.arm,
                                             on_event=said)
    try:
        if args.recording:
            source = sources.RecordingSource(*args.recording)
            if source.first_pair is not None:
                _check_first_pair(source.first_pair, calibration, args.calib)
        else:
            devices = [int(d) if d.isdigit() else d for d in args.cameras]
            source = sources.ThreadedSource(sources.CameraSource(
                *devices, image_size=tuple(int(v) for v in calibration.image_size)))
        if faults:
            source = sources.FaultySource(source, seed=args.seed, **faults)
        duration = args.duration or scenario.duration_s
        metadata = {"scenario": scenario.name, "source": " ".join(args.recording or args.cameras),
                    "vehicle": args.vehicle or "none", "dry_run": not args.arm,
                    "period_s": settings.period_s, "method": settings.method}
        try:
            # the mission's headings relative to the heading at arming (a pilot's vehicle holds
            # the heading it was armed at; loop.fly), the depth hold the pressure depth of the start
            return loop.fly(source, vehicle, setpoints, duration, settings, calibration,
                            log_path=log_path, metadata=metadata,
                            realtime=bool(args.cameras or args.vehicle) or args.realtime,
                            progress=sys.stderr.isatty(), name=scenario.name,
                            headings="arming")
        finally:
            source.close()
    finally:
        if hasattr(vehicle, "close"):
            vehicle.close()


def _model(args):
    """The --model file, or None; the rovlib preset is the one that uses it."""
    if not args.model:
        return None
    if args.controller != "rovlib":
        raise RovlibError("--model is for the rovlib preset (--controller rovlib); the paper's "
                          "controllers take no plant model")
    from rovlib.control import vehicle_model

    return vehicle_model.load(args.model)


def _check_sensor_only(args):
    """``args``, or a RovlibError if ``--sensor-only`` is given without a vehicle to send to or
    with ``--arm`` (a sensor never arms)."""
    if getattr(args, "sensor_only", False):
        if not args.vehicle:
            raise RovlibError("--sensor-only needs a --vehicle to send its velocity and distance "
                              "to (mavlink:CONNECTION)")
        if args.arm:
            raise RovlibError("--sensor-only never arms or commands the vehicle: drop --arm")
    return args


def _sensor_faults(items, period):
    faults = {}
    for item in items:
        sensor, _, when = item.partition("@")
        try:
            t = float(when)
        except ValueError:
            raise RovlibError(f"--nan-sensor wants SENSOR@T (e.g. compass@10), got {item!r}") \
                from None
        faults.setdefault(sensor, []).append(round(t / period) * period)
    return faults


def _plot_path(path):
    from rovlib.core.tables import check_output_path

    return check_output_path(path, ".png", "plot file")

