"""The paper's four methods in the same closed loop, the IMU + mono glue, and the side-by-side
tables (Tables 2-6)."""

import numpy as np
import pytest

from rovlib import experiments, loop
from rovlib.baselines.imu_mono import ImuMonoOdometry
from rovlib.cli import main
from rovlib.sim import scenarios

COMMANDS = ("yaw_command", "surge_command", "heave_command")
# |distance_raw - truth| (median, p90) in mm per method, over the whole 36 s run and over the 4 s
# after the step: ~2.5 x the measured ones (printed by the test; measured in the comments). IMU +
# mono's error is as large as the step itself: its scale filter is still converging (see
# test_imu_mono_scale_converges_on_a_moving_camera); here it is checked for its size only.
DISTANCE_TOLERANCE_MM = {
    "stereo": {"run": (0.02, 0.045), "step": (0.015, 0.03)},  # 0.007/0.017, 0.006/0.011
    "laser": {"run": (2, 4), "step": (2, 4)},  # 0.73/1.6, 0.70/1.6
    "stereo-vo": {"run": (0.015, 0.04), "step": (0.015, 0.035)},  # 0.006/0.015, 0.006/0.013
    "imu": {"run": (56, 130), "step": (120, 140)},  # 23/53, 48/55
}


@pytest.fixture(scope="module")
def distance_runs():
    s = scenarios.scenario("variable-distance", 0.1)
    return {m: loop.run(s, 36.0, loop.LoopSettings(method=m)) for m in loop.VISION_METHODS}


@pytest.mark.parametrize("method", loop.VISION_METHODS)
def test_every_method_measures_and_controls_in_the_same_loop(distance_runs, method):
    log = distance_runs[method]
    assert log.summary["non_finite_commands"] == 0
    assert log["vision_valid"][1:].mean() > 0.85
    valid = log["distance_valid"] == 1
    # against the renderer's true optical-axis distance (independent of every method), over the
    # whole run and over the 4 s after the 0.4 -> 0.2 m step at 30 s, where the distance is
    # moving: a method that held 0.4 m would be ~0.1 m off there
    true = log["distance_m"]
    error = np.abs(log["distance_raw_m"] - true)
    moving = valid & (log["t"] >= 30) & (log["t"] <= 34)
    assert np.ptp(true[moving]) > 0.1
    for span, kept in (("run", valid), ("step", moving)):
        e = error[kept] * 1e3
        print(f"{method} {span}: distance error median {np.median(e):.3f} mm, p90 "
              f"{np.percentile(e, 90):.3f} mm over {kept.sum()} frames")
        median, p90 = DISTANCE_TOLERANCE_MM[method][span]
        assert np.median(e) <= median and np.percentile(e, 90) <= p90, (method, span)
    # the 0.4 -> 0.2 m step at 30 s is followed by all (the distance controller closes on vision)
    late = log["t"] > 33
    assert log["distance_m"][late].max() < 0.37


def test_stereo_measures_distance_better_than_imu_mono(distance_runs):
    def median_error(log):
        valid = log["distance_valid"] == 1
        return np.median(np.abs(log["distance_raw_m"][valid] - log["distance_m"][valid]))

    assert median_error(distance_runs["stereo"]) < median_error(distance_runs["imu"]) / 5


def test_mono_methods_process_one_image(distance_runs):
    for method in ("laser", "imu"):
        assert np.nanmax(distance_runs[method]["ms_stereo"]) == 0.0
    assert np.nanmedian(distance_runs["stereo"]["ms_stereo"]) > 0.0


def test_imu_mono_scale_converges_on_a_moving_camera():
    # the IMU method's distance comes from its scale filter only: started 50 % wrong, the
    # vehicle surging at 0.2 m/s brings it to the true distance
    s = scenarios.scenario("constant-surge", 0.2)
    original = loop.vision_method

    def wrong_prior(settings, calibration, mount=None, distance0=0.4):
        return ImuMonoOdometry(calibration, rate_hz=5.0, mount=mount, distance0=0.6,
                               distance_std0=0.3)

    try:
        loop.vision_method = wrong_prior
        log = loop.run(s, 20.0, loop.LoopSettings(method="imu"))
    finally:
        loop.vision_method = original
    error = np.abs(log["distance_raw_m"] - log["distance_m"])
    assert error[0] > 0.15  # the prior: 0.6 m for a true 0.4 m
    # at constant speed D is observable only slowly (module docstring of rovlib.baselines.inertial):
    # the error falls by an order of magnitude in 20 s, not at once
    assert np.median(error[log["t"] > 18]) < 0.03 and error[log["t"] > 18].max() < 0.04


def test_side_by_side_tables_and_table6(tmp_path, capsys):
    out = tmp_path / "all.csv"
    assert main(["experiment", "--table", "4", "--method", "all", "--duration", "1.0",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "SLAM lasers" in text and "SLAM IMU" in text
    lines = out.read_text().splitlines()
    assert len(lines) == 1 + 4 * 4
    log = loop.run(scenarios.scenario("constant-distance"), 1.0, loop.LoopSettings(method="laser"))
    times = experiments.loop_times({(4, "laser", "x"): log}, ["laser"])
    assert times["laser"]["mean_ms"] == pytest.approx(np.mean(log["loop_ms"][1:]))
    assert f"| {times['laser']['mean_ms']:.1f} |" in experiments.table6_markdown(times)
    assert main(["experiment", "--table", "4", "--method", "slam", "--out",
                 str(tmp_path / "x.csv")]) == 2
    assert "unknown method 'slam'" in capsys.readouterr().err
