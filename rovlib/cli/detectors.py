"""``rovlib detectors``: compare enhancement methods and feature detectors on your images."""

from __future__ import annotations

import argparse
import sys

from rovlib.cli.arguments import _box, _seed, _size
from rovlib.core.errors import RovlibError
from rovlib.studies.feature_comparison import CHANGES, DEFAULT_TOLERANCE_PX
from rovlib.vision import enhance, features


def add_parser(commands) -> None:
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


def _run_detectors(args: argparse.Namespace) -> int:
    import glob
    import os

    from rovlib.core import tables
    from rovlib.core.images import load_frames
    from rovlib.studies import feature_comparison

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

