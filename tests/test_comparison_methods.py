"""The paper's four methods in the same closed loop, the IMU + mono glue, and the side-by-side
tables (Tables 2-6)."""

import math

import numpy as np
import pytest
from scipy import stats

from rovlib.live import loop, loop_settings, piloting
from rovlib.studies import cache, campaigns, comparison_columns, experiments, verdicts
from rovlib.methods.imu_mono import ImuMonoOdometry
from rovlib.methods.mono import MonoOdometry
from rovlib.vision import pipeline
from rovlib.cli import main
from rovlib.control import missions

COMMANDS = ("yaw_command", "surge_command", "heave_command")
# |distance_raw - truth| (median, p90) in mm per method, over the whole run and over the 4 s after
# the step: ~2.5 x the measured ones (printed by the test; measured in the comments, over the 36 s
# of the scenario's own first step). IMU + mono's error is as large as the step itself: its scale
# filter is still converging (see test_imu_mono_scale_converges_on_a_moving_camera); here it is
# checked for its size only.
DISTANCE_TOLERANCE_MM = {
    "stereo": {"run": (0.02, 0.045), "step": (0.015, 0.03)},  # 0.007/0.017, 0.006/0.011
    "laser": {"run": (2, 4), "step": (2, 4)},  # 0.73/1.6, 0.70/1.6
    "stereo-vo": {"run": (0.015, 0.04), "step": (0.015, 0.035)},  # 0.006/0.015, 0.006/0.013
}
# Table 4's variable-distance scenario at 0.1 m/s holds 0.4 m for its first 30 s, then steps to
# 0.2 m. The flights here start 20 s into it, the step 10 s after take-off, and end 6 s after the
# step: 16 s a method instead of 36, the step and the 4 s after it the same (every vision method
# is valid from its second frame, the surge settled within a few seconds). Measured both ways, run
# and step medians / p90s (mm): stereo 0.0043/0.011 and 0.0051/0.0080 against 0.0039/0.0087 and
# 0.0049/0.0087 over the full 36 s; laser 0.60/1.5 and 0.56/1.1 against 0.73/1.6 and 0.70/1.6.
STEP_S, FLIGHT_S = 10.0, 16.0


def distance_step(speed: float = 0.1) -> missions.Scenario:
    """Table 4's variable-distance scenario from ``STEP_S`` before its first step, ``FLIGHT_S`` long."""
    s = missions.scenario("variable-distance", speed)
    shift = missions.STEP_S - STEP_S

    def profile(t):
        wanted = s.setpoints(t + shift)
        return math.degrees(wanted.heading_rad), wanted.surge_m_s, wanted.distance_m
    return missions.Scenario(f"{s.name} from {shift:g} s", s.table, s.controlled, speed, FLIGHT_S,
                             f"{s.description}, from {shift:g} s", profile)


@pytest.fixture(scope="module")
def distance_runs():
    s = distance_step()
    return {m: loop.run(s, FLIGHT_S, loop_settings.LoopSettings(method=m))
            for m in loop_settings.VISION_METHODS}


def test_the_shortened_flight_is_the_scenarios_first_step():
    s, full = distance_step(), missions.scenario("variable-distance", 0.1)
    shift = missions.STEP_S - STEP_S
    for t in np.arange(0.0, FLIGHT_S + 1e-9, 0.2):
        assert s.setpoints(t) == full.setpoints(t + shift)
    assert s.setpoints(STEP_S - 0.2).distance_m == 0.4 and s.setpoints(STEP_S).distance_m == 0.2


