"""Time the enhancement methods and ORB on real 768 x 576 underwater frames (targets: docs/benchmarks.md).

    python benchmarks/enhancement.py [--repeats N] [--json out.json]

Each enhancement method must take at most 2 ms on a 768 x 576 grey frame; ORB detection and
description must fit the paper's 150 ms budget for detection and matching with room to spare. The
methods are timed round-robin in one run (one call of each in turn, ``repeats`` times) so that the
machine's load affects them alike; medians and 95th percentiles are reported, never a single run.
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from rovlib.core import data
from rovlib.vision import enhance, features
from rovlib.core.timing import round_robin

import benchmark_cli as cli

SIZE = (768, 576)
ENHANCEMENT_TARGET_MS = 2.0
DETECTION_BUDGET_MS = 150.0


def frames() -> dict[str, np.ndarray]:
    """Real frames at the paper's size: an EUVP reef photograph and a SUBVO pool-floor frame."""
    reef = data.euvp_frames(SIZE, count=1)[0].image
    pool = data.subvo_frames(SIZE, count=1)[0].image
    return {"euvp grey": enhance.to_gray(reef), "euvp colour": reef,
            "subvo grey": enhance.to_gray(pool), "subvo colour": pool}


def run(repeats: int = 300, orb_repeats: int = 60) -> dict:
    """All timings of this benchmark, as a JSON-ready dict."""
    images = frames()
    enhancement_calls = {f"{method} / {frame}": (lambda f=function, i=image: f(i))
                         for method, function in enhance.METHODS.items()
                         for frame, image in images.items()}
    orb_calls = {}
    for frame in ("euvp grey", "subvo grey"):
        gray = enhance.histogram_equalisation(images[frame])
        for n in (500, 1000):
            method = features.Method("orb", max_features=n)
            orb_calls[f"orb {n} detect+describe / {frame}"] = (lambda m=method, g=gray: m.detect(g))
        method = features.Method("orb", max_features=1000)
        first = method.detect(gray)
        orb_calls[f"orb 1000 match / {frame}"] = (lambda m=method, a=first: m.match(a, a))
    return {"size": list(SIZE), "opencv": cv2.__version__, "threads": cv2.getNumThreads(),
            "enhancement_ms": round_robin(enhancement_calls, repeats),
            "orb_ms": round_robin(orb_calls, orb_repeats),
            "targets_ms": {"enhancement": ENHANCEMENT_TARGET_MS,
                           "detection_and_matching": DETECTION_BUDGET_MS}}


def main(argv: list[str] | None = None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--repeats", type=cli.count, default=300,
                        help="timed calls per enhancement")
    parser.add_argument("--orb-repeats", type=cli.count, default=60,
                        help="timed calls per ORB case")
    parser.add_argument("--json", type=cli.output_file, help="also write the results here")
    args = parser.parse_args(argv)
    result = run(args.repeats, args.orb_repeats)
    print(f"OpenCV {result['opencv']}, {result['threads']} threads, frames {SIZE[0]}x{SIZE[1]}")
    for group, target in (("enhancement_ms", ENHANCEMENT_TARGET_MS),
                          ("orb_ms", DETECTION_BUDGET_MS)):
        print(f"{group[:-3]:<40} {'median':>8} {'p95':>8} {'max':>8}  (target {target:g} ms)")
        for name, t in result[group].items():
            print(f"  {name:<38} {t['median']:8.3f} {t['p95']:8.3f} {t['max']:8.3f}")
    cli.write_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
