"""The ``rovlib`` command. Each subcommand is a thin shell over one rovlib function.

A user's mistake (bad argument, impossible configuration) prints one line, ``rovlib: error: ...``,
and exits with status 2; only a bug in rovlib shows a traceback.

A standard output closed by its reader (``rovlib odometry ... | head -1``) ends the command
quietly with status 141, the status a shell reports for any Unix tool stopped by SIGPIPE
(``seq 1000000 | head -1``): no traceback, and a pipeline under ``set -o pipefail`` learns that
the output was not all delivered, as it would from ``cat`` or ``seq``. Output files are written
(aside and renamed) before the summary lines are printed, so they are complete either way.

Ctrl-C (SIGINT) and SIGTERM end a command as cleanly: every ``finally`` runs (a vehicle gets
neutral sticks and is disarmed, cameras and peers are closed, the run log is closed after its
last whole loop, a file being written aside is removed), then one line, ``rovlib: interrupted``
or ``rovlib: terminated``, and the shell's status for that signal, 130 or 143.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

from rovlib import config, enhance, features
from rovlib.feature_comparison import CHANGES, DEFAULT_TOLERANCE_PX
from rovlib.errors import RovlibError, as_finite


PIPE_CLOSED = 128 + 13  # 128 + SIGPIPE: what the shell shows for a tool killed by a closed pipe
INTERRUPTED = 128 + 2  # 128 + SIGINT
TERMINATED = 128 + 15  # 128 + SIGTERM


class Terminated(BaseException):
    """SIGTERM, raised where the main thread is, so that it unwinds as Ctrl-C does (a
    BaseException: no ``except Exception`` on the way takes it for an error of its own)."""


def _terminate(signum, frame):
    raise Terminated


def main(argv: list[str] | None = None) -> int:
    import signal
    import threading

    previous = None
    if threading.current_thread() is threading.main_thread():  # signals reach the main one
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        code = _main(argv)
        sys.stdout.flush()  # through a pipe the last lines are buffered: a closed one fails here
        return code
    except BrokenPipeError:
        # The Python docs' recipe (library/signal, "Note on SIGPIPE"): point the descriptor at
        # /dev/null, so that the interpreter's own flush at exit does not fail a second time.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return PIPE_CLOSED
    except KeyboardInterrupt:
        print("rovlib: interrupted", file=sys.stderr)
        return INTERRUPTED
    except Terminated:
        print("rovlib: terminated", file=sys.stderr)
        return TERMINATED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(argv: list[str] | None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "run"):
        parser.print_help()
        return 2
    try:
        return args.run(args)
    except RovlibError as error:
        print(f"rovlib: error: {error}", file=sys.stderr)
        return 2


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error: ``rovlib COMMAND: error: ...`` and exit status 2 (the
    usage is one ``--help`` away; subcommands' parsers are of this class too)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rovlib",
        description="Stereo vision for vision-based control of inspection-class ROVs "
                    "(Hożyń & Żak 2021).")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND")

    geometry = commands.add_parser(
        "geometry", help="rig design: baselines, tilts and frame rates that keep 75 %% overlap",
        description="For a range of distances from the bottom and a top speed, print for each "
                    "camera tilt the largest baseline that keeps the stereo overlap, the lowest "
                    "frame rate that keeps the frame-to-frame overlap, the overlap at the given "
                    "rate, and the depth error of eq. (7) at the far end (paper section 2.3.5).")
    geometry.add_argument("--distance", required=True, type=_range, metavar="NEAR:FAR",
                          help="distance from the bottom in metres, e.g. 0.2:0.6 (or one value)")
    geometry.add_argument("--speed", required=True, type=float, help="top forward speed, m/s")
    geometry.add_argument("--rate", type=float, default=config.FRAME_RATE_HZ,
                          help="frame rate to check, frames/s (default %(default)s)")
    geometry.add_argument("--tilts", type=_numbers, default=(0, 10, 20, 30, 40, 50, 60),
                          metavar="DEG,DEG,...", help="camera tilts to consider, degrees")
    geometry.add_argument("--required", type=float, default=config.REQUIRED_OVERLAP,
                          help="required overlap share (default %(default)s)")
    geometry.add_argument("--measure", choices=("ground", "image"), default="ground",
                          help="overlap as a share of footprint area (the paper's) or of image "
                               "pixels (default %(default)s)")
    geometry.add_argument("--focal-mm", type=float, default=config.FOCAL_LENGTH_M * 1e3,
                          help="focal length, mm (default %(default).2f, rovlib's reconstruction)")
    geometry.add_argument("--pixel-um", type=float, default=config.PIXEL_SIZE_M * 1e6,
                          help="pixel size, micrometres (default %(default).2f)")
    geometry.add_argument("--size", type=_size, default=(config.IMAGE_WIDTH_PX,
                                                         config.IMAGE_HEIGHT_PX),
                          metavar="WxH", help="image size in pixels (default 768x576)")
    geometry.set_defaults(run=_run_geometry)

    calibrate = commands.add_parser(
        "calibrate", help="stereo calibration and rectification from chessboard pairs",
        description="Pair left and right chessboard images by sorted name, find the inner corners "
                    "with sub-pixel refinement, calibrate each camera and then the pair (Zhang's "
                    "method, Brown's distortion model, as in OpenCV), drop outlier views, rectify, "
                    "and write an OpenCV FileStorage YAML (paper sections 2.1, 2.3.1-2.3.2).")
    calibrate.add_argument("--left", required=True, metavar="GLOB", help="left images, e.g. 'dir/left*.jpg'")
    calibrate.add_argument("--right", required=True, metavar="GLOB", help="right images")
    calibrate.add_argument("--pattern", required=True, type=_size, metavar="COLSxROWS",
                           help="inner corners of the chessboard, e.g. 9x6")
    calibrate.add_argument("--square", required=True, type=float, help="square size, metres")
    calibrate.add_argument("--out", required=True, help="calibration file to write (.yaml)")
    calibrate.add_argument("--ros", metavar="DIR",
                           help="also write ROS camera_info files left.yaml and right.yaml here")
    calibrate.add_argument("--keep-outliers", action="store_true",
                           help="do not drop views whose reprojection error is an outlier")
    calibrate.set_defaults(run=_run_calibrate)

    detectors = commands.add_parser(
        "detectors", help="compare enhancement methods and feature detectors on your images",
        description="For every image (and every known change of it, or every next image with "
                    "--mode sequence), each enhancement and each detector: keypoints, Lowe-ratio "
                    "matches, matches that agree with the ground-truth homography, and the time "
                    "taken (paper sections 2.1-2.2). One CSV row per pair, enhancement and "
                    "detector; a summary is printed.")
    detectors.add_argument("--images", metavar="GLOB", help="image files, e.g. 'dir/*.jpg'")
    detectors.add_argument("--out", metavar="CSV", help="results file to write (.csv)")
    detectors.add_argument("--enhance", default=",".join(enhance.METHODS), metavar="A,B,...",
                           help="enhancement methods (default %(default)s)")
    detectors.add_argument("--detectors", default=",".join(features.METHODS), metavar="A,B,...",
                           help="methods, or detector+descriptor pairs (default %(default)s)")
    detectors.add_argument("--mode", choices=("warps", "sequence"), default="warps",
                           help="warps: each image against known changes of itself; sequence: "
                                "each image against the next one, which must view the same plane "
                                "(default %(default)s)")
    detectors.add_argument("--changes", default=",".join(CHANGES), metavar="A,B,...",
                           help="changes for --mode warps (default %(default)s)")
    detectors.add_argument("--size", type=_size, metavar="WxH",
                           help="resize every image to this size first, e.g. 768x576")
    detectors.add_argument("--ignore-box", type=_box, action="append", default=[],
                           metavar="X,Y,W,H", help="keep features out of this box (pixels of the "
                                                   "files), e.g. a timestamp; may be repeated")
    detectors.add_argument("--max-features", type=int, default=features.DEFAULT_MAX_FEATURES,
                           help="keypoints kept per image, strongest first (default %(default)s)")
    detectors.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE_PX,
                           help="a match is correct within this many pixels (default %(default)s)")
    detectors.add_argument("--seed", type=_seed, default=0, help="seed of the noise (default 0)")
    detectors.add_argument("--list", action="store_true",
                           help="list the methods, their detector and descriptor, and which this "
                                "OpenCV build lacks, then stop")
    detectors.set_defaults(run=_run_detectors)

    simulate = commands.add_parser(
        "simulate", help="fly one of the paper's experiments in the simulator and record it",
        description="Fly a scenario with the simulator's reference autopilot on the true state and "
                    "write the stereo sequence (left/NNNN.png, right/NNNN.png), calib.yaml and "
                    "truth.csv (per frame interval: t, u, v, w, p, q, r of the left camera in its "
                    "own frame, distance_m along its optical axis, then the vehicle state and "
                    "setpoints). The folder appears only when complete.")
    simulate.add_argument("--list", action="store_true", help="list the scenarios and stop")
    simulate.add_argument("--scenario", metavar="NAME", help="scenario name (see --list)")
    simulate.add_argument("--duration", type=float, metavar="S",
                          help="seconds to fly (default: the scenario's own length)")
    simulate.add_argument("--out", metavar="DIR", help="folder to create (absent or empty)")
    simulate.add_argument("--speed", type=float, default=0.2,
                          help="forward speed of the scenario, m/s (default %(default)s)")
    simulate.add_argument("--rate", type=float, default=config.FRAME_RATE_HZ,
                          help="frames per second (default %(default)s)")
    simulate.add_argument("--baseline", type=float, default=config.STEREO_BASELINE_M,
                          help="stereo baseline, m (default %(default)s)")
    simulate.add_argument("--tilt-deg", type=float, default=0.0,
                          help="camera tilt forward, degrees (default %(default)s)")
    simulate.add_argument("--water", choices=("clear", "pool", "turbid"), default="pool",
                          help="underwater optics preset (default %(default)s)")
    simulate.add_argument("--seed", type=_seed, default=0, help="seed of texture, noise, tether")
    simulate.add_argument("--condition", default="pool", metavar="NAME",
                          help="simulated condition of the operating envelope, e.g. relief, "
                               "turbid, lamps, blur-10ms, wrong-focal, skew-10ms, sand, tiles; "
                               "join several with + (see --list; default %(default)s)")
    simulate.add_argument("--distance", type=float, metavar="M",
                          help="distance from the bottom held by the envelope scenarios, m "
                               "(default 0.45)")
    simulate.set_defaults(run=_run_simulate)

    odometry = commands.add_parser(
        "odometry", help="camera velocity and distance from the bottom over a stereo sequence",
        description="Run the paper's vision pipeline (rectify, enhance, ORB, block matching along "
                    "rows, triangulation, tracking, interaction-matrix velocity; paper section "
                    "2.4) and its Kalman filters over a stereo sequence. One CSV row per frame "
                    "interval k->k+1: t, u, v, w, p, q, r (left camera, its own frame, OpenCV "
                    "axes), distance_m (along the optical axis at frame k), n_points, valid, "
                    "surge_filtered_m_s, distance_filtered_m, then diagnostics (dt first). Same "
                    "contract as rovlib simulate's truth.csv. The frames come from two image "
                    "folders (--left, --right, --calib, --rate), a ROS bag (--bag) or a dataset "
                    "folder (--dataset); from a bag or a dataset each row's t and dt are the "
                    "frames' own, and the pipeline and filters use each interval's real dt.")
    odometry.add_argument("--left", metavar="GLOB", help="left frames, in name order")
    odometry.add_argument("--right", metavar="GLOB", help="right frames")
    odometry.add_argument("--calib", metavar="YAML",
                          help="stereo calibration file (any format rovlib reads); required with "
                               "--left/--right, optional with --bag (default: the bag's "
                               "camera_info) and --dataset (default: the dataset's own rig)")
    odometry.add_argument("--rate", type=float,
                          help=f"frames per second of --left/--right (default "
                               f"{config.FRAME_RATE_HZ:g}); a bag's or a dataset's frames have "
                               f"their own times")
    odometry.add_argument("--bag", metavar="PATH",
                          help="a ROS 1 .bag file or a ROS 2 bag folder (sqlite3 or mcap), read "
                               "without ROS; images mono8, rgb8, bgr8 or compressed; left and "
                               "right paired by header stamp (a frame without a partner is "
                               "skipped and counted)")
    odometry.add_argument("--left-topic", metavar="TOPIC", help="the bag's left image topic")
    odometry.add_argument("--right-topic", metavar="TOPIC", help="the bag's right image topic")
    odometry.add_argument("--max-skew-ms", type=float, default=5.0,
                          help="--bag: largest left-right stamp difference of a pair, ms "
                               "(default %(default)s)")
    odometry.add_argument("--dataset", metavar="KIND:DIR",
                          help="kitti:DIR (image_0/, image_1/, calib.txt, times.txt, optional "
                               "poses.txt) or euroc:DIR (mav0/cam0, mav0/cam1 with sensor.yaml, "
                               "optional state_groundtruth_estimate0)")
    odometry.add_argument("--truth-out", metavar="CSV",
                          help="--dataset: write its ground truth as truth.csv (t, u, v, w, p, q, "
                               "r of the left camera over each interval, its own axes; "
                               "distance_m empty of meaning, nan; dt)")
    odometry.add_argument("--truth-tum", metavar="TXT",
                          help="--dataset: write its ground truth as the left camera's TUM "
                               "trajectory relative to the first frame (the reference for evo "
                               "beside --tum)")
    odometry.add_argument("--out", required=True, metavar="CSV", help="estimates to write (.csv)")
    odometry.add_argument("--match", choices=("ccoeff", "ccorr", "sqdiff"), default="ccoeff",
                          help="block-matching score along the rectified row (default "
                               "%(default)s, the paper's choice). With --config paper it picks "
                               "every feature's stereo match; with fast the right-image points "
                               "are tracked by LK and the score only seeds them (first frame, "
                               "after a loss), so the three give nearly the same output, except "
                               "that sqdiff, not gain-invariant, finds no seed when the cameras' "
                               "exposures differ")
    odometry.add_argument("--config", choices=("fast", "fast-gyro", "paper"), default="fast",
                          help="fast: rovlib's pipeline (KLT tracking); fast-gyro: the same with "
                               "the rotation from the gyro of --imu; paper: ORB in every "
                               "frame, whole-row search, Jacobian at the first frame "
                               "(default %(default)s)")
    odometry.add_argument("--imu", metavar="CSV",
                          help="the inertial unit's samples (imu.csv: t,gx,gy,gz,ax,ay,az, body "
                               "axes, the frames' clock t = k / rate), for --config fast-gyro")
    odometry.add_argument("--tilt-deg", type=float, default=0.0,
                          help="camera tilt forward on the vehicle, degrees, for the surge "
                               "speed (default %(default)s)")
    odometry.add_argument("--tum", metavar="TXT",
                          help="also write the left camera's trajectory in TUM format "
                               "(timestamp tx ty tz qx qy qz qw, relative to the first frame) "
                               "for evo")
    odometry.set_defaults(run=_run_odometry)

    experiment = commands.add_parser(
        "experiment", help="rerun one of the paper's IAE tables (2-5) in the simulator",
        description="Fly each row's scenario in closed loop with the stereo-vision measurements "
                    "in the loop (rendered frames through the vision pipeline, Kalman filters, "
                    "fuzzy PD controllers), and write one CSV row per row of the paper's table: "
                    "condition, method, iae (mean over seeds), iae_std, unit, paper_iae. A plot "
                    "of seed 0's runs is written beside the CSV (same name, .png). With "
                    "--seeds N > 1 every cell is the mean ± the half-width of its 95 % interval, "
                    "and every column after the first says whether it differs from the first by "
                    "more than the spread between seeds (paired by seed).")
    experiment.add_argument("--table", required=True, choices=("2", "3", "4", "5", "all"),
                            help="the paper's table: 2 heading, 3 surge, 4 distance, 5 combined, "
                                 "all (2-5, and Table 6's loop times)")
    experiment.add_argument("--out", required=True, metavar="CSV", help="results file (.csv)")
    experiment.add_argument("--seeds", type=int, default=1, help="seeded runs per row (default 1)")
    experiment.add_argument("--method", default="stereo-fast",
                            help="comparison column(s), comma-separated: stereo-paper (the "
                                 "paper's pipeline as it describes it), stereo-descriptor (the "
                                 "paper's method on the comparison methods' ORB front end), "
                                 "stereo-fast (rovlib's KLT front end; alias stereo), laser "
                                 "(mono + two laser dots, the paper's \"SLAM lasers\"), "
                                 "stereo-vo (keyframe PnP, rovlib's analogue of \"SLAM "
                                 "stereo\"), imu (mono + IMU scale filter, \"SLAM IMU\"), "
                                 "orbslam3-stereo (the real ORB-SLAM3 stereo, \"SLAM stereo\" "
                                 "itself, an external peer process: needs make peers), or all "
                                 "(the six rovlib columns, no peer; all,orbslam3-stereo adds "
                                 "it); default stereo-fast")
    experiment.add_argument("--flights", metavar="CSV",
                            help="one row per finished flight, appended as each ends; flights "
                                 "already in it, flown by the same code with the same settings, "
                                 "are not flown again (default: OUT_flights.csv beside --out); "
                                 "nor are flights in the result cache (rovlib cache info)")
    experiment.add_argument("--duration", type=float, metavar="S",
                            help="seconds per run (default: each scenario's own length)")
    experiment.add_argument("--jobs", type=int, default=1,
                            help="parallel processes through joblib (default 1; -1 all cores); "
                                 "with --scheduler local, the local cluster's workers")
    experiment.add_argument("--scheduler", metavar="ADDRESS|local",
                            help="run every flight as a task on a Dask cluster: local (a "
                                 "LocalCluster of --jobs worker processes on 127.0.0.1, closed "
                                 "at the end) or a running scheduler's address, e.g. "
                                 "tcp://HOST:8786 (its workers must run this rovlib)")
    experiment.add_argument("--controller", choices=("paper", "rovlib"), default="paper",
                            help="controller preset: the paper's three fuzzy PD controllers, or "
                                 "rovlib's (gyro-aided heading, fuzzy PD + I, ramped setpoints; "
                                 "rovlib.rovlib_control) (default %(default)s)")
    experiment.set_defaults(run=_run_experiment)

    cache = commands.add_parser(
        "cache", help="the result cache of finished flights: what it holds, or clear it",
        description="Every flight a campaign flies is kept in the result cache, keyed by the "
                    "flight, every loop setting it flies with and the code version, so a rerun "
                    "flies only what changed. It lives in $ROVLIB_CACHE if set (off or 0: no "
                    "cache), else build/cache/ of the checkout, else ~/.cache/rovlib.")
    cache.add_argument("action", choices=("info", "clear"),
                       help="info: where it is, how many entries of this code and of other "
                            "code, their size; clear: remove the entries")
    cache.add_argument("--other-code", action="store_true",
                       help="with clear: only the entries of other code versions (never served "
                            "again)")
    cache.set_defaults(run=_run_cache)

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
    live.add_argument("--period", type=float, default=config.LOOP_PERIOD_S,
                      help="loop period, s (default %(default)s)")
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
                           "(rovlib.rovlib_control) (default %(default)s)")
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
                           "walks, update_rate; rovlib.imu_noise); default: the ICM-20602 "
                           "datasheet (a BlueROV2's Navigator)")
    live.set_defaults(run=_run_live)

    bench = commands.add_parser(
        "bench", help="time the whole loop per stage, paper and fast configurations side by side",
        description="Render a simulated survey first, then time vision + filters + controllers "
                    "per frame for the paper's configuration and rovlib's fast one, interleaved "
                    "in one run; print median/p95/p99/max per stage and the errors against "
                    "ground truth.")
    bench.add_argument("--frames", type=int, default=100, help="stereo pairs (default 100)")
    bench.add_argument("--scenario", default="survey", help="flight to render (default survey)")
    bench.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    bench.set_defaults(run=_run_bench)

    identify = commands.add_parser(
        "identify", help="fit your vehicle's plant model (surge, yaw, heave) to logged flights",
        description="Fit inertia, linear and quadratic damping and a steady force per axis "
                    "(surge from vision, yaw from the compass, heave from the depth sensor, "
                    "against the loop's logged demands) to one or more run logs by output error, "
                    "print each term with its standard deviation and the residual, and write the "
                    "model file a controller is given (rovlib.vehicle_model). Fly the "
                    "identification scenario to make the logs (rovlib live --scenario "
                    "identification). Refuses, naming the axis and what to fly, a log that does "
                    "not excite a mode.")
    identify.add_argument("--log", required=True, action="append", metavar="CSV",
                          help="run log of a flight (rovlib live --log; repeatable)")
    identify.add_argument("--out", required=True, metavar="YAML", help="model file to write")
    identify.add_argument("--thrusters", metavar="NAME",
                          help="the thrusters' layout, mixed by the loop, whose datasheet gives "
                               "the thrust at full demand: videoray or bluerov2 (default: unknown, "
                               "every term per unit of demand, as when an autopilot such as "
                               "ArduSub mixes its own thrusters)")
    identify.add_argument("--thruster-lag", type=float, metavar="S",
                          help="the propellers' time constant, s (default: the layout's; 0 "
                               "without --thrusters)")
    identify.add_argument("--name", help="the vehicle's name in the file (default: the file's)")
    identify.set_defaults(run=_run_identify)
    return parser


def _run_geometry(args: argparse.Namespace) -> int:
    from rovlib.geometry import Camera, design_rig

    camera = Camera(args.size[0], args.size[1], args.focal_mm * 1e-3, args.pixel_um * 1e-6)
    near, far = args.distance
    options = design_rig(camera, (near, far), args.speed, args.rate, args.tilts,
                         args.required, args.measure)
    skipped = sorted(set(map(float, args.tilts)) - {o.tilt_deg for o in options})
    print(f"camera: {camera.describe()}")
    print(f"distance {near:g}-{far:g} m, top speed {args.speed:g} m/s, rate {args.rate:g} "
          f"frames/s, overlap >= {args.required:.0%} ({args.measure} share) in both senses")
    header = ("tilt_deg", "max_baseline_mm", "min_rate_hz", f"overlap_at_{args.rate:g}hz",
              "depth_err_far_mm", "rate_ok")
    print("  ".join(f"{h:>16}" for h in header))
    for option in options:
        row = (f"{option.tilt_deg:.0f}", f"{option.max_baseline_m * 1e3:.1f}",
               f"{option.min_rate_hz:.2f}", f"{option.frame_overlap_at_rate:.1%}",
               _millimetres(option.depth_error_m),
               "yes" if option.frame_overlap_at_rate >= args.required else "no")
        print("  ".join(f"{cell:>16}" for cell in row))
    if skipped:
        print(f"tilts {', '.join(f'{t:g}' for t in skipped)} deg left out: the horizon would "
              f"be in view")
    print("any baseline up to max_baseline_mm works; depth_err_far_mm is eq. (7) at the far "
          "distance with that baseline (a smaller baseline measures depth worse)")
    return 0


def _run_calibrate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rovlib.calibration import calibrate_files, check_calibration_path

    out = check_calibration_path(args.out)
    report = calibrate_files(args.left, args.right, args.pattern, args.square,
                             reject_outliers=not args.keep_outliers)
    c = report.calibration
    c.save(out)  # before the report: a closed standard output must not cost the calibration
    written = [out, *(c.save_ros_camera_info(args.ros) if args.ros else ())]
    for line in report.views.skipped:
        print(f"skipped {line}")
    for name in report.rejected:
        print(f"rejected {name}: reprojection error is an outlier")
    print(f"pairs used: {len(report.used)} of {len(report.views.names) + len(report.views.skipped)}")
    print("per-view stereo RMS [px]:")
    for index, error in zip(report.used, report.per_view_error):
        left, right = (Path(p).name for p in report.views.names[index])
        print(f"  {left}/{right}: {error:.3f}")
    print(f"RMS [px]: left {report.rms_left:.3f}, right {report.rms_right:.3f}, stereo {c.rms:.3f}")
    print(f"focal lengths [px]: left fx {c.K1[0, 0]:.2f} fy {c.K1[1, 1]:.2f}, "
          f"right fx {c.K2[0, 0]:.2f} fy {c.K2[1, 1]:.2f}, rectified {c.rectified_focal_px:.2f}")
    print(f"baseline: {c.baseline * 1e3:.2f} mm  (T = {np.round(c.T.ravel() * 1e3, 2).tolist()} mm)")
    for path in written:
        print(f"wrote {path}")
    return 0


def _run_detectors(args: argparse.Namespace) -> int:
    import glob
    import os

    from rovlib import feature_comparison, tables
    from rovlib.images import load_frames

    if args.list:
        missing = features.unavailable()
        for name, (detector, descriptor) in features.METHODS.items():
            state = f"unavailable: {missing[name]}" if name in missing else "available"
            print(f"{name:<8} detector {detector:<7} descriptor {descriptor:<6} {state}")
        return 0
    for option in ("images", "out"):
        if not getattr(args, option):
            raise RovlibError(f"--{option} is required (or --list)")
    out = tables.check_csv_path(args.out)
    enhancements = enhance.parse(args.enhance)
    methods = features.parse(args.detectors)
    changes = feature_comparison.parse_changes(args.changes)
    paths = sorted(glob.glob(os.path.expanduser(args.images)))
    if not paths:
        raise RovlibError(f"no images match {args.images!r}")

    def warn(message):
        print(message, file=sys.stderr)

    for name, reason in features.unavailable(methods).items():
        warn(f"{name} left out: {reason}")
    frames = load_frames(paths, args.size, args.ignore_box, on_skip=warn)
    result = feature_comparison.compare(
        frames, args.mode, enhancements, methods, changes, args.tolerance, args.max_features,
        args.seed, progress=sys.stderr.isatty(), on_skip=warn)
    if not result.rows:
        raise RovlibError("nothing could be compared (see the messages above); no file written")
    feature_comparison.write_csv(result.rows, out)
    print(f"{len(frames)} images, {len(result.rows)} rows; per enhancement and detector "
          f"(means over pairs; times are medians per frame):")
    header = ("enhancement", "detector", "keypoints", "matches", "correct", "share",
              "detect_ms", "match_ms")
    print("  ".join(f"{h:>12}" for h in header))
    for row in feature_comparison.summarise(result.rows):
        cells = (row["enhancement"], row["detector"], f"{row['keypoints']:.0f}",
                 f"{row['matches']:.0f}", f"{row['correct_matches']:.0f}",
                 f"{row['correct_share']:.1%}" if row["matches"] else "-",
                 f"{row['detect_ms']:.1f}", f"{row['match_ms']:.1f}")
        print("  ".join(f"{c:>12}" for c in cells))
    print(f"wrote {out}")
    return 0


def _run_simulate(args: argparse.Namespace) -> int:
    from rovlib import missions
    from rovlib.sim import recording

    from rovlib.sim import conditions

    if args.list:
        for s in missions.all_scenarios(args.speed):
            print(s.describe())
        for name in missions.ENVELOPE_NAMES:
            print(missions.scenario(name, args.speed, args.distance).describe())
        for name in missions.OWN:  # at the default speed: a faster one may not be flyable
            print(missions.scenario(name).describe())
        print("conditions (--condition, join several with +):")
        for line in conditions.describe():
            print(f"  {line}")
        return 0
    for option in ("scenario", "out"):
        if not getattr(args, option):
            raise RovlibError(f"--{option} is required (or --list)")
    scenario = missions.scenario(args.scenario, args.speed, args.distance)
    condition = conditions.condition(args.condition)  # a bad name fails before anything runs
    out = recording.check_output_folder(args.out)
    rig = recording.Rig(baseline_m=args.baseline, tilt_rad=math.radians(args.tilt_deg),
                        water=args.water, condition=condition.name)
    recording.simulate(scenario, out, args.duration, args.rate, rig, args.seed,
                       progress=sys.stderr.isatty())
    truth = recording.read_truth(out / "truth.csv")
    print(f"{scenario.describe()}")
    suffix = f" (condition {condition.name})" if condition.name != "pool" else ""
    print(f"wrote {len(truth['t']) + 1} stereo pairs, calib.yaml and truth.csv to {out}{suffix}")
    return 0


def _run_odometry(args: argparse.Namespace) -> int:
    import dataclasses

    from rovlib import odometry, pipeline, tables

    out = tables.check_csv_path(args.out, "estimates file")
    as_finite("--tilt-deg", args.tilt_deg)  # NaN would make every surge NaN without a word
    _check_tum(args.tum)
    _check_tum(args.truth_tum)
    settings = {"paper": pipeline.PAPER, "fast": pipeline.FAST,
                "fast-gyro": pipeline.FAST_GYRO}[args.config]
    settings = dataclasses.replace(settings, match_method=args.match)
    sequence = _sequence(args)
    if sequence is not None:
        rows = odometry.run(sequence.pairs, sequence.calibration, settings=settings,
                            tilt_rad=math.radians(args.tilt_deg), progress=sys.stderr.isatty(),
                            total=len(sequence), stamps_ns=sequence.stamps_ns,
                            on_skip=lambda message: print(message, file=sys.stderr))
        count = len(sequence)
    else:
        rows, count = _folder_odometry(args, settings)
    odometry.write(rows, out)
    if args.tum:
        from rovlib import trajectory

        trajectory.write_tum(trajectory.odometry_poses(rows, None if sequence else
                                                       args.rate or config.FRAME_RATE_HZ),
                             args.tum)
    written = [str(out)] + [str(p) for p in (args.tum,) if p]
    if sequence is not None:
        written += _write_truth(args, sequence)
    valid = [r for r in rows if r["valid"]]
    times = np.array([r["loop_ms"] for r in rows if r["loop_ms"] > 0])
    print(f"{count} stereo pairs, {len(rows)} intervals, {len(valid)} with a valid velocity "
          f"({len(valid) / len(rows):.0%}); median {np.median([r['n_points'] for r in valid]) if valid else 0:.0f} "
          f"points per estimate")
    if len(times):
        print(f"pipeline per pair: median {np.median(times):.1f} ms, p95 "
              f"{np.percentile(times, 95):.1f} ms")
    print(f"wrote {', '.join(written[:-1])} and {written[-1]}" if len(written) > 1 else
          f"wrote {written[0]}")
    return 0


def _folder_odometry(args, settings):
    """``rovlib odometry`` on two image folders at a fixed --rate (rows, pairs)."""
    from rovlib import calibration_io, odometry
    from rovlib.calibration import pair_files
    from rovlib.images import numbering_gap

    for option in ("left", "right", "calib"):
        if not getattr(args, option):
            raise RovlibError(f"--{option} is required with --left/--right (or give --bag or "
                              f"--dataset)")
    rate = args.rate or config.FRAME_RATE_HZ
    calibration = calibration_io.load(args.calib)
    pairs = pair_files(args.left, args.right)
    if len(pairs) < 2:
        raise RovlibError(f"{len(pairs)} stereo pair: odometry needs at least two")
    _check_first_pair(pairs[0], calibration, args.calib)
    gap = numbering_gap([left for left, _ in pairs])
    if gap:
        print(f"warning: {gap}", file=sys.stderr)
    gyro = None
    if args.config == "fast-gyro":
        if not args.imu:
            raise RovlibError("--config fast-gyro needs the gyro's samples: give --imu imu.csv")
        from rovlib.sim.recording import read_imu

        gyro = odometry.interval_gyro(read_imu(args.imu), len(pairs), rate,
                                      math.radians(args.tilt_deg))
        if not np.isfinite(gyro).all(axis=1).any():
            raise RovlibError(f"{args.imu}: no gyro sample falls within the frames' "
                              f"{len(pairs) / rate:g} s (t = k / rate)")
    elif args.imu:
        raise RovlibError(f"--imu is for --config fast-gyro, not {args.config}")
    rows = odometry.run(pairs, calibration, rate, settings, math.radians(args.tilt_deg),
                        progress=sys.stderr.isatty(), total=len(pairs),
                        on_skip=lambda message: print(message, file=sys.stderr), gyro=gyro)
    return rows, len(pairs)


def _sequence(args):
    """The bag's or the dataset's ``StereoSequence``, after the options are checked; None for
    image folders."""
    given = [name for name, value in (("--left/--right", args.left or args.right),
                                      ("--bag", args.bag), ("--dataset", args.dataset)) if value]
    if len(given) != 1:
        raise RovlibError("give the frames one way: --left and --right, --bag, or --dataset"
                          + (f" (not {' and '.join(given)})" if given else ""))
    if args.bag and (args.truth_out or args.truth_tum):
        raise RovlibError("--truth-out and --truth-tum are for a --dataset with ground truth")
    if not (args.bag or args.dataset):
        if args.truth_out or args.truth_tum:
            raise RovlibError("--truth-out and --truth-tum are for a --dataset with ground truth")
        return None
    if args.rate is not None:
        raise RovlibError(f"--rate is for --left/--right: the frames of {given[0]} have their "
                          f"own times")
    if args.imu or args.config == "fast-gyro":
        raise RovlibError(f"--config fast-gyro and --imu take a recording folder's imu.csv on "
                          f"its t = k / rate clock, not {given[0]}")
    if args.truth_out:
        from rovlib import tables

        tables.check_csv_path(args.truth_out, "truth file")
    from rovlib import calibration_io

    calibration = calibration_io.load(args.calib) if args.calib else None
    if args.bag:
        from rovlib import bags

        if not (args.left_topic and args.right_topic):
            raise RovlibError("--bag needs --left-topic and --right-topic")
        sequence = bags.read(args.bag, args.left_topic, args.right_topic, calibration,
                             args.max_skew_ms / 1e3)
        rig = "--calib" if calibration else "the camera_info topics"
    else:
        from rovlib import datasets

        sequence = datasets.read(args.dataset)
        rig = "--calib" if calibration else "the dataset's own calibration files"
        sequence.calibration = calibration or sequence.calibration
        if (args.truth_out or args.truth_tum) and sequence.poses is None:
            raise RovlibError(f"{sequence.source} has no ground truth for --truth-out / "
                              f"--truth-tum")
    print(f"{sequence.source}: {len(sequence)} stereo pairs over "
          f"{(sequence.stamps_ns[-1] - sequence.stamps_ns[0]) / 1e9:.3f} s, "
          f"{sequence.unpaired} frames without a partner skipped; rig from {rig}")
    return sequence


def _write_truth(args, sequence) -> list[str]:
    """--truth-out and --truth-tum of a dataset: the files written."""
    from rovlib import sequences, trajectory

    written = []
    if args.truth_out:
        rows = sequences.truth_rows(sequence.stamps_ns, sequence.poses)
        written.append(str(sequences.write_truth(rows, args.truth_out)))
    if args.truth_tum:
        stamps, poses = sequence.stamps_ns, sequence.poses
        known = [k for k, pose in enumerate(poses) if pose is not None]
        R0, p0 = poses[known[0]] if known else (np.eye(3), np.zeros(3))
        relative = [(float(stamps[k] - stamps[0]) / 1e9, R0.T @ poses[k][0],
                     R0.T @ (poses[k][1] - p0)) for k in known]
        written.append(str(trajectory.write_tum(relative, args.truth_tum)))
    return written


def _run_experiment(args: argparse.Namespace) -> int:
    from rovlib import cache, experiments, loop, tables

    out = tables.check_csv_path(args.out)
    cache.folder()  # a ROVLIB_CACHE that cannot be one fails now, not after the flights
    numbers = list(experiments.TABLES) if args.table == "all" else [int(args.table)]
    methods = experiments.parse_methods(args.method)
    flights_path = args.flights or out.with_name(out.stem + "_flights.csv")
    logs = {}
    settings = loop.LoopSettings(controller=args.controller)
    rows, flights = experiments.campaign(numbers, methods, args.seeds, args.duration,
                                         settings=settings, n_jobs=args.jobs, flights_path=flights_path, logs=logs,
                                         progress=sys.stderr.isatty(), scheduler=args.scheduler)
    tables.write_csv(rows, out, experiments.CSV_COLUMNS)
    print(experiments.side_by_side(rows, flights))
    if args.table == "all":
        print()
        print(experiments.table6_markdown(experiments.loop_times(flights, methods)))
    figure = out.with_suffix(".png")
    wanted = {(r["table"], r["method"], r["condition"]) for r in rows}
    if wanted <= set(logs):
        _plot_runs({key: logs[key] for key in wanted}, rows, figure)
        print(f"wrote {out}, {flights_path} (one row per flight) and {figure}")
    else:
        print(f"wrote {out} and {flights_path} (one row per flight); no plot: seed 0's flights "
              f"came from {flights_path}, which keeps their numbers, not their logs")
    return 0


def _run_cache(args: argparse.Namespace) -> int:
    from rovlib import cache

    if args.other_code and args.action != "clear":
        raise RovlibError("--other-code goes with clear")
    code = cache.code_version()
    where = cache.folder()
    if where is None:
        print(f"the result cache is off ({cache.ENVIRONMENT}={os.environ[cache.ENVIRONMENT]})")
        return 0
    if args.action == "clear":
        removed = cache.clear(keep_code=code if args.other_code else None)
        kind = "of other code " if args.other_code else ""
        print(f"removed {removed} entries {kind}from {where}")
        return 0
    held = cache.info(code)
    size = held["bytes"]
    kinds = ", ".join(f"{n} {kind}" for kind, n in held["by_kind"].items())
    print(f"{where}: {held['entries']} entries ({kinds}), "
          f"{f'{size / 1e6:.1f} MB' if size >= 1e6 else f'{size / 1e3:.0f} kB'}; "
          f"{held['this_code']} of this code ({code}), "
          f"{held['entries'] - held['this_code']} of other code (never served; "
          f"rovlib cache clear --other-code removes them)")
    return 0


def _plot_runs(logs, rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rovlib import experiments
    from rovlib.plots import save_atomically

    fig = experiments.plot_runs(logs, rows)
    save_atomically(fig, path)
    plt.close(fig)


def _millimetres(metres: float) -> str:
    return "inf" if math.isinf(metres) else f"{metres * 1e3:.1f}"


def _range(text: str) -> tuple[float, float]:
    parts = text.split(":")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not NEAR:FAR in metres") from None
    if len(values) == 1:
        values *= 2
    if len(values) != 2:
        raise argparse.ArgumentTypeError(f"{text!r} is not NEAR:FAR in metres")
    return values[0], values[1]


def _numbers(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers")


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(p) for p in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WIDTHxHEIGHT in pixels") from None
    return width, height


def _seed(text: str) -> int:
    """A random seed: numpy's generators take whole numbers from 0 (a negative one raised deep
    inside them)."""
    try:
        seed = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if seed < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: a seed is a whole number from 0")
    return seed


def _box(text: str) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (int(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,W,H in pixels") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: width and height must be positive")
    return x, y, w, h


def _run_live(args: argparse.Namespace) -> int:
    import dataclasses

    from rovlib import imu_noise, loop, missions, pipeline, runlog

    _check_sensor_only(args)
    scenario = missions.scenario(args.scenario, args.speed)
    log_path = runlog.check_log_path(args.log)
    _check_tum(args.tum)
    settings = loop.LoopSettings(
        period_s=args.period, method=args.method, seed=args.seed,
        pipeline={"fast": pipeline.FAST, "fast-gyro": pipeline.FAST_GYRO,
                  "paper": pipeline.PAPER}[args.config],
        fuzzy="skfuzzy" if args.config == "paper" else "lookup",
        vision_timeout_s=args.vision_timeout, surge_integral=args.surge_integral,
        controller=args.controller, vehicle=args.sim_vehicle, model=_model(args),
        imu_noise=imu_noise.load(args.imu) if args.imu else imu_noise.DATASHEET)
    faults = {k: getattr(args, k) for k in ("drop", "black", "stuck") if getattr(args, k)}
    sensor_faults = _sensor_faults(args.nan_sensor, args.period)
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
    print(loop.describe_summary(log.summary))
    print(f"wrote {log_path}")
    if args.tum:
        from rovlib import trajectory

        print(f"wrote {trajectory.write_tum(trajectory.run_log_poses(runlog.read_log(log_path)), args.tum)}")
    if args.plot:
        figure = _plot_path(args.plot)
        runlog.save_run_plot(runlog.read_log(log_path), figure)
        print(f"wrote {figure}")
    return 0


def _dry_run(args, scenario, settings, setpoints, log_path, faults):
    """The loop on a recording or two cameras, with a vehicle that sends nothing or a vehicle
    on MAVLink (``--vehicle``; it sends commands only with ``--arm``)."""
    from rovlib import calibration_io, loop, sources, vehicles

    if args.recording and args.cameras:
        raise RovlibError("give --recording or --cameras, not both")
    if not args.calib:
        raise RovlibError("--recording and --cameras need the rig's --calib file")
    calibration = calibration_io.load(args.calib)
    settings = loop.with_peer_vocabulary(settings.check())  # before a camera is opened
    vehicle = vehicles.DryRunVehicle(settings.vehicle)
    if args.vehicle:  # before the cameras: no heartbeat, no run
        from rovlib import mavlink

        said = lambda text: print(f"vehicle: {text}", file=sys.stderr)  # noqa: E731
        if getattr(args, "sensor_only", False):  # rovlib as ArduSub's sensor, never its pilot
            from rovlib import mavlink_sensor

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
    from rovlib import vehicle_model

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


def _check_first_pair(pair, calibration, calib_path) -> None:
    """Before a run: the first pair, if it can be read, must be of the calibration's size, else
    one line naming the file (a frame that cannot be read, or a later one of another size, is
    a row without an estimate that says why, as in the run itself)."""
    from rovlib.images import read_gray

    for side, path in zip(("left", "right"), pair):
        try:
            height, width = read_gray(path).shape
        except RovlibError:
            continue
        if (width, height) != tuple(calibration.image_size):
            raise RovlibError(f"{side} image {path} is {width}x{height}, but the calibration "
                              f"{calib_path} is for {calibration.image_size[0]}x"
                              f"{calibration.image_size[1]}")


def _check_tum(path) -> None:
    """Before a run: a TUM trajectory's folder must exist."""
    from pathlib import Path

    if path and not Path(path).resolve().parent.is_dir():
        raise RovlibError(f"folder {Path(path).parent} for the TUM trajectory does not exist")


