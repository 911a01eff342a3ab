"""``rovlib calibrate``: stereo calibration and rectification from chessboard pairs."""

from __future__ import annotations

import argparse

import numpy as np
from rovlib.cli.arguments import _size


def add_parser(commands) -> None:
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


def _run_calibrate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rovlib.calibration.rectification import calibrate_files, check_calibration_path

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