@pytest.mark.slow
@pytest.mark.parametrize("method", [m for m in loop_settings.VISION_METHODS if m != "imu"])
def test_every_method_measures_and_controls_in_the_same_loop(distance_runs, method):
    log = distance_runs[method]
    assert log.summary["non_finite_commands"] == 0
    assert log["vision_valid"][1:].mean() > 0.85
    valid = log["distance_valid"] == 1
    assert valid[1:].mean() > 0.85
    # against the renderer's true optical-axis distance (independent of every method), over the
    # whole run and over the 4 s after the 0.4 -> 0.2 m step, where the distance is moving: a
    # method that held 0.4 m would be ~0.1 m off there
    true = log["distance_m"]
    error = np.abs(log["distance_raw_m"] - true)
    moving = valid & (log["t"] >= STEP_S) & (log["t"] <= STEP_S + 4)
    assert np.ptp(true[moving]) > 0.1
    for span, kept in (("run", valid), ("step", moving)):
        e = error[kept] * 1e3
        print(f"{method} {span}: distance error median {np.median(e):.3f} mm, p90 "
              f"{np.percentile(e, 90):.3f} mm over {kept.sum()} frames")
        median, p90 = DISTANCE_TOLERANCE_MM[method][span]
        assert np.median(e) <= median and np.percentile(e, 90) <= p90, (method, span)
    # the 0.4 -> 0.2 m step is followed by all (the distance controller closes on vision)
    late = log["t"] > STEP_S + 3
    assert log["distance_m"][late].max() < 0.37


@pytest.mark.slow
def test_imu_mono_is_valid_only_when_right_and_keeps_moving_while_it_converges(distance_runs):
    # the IMU method's velocity is valid only once its scale is known well enough for it
    # (rovlib.methods.imu_mono); at 0.1 m/s, where the tolerance is 20 mm/s, mostly. Scored
    # against the simulator's truth over the interval the velocity spans (the mean of the true
    # surge at its two ends): at most 5 % of the valid ones off by more than max(20 mm/s, 10 %)
    log = distance_runs["imu"]
    assert log.summary["non_finite_commands"] == 0
    valid = log["vision_valid"] == 1
    assert valid[1:].mean() > 0.8  # measured 0.88 over the 16 s flight
    truth = log["surge_m_s"]
    mean_truth = np.r_[truth[0], 0.5 * (truth[1:] + truth[:-1])]
    error = np.abs(log["surge_raw_m_s"] - mean_truth)
    wrong = error > np.maximum(0.020, 0.10 * np.abs(mean_truth))
    exciting = np.array([s.startswith("exciting the scale") for s in log["status"]])
    print(f"imu: velocity valid in {valid[1:].mean():.2f} of the loops, {wrong[valid].sum()} of "
          f"the {valid.sum()} valid ones off; exciting in {exciting.mean():.2f}")
    assert wrong[valid].sum() <= 0.05 * valid.sum()  # measured 0 of 70
    # while its scale converges the loop swings the surge (piloting.Excitation), never stopping
    # the vehicle in the safe state, which would keep the scale from ever converging
    assert log["safe"].sum() == 0
    assert exciting.any()  # measured in 0.12 of the loops
    # at constant speed the distance is not observable (rovlib.methods.inertial): it says so
    # rather than report its prior, and the loop holds depth meanwhile, not following the 0.2 m
    # step: with no distance it cannot
    assert log["distance_valid"].mean() < 0.2
    assert np.mean(["holding depth" in s for s in log["status"]]) > 0.5
    assert np.all(np.isnan(log["distance_raw_m"][log["distance_valid"] == 0]))
    assert log["distance_m"][log["t"] > STEP_S + 3].min() > 0.3


@pytest.mark.slow
def test_mono_methods_process_one_image(distance_runs):
    for method in ("laser", "imu"):
        assert np.nanmax(distance_runs[method]["ms_stereo"]) == 0.0
    assert np.nanmedian(distance_runs["stereo"]["ms_stereo"]) > 0.0


def test_imu_mono_prior_is_not_the_start():
    # the filter's prior is its own, not the distance the run starts at (no truth leaks in)
    from rovlib.methods.imu_mono import PRIOR_DISTANCE_M
    from rovlib.sim import recording

    s = missions.scenario("constant-surge", 0.2)
    camera = recording.build_camera(recording.Rig(), 0)
    start = recording.axis_distance(camera, recording.start_pose(camera, s))
    pilot = piloting.Pilot(loop_settings.LoopSettings(method="imu"), camera.calibration,
                       camera_layout(), mount=camera.mount)
    assert isinstance(pilot.vision, ImuMonoOdometry)
    assert pilot.vision.filter.distance == PRIOR_DISTANCE_M
    assert abs(PRIOR_DISTANCE_M - start) > 0.05


