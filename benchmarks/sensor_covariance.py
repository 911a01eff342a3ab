"""How far the covariance rovlib sends to ArduSub can be trusted: the true errors of rendered
flights against the velocity's least-squares covariance and the distance's plane-fit variance.

    python benchmarks/sensor_covariance.py [--frames 30] [--json out.json]

Nine cells (surveys with a heading step, a turn with a distance step, 0.2 and 0.6 m, a fast yaw,
relief, turbid water, the camera tilted 20° forward), each a window of ``--frames`` rendered
pairs (50 and 40 for the first three at the default) run through ``pipeline.FAST``. For every
valid interval: the normalised error e Σ⁻¹ e of the camera's velocity (u, v, w) against
``truth.csv``'s twist, which is χ² with 3 degrees of freedom if Σ is right (frames differ from
the body's by a rotation, which leaves it unchanged), and of the distance along the optical axis
against the renderer's. Printed per cell and over all: the share within the 95 % ellipse of Σ
as it is and of Σ × ``mavlink_sensor.VARIANCE_SCALE`` (``DISTANCE_VARIANCE_SCALE`` for the
distance), the median over χ²'s median, and the variance factor that would cover 95 %. The
numbers in docs/ardusub.md are this script's at the defaults (a minute or two on one core).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from scipy import stats

from rovlib.control import missions
from rovlib.vision import pipeline
from rovlib.live.mavlink_sensor import DISTANCE_VARIANCE_SCALE, VARIANCE_SCALE
from rovlib.sim import recording

import benchmark_cli as cli

# (label, scenario, speed m/s, distance m or None, start s, frames at --frames 30, rig)
CELLS = (
    ("survey", "survey", 0.15, None, 20.0, 50, {}),
    ("combined turn", "combined", 0.2, None, 28.0, 40, {}),
    ("variable distance", "variable-distance", 0.2, None, 10.0, 40, {}),
    ("0.2 m", "envelope", 0.2, 0.2, 5.0, 30, {}),
    ("0.6 m, 0.3 m/s", "envelope", 0.3, 0.6, 5.0, 30, {}),
    ("fast yaw", "envelope-yaw", 0.2, 0.45, 5.0, 30, {}),
    ("relief 0.3 m", "envelope", 0.2, 0.3, 5.0, 30, {"condition": "relief"}),
    ("turbid", "envelope", 0.2, 0.45, 5.0, 30, {"water": "turbid"}),
    ("tilt 20°", "survey", 0.15, None, 20.0, 30, {"tilt_rad": math.radians(20)}),
)


def cell(scenario, speed, distance, start, frames, rig):
    """(velocity χ², distance χ², intervals) of one window."""
    camera = recording.build_camera(recording.Rig(**rig))
    window = recording.fly_window(missions.scenario(scenario, speed, distance), start, frames,
                                  camera=camera)
    truth = recording.truth_rows(window)
    vision = pipeline.VisionPipeline(camera.calibration, pipeline.FAST)
    velocity, bottom = [], []
    for k, frame in enumerate(window):
        estimate = vision.process(*frame.images)
        if k and estimate.valid and estimate.covariance is not None:
            error = estimate.twist[:3] - np.array([truth[k - 1][q] for q in "uvw"])
            velocity.append(float(error @ np.linalg.solve(estimate.covariance[:3, :3], error)))
        if estimate.distance_valid and estimate.bottom is not None:
            bottom.append(((estimate.distance_m - frame.distance_m) /
                           estimate.bottom.distance_std) ** 2)
    return np.array(velocity), np.array(bottom), len(window) - 1


def summary(chi2: np.ndarray, dof: int, scale: float) -> dict:
    limit = stats.chi2.ppf(0.95, dof)
    if not len(chi2):
        return {"n": 0}
    return {"n": int(len(chi2)), "within_95": float(np.mean(chi2 <= limit)),
            "within_95_scaled": float(np.mean(chi2 / scale <= limit)),
            "median_ratio": float(np.median(chi2) / stats.chi2.median(dof)),
            "scale_for_95": float(np.quantile(chi2, 0.95) / limit)}


def main(argv=None) -> int:
    parser = cli.parser(__doc__)
    parser.add_argument("--frames", type=cli.count, default=30,
                        help="frames a window (the first three cells get 5/3 and 4/3 of it)")
    parser.add_argument("--json", type=cli.output_file, help="also write the results as JSON")
    args = parser.parse_args(argv)
    results, every_velocity, every_bottom = {}, [], []
    print(f"{'cell':18s} {'valid':>9s} {'v in 95%':>9s} {'x scale':>8s} {'median':>7s} "
          f"{'d in 95%':>9s} {'x scale':>8s}")
    for label, scenario, speed, distance, start, frames, rig in CELLS:
        clock = time.perf_counter()
        n = max(3, round(frames * args.frames / 30))
        velocity, bottom, intervals = cell(scenario, speed, distance, start, n, rig)
        every_velocity.append(velocity)
        every_bottom.append(bottom)
        v, d = summary(velocity, 3, VARIANCE_SCALE), summary(bottom, 1, DISTANCE_VARIANCE_SCALE)
        results[label] = {"intervals": intervals, "velocity": v, "distance": d}
        print(f"{label:18s} {v['n']:4d}/{intervals:<4d} {v.get('within_95', math.nan):9.0%} "
              f"{v.get('within_95_scaled', math.nan):8.0%} {v.get('median_ratio', math.nan):7.2f} "
              f"{d.get('within_95', math.nan):9.0%} {d.get('within_95_scaled', math.nan):8.0%}"
              f"   ({time.perf_counter() - clock:.0f} s)", flush=True)
    v = summary(np.concatenate(every_velocity), 3, VARIANCE_SCALE)
    d = summary(np.concatenate(every_bottom), 1, DISTANCE_VARIANCE_SCALE)
    results["all"] = {"velocity": v, "distance": d}
    print(f"all: velocity {v['n']} intervals, {v['within_95']:.0%} within the 95 % ellipse, "
          f"{v['within_95_scaled']:.0%} x {VARIANCE_SCALE:g}; median chi2 / chi2(3)'s "
          f"{v['median_ratio']:.2f}; 95 % covered x {v['scale_for_95']:.2f}")
    print(f"all: distance {d['n']} frames, {d['within_95']:.0%} within the 95 % interval, "
          f"{d['within_95_scaled']:.0%} x {DISTANCE_VARIANCE_SCALE:g}; 95 % covered x "
          f"{d['scale_for_95']:.2f}")
    cli.write_json(results, args.json, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
