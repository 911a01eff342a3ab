"""``rovlib geometry``: rig design: baselines, tilts and frame rates that keep 75 % overlap."""

from __future__ import annotations

import argparse
import math

from rovlib.cli.arguments import _numbers, _range, _size
from rovlib.core import config


def add_parser(commands) -> None:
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


def _run_geometry(args: argparse.Namespace) -> int:
    from rovlib.calibration.geometry import Camera, design_rig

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


def _millimetres(metres: float) -> str:
    return "inf" if math.isinf(metres) else f"{metres * 1e3:.1f}"