def _plot_path(path):
    from rovlib.tables import check_output_path

    return check_output_path(path, ".png", "plot file")


def _run_bench(args: argparse.Namespace) -> int:
    from rovlib import bench, timing

    result = bench.run(args.frames, args.scenario, progress=sys.stderr.isatty())
    timing.save_json(result, args.json)  # before the table: see _run_calibrate
    print(f"{result['frames']} rendered {result['image_size'][0]}x{result['image_size'][1]} "
          f"stereo pairs ({result['scenario']}), {result['machine']}; rendering excluded")
    print(bench.table(result))
    if "ratio_median" in result:
        print(f"paper / fast whole loop: median {result['ratio_median']:.1f}x, p99 "
              f"{result['ratio_p99']:.1f}x (paper's Table 6: {bench.PAPER_TABLE6_MS:g} ms on an "
              f"i7-6700HQ)")
    if args.json:
        print(f"wrote {args.json}")
    return 0


def _run_identify(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rovlib import identification, vehicle_model
    from rovlib.tables import check_output_path

    out = Path(args.out)
    if out.suffix.lower() not in (".yaml", ".yml"):  # before the fit, which takes a while
        raise RovlibError(f"vehicle model file {out} must end in .yaml or .yml")
    check_output_path(out, out.suffix.lower(), "vehicle model file")
    result = identification.identify(args.log, args.thrusters, args.name or out.stem,
                                      lag_s=args.thruster_lag)
    vehicle_model.save(result.model, out)  # before the lines: see the module docstring
    for line in identification.describe(result):
        print(line)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
