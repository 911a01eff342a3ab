"""``rovlib odometry``: camera velocity and distance from the bottom over a stereo sequence."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
from rovlib.cli.arguments import _check_first_pair, _check_tum
from rovlib.core import config
from rovlib.core.errors import RovlibError, as_finite


def add_parser(commands) -> None:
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


def _run_odometry(args: argparse.Namespace) -> int:
    import dataclasses

    from rovlib.core import tables
    from rovlib.estimation import odometry
    from rovlib.vision import pipeline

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
        from rovlib.estimation import trajectory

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
    from rovlib.calibration import formats as calibration_io
    from rovlib.calibration.rectification import pair_files
    from rovlib.core.images import numbering_gap
    from rovlib.estimation import odometry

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
        from rovlib.core import tables

        tables.check_csv_path(args.truth_out, "truth file")
    from rovlib.calibration import formats as calibration_io

    calibration = calibration_io.load(args.calib) if args.calib else None
    if args.bag:
        from rovlib.recordings import bags

        if not (args.left_topic and args.right_topic):
            raise RovlibError("--bag needs --left-topic and --right-topic")
        sequence = bags.read(args.bag, args.left_topic, args.right_topic, calibration,
                             args.max_skew_ms / 1e3)
        rig = "--calib" if calibration else "the camera_info topics"
    else:
        from rovlib.recordings import datasets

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
    from rovlib.estimation import trajectory
    from rovlib.recordings import sequences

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

