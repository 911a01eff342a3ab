"""Time and score ``rovlib.vision.stereo.match``: each block-matching method, restricted and whole row.

    python benchmarks/stereo_matching.py [--repeats N] [--json out.json]

(From a checkout whose rovlib is not the installed one, run ``PYTHONPATH=. python benchmarks/...``.)
A rendered 768x576 pool pair 0.4 m above a flat floor is rectified with the simulator's calibration
and ORB (500 points) runs on the left image; every method is then timed round-robin (one call of
each in turn, ``repeats`` times, medians and 95th percentiles) over three searches:

- ``prior``: the disparities of 0.4 m +- 10 %, as a distance estimate from the previous frame gives
  (target: <= ~10 ms for 500 points),
- ``working``: the paper's whole working range 0.2-0.6 m,
- ``row``: the whole row, d from 0 to x (the paper's configuration),

plus ccoeff with ``cross_check``. Accuracy is measured against the plane's
disparity b f (n . ray) / h (median |error|, share within 0.5 px, valid share of all points and of
the points whose counterpart is inside the right image), and on the real Middlebury Aloe pair at
half size against its ground truth (median |error|, share within 1 px, gross errors > 3 px among
the valid matches and among the unfiltered best matches).
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from rovlib.vision import stereo
from rovlib.core.data import data_path
from rovlib.vision.features import Method
from rovlib.core.images import read_gray
from rovlib.sim.optics import POOL, TURBID
from rovlib.sim.camera import Mount, StereoCamera, simulated_calibration
from rovlib.sim.scene import Seabed, euvp_texture
from rovlib.core.timing import round_robin

import benchmark_cli as cli

DEPTH = 2.0
HEIGHT = 0.4
POINTS = 500
TARGET_MS = 10.0


def rendered_pair(optics=POOL, right_gain: float = 1.0):
    """Rectified pair at HEIGHT, its ORB points and each point's true disparity."""
    calibration = simulated_calibration()
    rig = StereoCamera(calibration, Seabed(depth=DEPTH, texture=euvp_texture(seed=0)), Mount(),
                       optics, seed=0)
    eta = np.array([0.3, -0.2, 0.0, 0.0, 0.0, 0.0])
    (_, position), _ = rig.poses(eta)
    eta[2] = DEPTH - HEIGHT - position[2]
    left, right, truth = rig.render(eta)
    rect_left, rect_right = calibration.rectifier().rectify(left, right)
    if right_gain != 1.0:  # a right camera exposed differently from the left
        rect_right = cv2.convertScaleAbs(rect_right, alpha=right_gain)
    points = Method("orb", max_features=POINTS).detect(rect_left).points
    f, cx, cy, b = stereo.rectified_parameters(calibration)
    down = truth.left_rotation[2]
    normal = calibration.R1 @ down
    rays = np.column_stack([(points[:, 0] - cx) / f, (points[:, 1] - cy) / f, np.ones(len(points))])
    expected = b * f * (rays @ normal) / (truth.distance_m * down[2])
    half = stereo.DEFAULT_WINDOW // 2
    width = calibration.image_size[0]
    xr = np.floor(points[:, 0] + 0.5) - expected
    visible = (xr >= half + 1) & (xr <= width - 2 - half)
    ranges = {"prior": stereo.disparity_range(f, b, (0.9 * HEIGHT, 1.1 * HEIGHT), margin=0.0),
              "working": stereo.disparity_range(f, b, (0.2, 0.6), margin=0.0),
              "row": None}
    return rect_left, rect_right, points, expected, visible, ranges