def camera_layout():
    from rovlib.sim.vehicle import PARAMETER_SETS

    return PARAMETER_SETS["videoray"].thrusters


@pytest.mark.slow
def test_side_by_side_tables_and_table6(tmp_path, capsys):
    out = tmp_path / "all.csv"
    assert main(["experiment", "--table", "4", "--method", "all", "--duration", "1.0",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "SLAM lasers" in text and "SLAM IMU" in text and "descriptor front end" in text
    lines = out.read_text().splitlines()
    # "all" is rovlib's own columns: the real ORB-SLAM3 is asked for by name (needs make peers)
    assert len(lines) == 1 + 4 * len(comparison_columns.ROVLIB_COLUMNS)
    assert "orbslam3" not in text
    flights = (tmp_path / "all_flights.csv").read_text().splitlines()
    assert len(flights) == 1 + 4 * len(comparison_columns.ROVLIB_COLUMNS)  # Table 4: four a column
    rows, flights = campaigns.campaign((4,), ("laser",), 1, 1.0)
    times = experiments.loop_times(flights, ["laser"])
    # Table 6's mean is over every loop of every flight (the first loop, without a previous
    # frame, left out), weighted by the loops flown
    loops = np.array([f["loops"] - 1 for f in flights])
    means = np.array([f["loop_ms_mean"] for f in flights])
    assert times["laser"]["mean_ms"] == pytest.approx(np.sum(loops * means) / loops.sum())
    assert f"| {times['laser']['mean_ms']:.1f} |" in experiments.table6_markdown(times)
    assert main(["experiment", "--table", "4", "--method", "slam", "--out",
                 str(tmp_path / "x.csv")]) == 2
    assert "unknown method 'slam'" in capsys.readouterr().err


def test_each_column_flies_its_own_front_end():
    for name, c in comparison_columns.COLUMNS.items():
        settings = comparison_columns.column_settings(name)
        assert settings.method == c.method
        if c.config in comparison_columns.PEER_FRONT_ENDS:  # ORB-SLAM3's own front end, not rovlib's
            assert c.method in loop_settings.PEER_METHODS
        else:
            assert settings.pipeline == comparison_columns.CONFIGS[c.config]
    # the comparison methods and stereo-descriptor share one front end: the fair comparison
    shared = {c.config for c in comparison_columns.COLUMNS.values() if c.method != "stereo"
              and c.config not in comparison_columns.PEER_FRONT_ENDS}
    assert shared == {comparison_columns.COLUMNS["stereo-descriptor"].config}
    assert comparison_columns.column("stereo").name == "stereo-fast"


@pytest.mark.slow
def test_a_killed_campaign_resumes_from_its_flights_file(tmp_path):
    path = tmp_path / "flights.csv"
    rows, flights = campaigns.campaign((4,), ("stereo-fast",), 2, 1.0, flights_path=path)
    assert len(flights) == 8 and [r["seeds"] for r in rows] == [2] * 4
    text = path.read_text()
    # a campaign killed mid-write: a torn last line, and one flight missing
    kept = text.splitlines()[:-1]
    path.write_text("\n".join(kept) + "\n" + kept[-1][:20])
    logs = {}
    again, _ = campaigns.campaign((4,), ("stereo-fast",), 2, 1.0, flights_path=path, logs=logs)
    assert len(logs) == 0 or all(key[1] == "stereo-fast" for key in logs)
    assert [r["iae"] for r in again] == pytest.approx([r["iae"] for r in rows], rel=1e-6)
    # a flight of other code is never reused
    rows_other = path.read_text().replace(cache.code_version(), "0" * 16)
    path.write_text(rows_other)
    assert campaigns._read_flights(path, cache.code_version()) == {}


def test_a_cells_interval_is_of_its_seeds_and_the_comparison_is_paired():
    flights = [{"column": c, "scenario": "constant-surge", "speed_m_s": 0.1, "seed": s,
                "iae_surge": v, "loop_ms_mean": 10.0, "bottom_contacts": 0}
               for c, values in (("stereo-fast", (1.0, 2.0, 3.0)), ("laser", (1.5, 2.4, 3.6)))
               for s, v in enumerate(values)]
    # unpaired, the seeds' spread (sd 1, t(0.975, 2) = 4.303) would swamp laser's 20 % more
    rows = experiments.aggregate(flights, (3,), ["stereo-fast", "laser"])
    a = next(r for r in rows if r["method"] == "stereo-fast" and r["condition"].endswith("constant course")
             and r["speed_m_s"] == 0.1)
    assert a["ci95"] == pytest.approx(4.302653 * 1.0 / np.sqrt(3), rel=1e-5)
    # paired on log IAE (laser / stereo-fast = 1.5, 1.2, 1.2): with two degrees of freedom
    # Student's t has the closed form P(|T| > t) = 1 - t / sqrt(2 + t^2): 0.0747
    d = np.log([1.5, 1.2, 1.2])
    t = d.mean() / (d.std(ddof=1) / np.sqrt(3))
    (c,) = verdicts.table_family(flights, "surge", "stereo-fast")
    assert c["ratio"] == pytest.approx((1.5 * 1.2 * 1.2) ** (1 / 3))
    assert c["p"] == pytest.approx(1 - t / np.sqrt(2 + t * t)) and c["verdict"] == "not shown"


@pytest.mark.slow
def test_the_command_prints_a_table_per_iae_and_what_the_tests_show(tmp_path, capsys):
    # from the command: --seeds 2 prints the intervals, the marks and one sentence per column
    # and IAE; the CSV has a row per flight and column
    out = tmp_path / "t5.csv"
    assert main(["experiment", "--table", "5", "--method", "stereo-fast,stereo-descriptor",
                 "--seeds", "2", "--duration", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.count("±") >= 6 and text.count("Against stereo-fast") == 3
    assert sum(text.count(mark) for mark in "↑↓·") >= 3  # the one flight, once in each IAE's table
    for q in experiments.QUANTITIES:
        assert f"stereo-descriptor has a lower {q} IAE than stereo-fast in " in text
    lines = out.read_text().splitlines()
    assert lines[0].split(",") == list(experiments.TABLE_COLUMNS)
    assert len(lines) == 1 + 2  # Table 5 is one flight: a row for each column


class _UnitScale(MonoOdometry):
    """The monocular front end with D = 1: its twist is v_unit, the IMU filter's measurement."""

    def _scale(self, gray, unit_twist, valid):
        return 1.0, True, "ok"

    def _interval_scale(self, distance_m, ok):
        return 1.0


@pytest.mark.slow
def test_the_imu_filters_visual_noise_covers_the_mono_front_end():
    # the noise the scale filter assumes on v_unit (rovlib.methods.inertial.VISUAL_NOISE) against
    # the front end's error on rendered frames: the rendered truth's mean twist over the
    # interval over the rendered distance. Covered (mean NIS within the chi-square upper bound of
    # 3 dof) without being many times too large (the filter would then waste its accelerations)
    from rovlib.methods.inertial import ScaleFilter
    from rovlib.sim import recording

    camera = recording.build_camera(recording.Rig(), 3)
    frames = list(recording.fly(missions.scenario("constant-surge", 0.2), 12.0, camera=camera,
                                seed=3))
    front = _UnitScale(camera.calibration, pipeline.DESCRIPTOR, 5.0)
    model = ScaleFilter()
    nis, along = [], []
    for k, frame in enumerate(frames):
        estimate = front.process(*frame.images)
        if k < 5 or not estimate.valid:  # from rest and past the start (the ramp up)
            continue
        truth = recording.interval_twist(frames[k - 1], frame)[:3] / frame.distance_m
        error = estimate.twist[:3] - truth
        nis.append(float(error @ np.linalg.solve(model.visual_noise(truth), error)))
        along.append(float(error @ truth) / float(truth @ truth))
    nis = np.array(nis)
    print(f"{nis.size} intervals: mean NIS {nis.mean():.2f} (3 if exact), along-track error "
          f"{np.std(along):.1%} of |v_unit|")
    assert nis.size >= 40
    assert nis.mean() <= stats.chi2.ppf(0.975, 3 * nis.size) / nis.size
    assert nis.mean() > 1.0
