"""The paper's four methods in the same closed loop, the IMU + mono glue, and the side-by-side
tables (Tables 2-6)."""

import numpy as np
import pytest

from rovlib import experiments, loop
from rovlib.baselines.imu_mono import ImuMonoOdometry
from rovlib.cli import main
from rovlib.sim import scenarios

COMMANDS = ("yaw_command", "surge_command", "heave_command")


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
    # against the renderer's true optical-axis distance (independent of every method)
    error = np.abs(log["distance_raw_m"][valid] - log["distance_m"][valid])
    assert np.median(error) < (0.05 if method == "imu" else 0.005)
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
    rows = [r for r in experiments.run_table(4, duration=1.0, method="laser")]
    assert [r["paper_iae"] for r in rows] == [187.9, 189.8, 77.1, 88.5]
    logs = {(4, "laser", "x"): loop.run(scenarios.scenario("constant-distance"), 1.0,
                                        loop.LoopSettings(method="laser"))}
    times = experiments.loop_times(logs, ["laser"])
    assert times["laser"]["paper_ms"] == 153.0 and times["laser"]["mean_ms"] > 0
    assert "153" in experiments.table6_markdown(times)
    assert main(["experiment", "--table", "4", "--method", "slam", "--out",
                 str(tmp_path / "x.csv")]) == 2
    assert "unknown method 'slam'" in capsys.readouterr().err