def aloe_half():
    """Middlebury Aloe at half size; GT from 2x2 blocks whose four known values agree in 1 px."""
    left = read_gray(data_path("middlebury_aloe", "aloeL.jpg"))
    right = read_gray(data_path("middlebury_aloe", "aloeR.jpg"))
    gt = read_gray(data_path("middlebury_aloe", "aloeGT.png")).astype(float)
    h, w = gt.shape[0] // 2 * 2, gt.shape[1] // 2 * 2
    size = (w // 2, h // 2)
    left = cv2.resize(left[:h, :w], size, interpolation=cv2.INTER_AREA)
    right = cv2.resize(right[:h, :w], size, interpolation=cv2.INTER_AREA)
    blocks = gt[:h, :w].reshape(h // 2, 2, w // 2, 2)
    known = (blocks > 0).all(axis=(1, 3)) & (np.ptp(blocks, axis=(1, 3)) <= 1)
    gt = np.where(known, blocks.mean(axis=(1, 3)) / 2, 0.0)
    points = Method("orb", max_features=1000).detect(left).points
    px = np.floor(points + 0.5).astype(int)
    truth = gt[px[:, 1], px[:, 0]]
    return left, right, points[truth > 0], truth[truth > 0]


def _accuracy(result, expected, visible=None, tolerance=0.5) -> dict:
    error = np.abs(result.disparity - expected)[result.valid]
    out = {"valid_share": float(result.valid.mean()) if len(result) else 0.0,
           "median_abs_error_px": float(np.median(error)) if error.size else None,
           f"within_{tolerance:g}px": float(np.mean(error <= tolerance)) if error.size else None,
           "reasons": result.counts()}
    if visible is not None:
        out["valid_share_of_visible"] = float(result.valid[visible].mean())
    return out


def run(repeats: int = 30) -> dict:
    rect_left, rect_right, points, expected, visible, ranges = rendered_pair()
    cases = {f"{method} {name}": dict(method=method, disparity_range=search)
             for name, search in ranges.items() for method in stereo.METHODS}
    cases["ccoeff prior cross_check"] = dict(method="ccoeff", disparity_range=ranges["prior"],
                                             cross_check=True)
    cases["ccoeff row cross_check"] = dict(method="ccoeff", cross_check=True)
    calls = {name: (lambda kw=kw: stereo.match(rect_left, rect_right, points, **kw))
             for name, kw in cases.items()}
    timings = round_robin(calls, repeats)
    rendered = {name: _accuracy(stereo.match(rect_left, rect_right, points, **kw), expected,
                                visible) for name, kw in cases.items()}

    # The paper's ranking needs harder scenes than a well-lit pool: murky water, and cameras whose
    # exposures differ. Accuracy only (same ORB budget, whole row and prior range).
    scenes = {"pool": rendered_pair(), "turbid": rendered_pair(TURBID),
              "pool, right +25 % gain": rendered_pair(POOL, 1.25)}
    ranking = {}
    for scene, (sl, sr, sp, se, sv, sranges) in scenes.items():
        for search in ("prior", "row"):
            for method in stereo.METHODS:
                result = stereo.match(sl, sr, sp, method, disparity_range=sranges[search])
                ranking[f"{scene} / {search} / {method}"] = _accuracy(result, se, sv)

    left, right, aloe_points, truth = aloe_half()
    middlebury = {}
    for method in stereo.METHODS:
        for cross in (False, True):
            result = stereo.match(left, right, aloe_points, method, cross_check=cross)
            entry = _accuracy(result, truth, tolerance=1.0)
            entry["gross_over_3px_valid"] = float(
                np.mean(np.abs(result.disparity - truth)[result.valid] > 3))
            if not cross:
                loose = 10.0 if method == "sqdiff" else -1.0
                raw = stereo.match(left, right, aloe_points, method, score_threshold=loose,
                                   ratio=1.0)
                entry["gross_over_3px_unfiltered"] = float(
                    np.mean(np.abs(raw.disparity - truth)[raw.valid] > 3))
                entry["within_1px_unfiltered"] = float(
                    np.mean(np.abs(raw.disparity - truth)[raw.valid] <= 1))
            middlebury[method + (" cross_check" if cross else "")] = entry
    return {"size": [rect_left.shape[1], rect_left.shape[0]], "points": int(len(points)),
            "visible_points": int(visible.sum()), "height_m": HEIGHT,
            "ranges_px": {k: (list(v) if v else "0..x") for k, v in ranges.items()},
            "opencv": cv2.__version__, "threads": cv2.getNumThreads(), "repeats": repeats,
            "target_ms": TARGET_MS, "time_ms": timings, "rendered": rendered,
            "ranking": ranking,
            "middlebury_half": {"points_with_gt": int(len(aloe_points)),
                                "size": [left.shape[1], left.shape[0]], "methods": middlebury}}


def main(argv: list[str] | None = None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--repeats", type=cli.count, default=30, help="timed calls per case")
    parser.add_argument("--json", type=cli.output_file, help="also write the results here")
    args = parser.parse_args(argv)
    result = run(args.repeats)
    print(f"OpenCV {result['opencv']}, {result['threads']} threads; rendered pool pair "
          f"{result['size'][0]}x{result['size'][1]} at {HEIGHT} m, {result['points']} ORB points "
          f"({result['visible_points']} with a counterpart in the right image); ranges "
          f"{result['ranges_px']}; target <= {TARGET_MS:g} ms for the prior range")
    print(f"{'case':<27} {'median':>7} {'p95':>7} ms | {'valid':>5} {'of vis':>6} "
          f"{'med|e|':>7} {'<=0.5px':>7}")
    for name, t in result["time_ms"].items():
        a = result["rendered"][name]
        print(f"{name:<27} {t['median']:7.2f} {t['p95']:7.2f}    | {a['valid_share']:5.2f} "
              f"{a['valid_share_of_visible']:6.2f} {a['median_abs_error_px']:7.3f} "
              f"{a['within_0.5px']:7.3f}")
    print(f"{'scene / search / method':<40} {'points':>6} {'valid':>5} {'of vis':>6} "
          f"{'med|e|':>7} {'<=0.5px':>7}")
    for name, a in result["ranking"].items():
        median = a["median_abs_error_px"]
        within = a["within_0.5px"]
        print(f"{name:<40} {sum(a['reasons'].values()):6d} {a['valid_share']:5.2f} "
              f"{a['valid_share_of_visible']:6.2f} "
              f"{median if median is not None else float('nan'):7.3f} "
              f"{within if within is not None else float('nan'):7.3f}")
    m = result["middlebury_half"]
    print(f"Middlebury Aloe at half size {m['size'][0]}x{m['size'][1]}, {m['points_with_gt']} ORB "
          f"points with GT, whole row:")
    print(f"{'method':<20} {'valid':>5} {'med|e|':>7} {'<=1px':>6} {'>3px':>6} | unfiltered "
          f"{'<=1px':>6} {'>3px':>6}")
    for name, a in m["methods"].items():
        extra = (f"{a['within_1px_unfiltered']:6.3f} {a['gross_over_3px_unfiltered']:6.3f}"
                 if "gross_over_3px_unfiltered" in a else "")
        print(f"{name:<20} {a['valid_share']:5.2f} {a['median_abs_error_px']:7.3f} "
              f"{a['within_1px']:6.3f} {a['gross_over_3px_valid']:6.3f} |            {extra}")
    cli.write_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
