"""The closed loop, thruster mixing of normalised demands, the IAE, and the experiment tables."""

import math

import numpy as np
import pytest

from rovlib.control import mixing as control
from rovlib.live import loop, loop_settings, scoring
from rovlib.studies import campaigns, experiments
from rovlib.vision import pipeline
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.control import missions
from rovlib.sim.vehicle import VIDEORAY_PRO3

LAYOUT = VIDEORAY_PRO3.thrusters


def test_capacity_is_what_the_thrusters_can_push():
    port = LAYOUT.thrusters[0]
    ahead = 2 * port.k_forward * port.n_max ** 2  # both horizontal thrusters full ahead, k n|n|
    limits = control.capacity(LAYOUT)
    assert limits["surge"][1] == pytest.approx(ahead)
    assert limits["surge"][0] == pytest.approx(-2 * port.k_reverse * port.n_max ** 2)
    lever = abs(port.position[1])
    assert limits["yaw"][1] == pytest.approx(2 * lever * port.k_reverse * port.n_max ** 2)


def test_step_overshoot_past_each_new_setpoint():
    t = np.arange(8) * 0.2
    log = {"t": t, "distance_setpoint_m": np.array([0.4, 0.4, 0.2, 0.2, 0.2, 0.6, 0.6, 0.6]),
           "distance_m": np.array([0.4, 0.4, 0.3, 0.19, 0.2, 0.3, 0.62, 0.61])}
    assert scoring.step_overshoot(log, "distance") == pytest.approx(0.02)  # 0.01 below 0.2, 0.02 above 0.6
    log["distance_m"] = np.array([0.4, 0.5, 0.3, 0.21, 0.2, 0.3, 0.5, 0.6])  # no step passed (0.5 is before one)
    assert scoring.step_overshoot(log, "distance") == 0.0
    heading = {"t": t, "heading_setpoint_deg": np.array([270, 270, 0, 0, 0, 0, 0, 0.0]),  # +90 through 360
               "heading_deg": np.array([270, 270, 300, 355, 3, 1, 359, 0.0])}
    assert scoring.step_overshoot(heading, "heading") == pytest.approx(3.0)
    assert scoring.step_overshoot({"t": t, "surge_setpoint_m_s": np.full(8, 0.2), "surge_m_s": np.full(8, 0.3)},
                               "surge") == 0.0  # no step: nothing to overshoot
    with pytest.raises(RovlibError, match="unknown quantity"):
        scoring.step_overshoot(log, "roll")


def test_ratios_between_table_rows():
    rows = [{"table": t, "condition": r.condition, "iae": float(i + 1), "paper_iae": r.paper[0]}
            for t in (2, 3, 4, 5) for i, r in enumerate(experiments.TABLES[t])]
    ours = experiments.ratios(rows)
    # Tables 2-4 list variable 0.1, variable 0.2, constant 0.1, constant 0.2 (IAE 1, 2, 3, 4 here)
    assert ours["T2 variable/constant at 0.1 m/s"] == pytest.approx(1 / 3)
    assert ours["T4 variable/constant at 0.2 m/s"] == pytest.approx(2 / 4)
    assert ours["T3 variable, 0.2/0.1 m/s"] == 2.0 and ours["T3 constant, 0.2/0.1 m/s"] == pytest.approx(4 / 3)
    assert ours["T5 surge/variable at 0.2 m/s"] == 2 / 2 and ours["T5 distance/variable at 0.2 m/s"] == 3 / 2
    assert len(ours) == 3 * 4 + 3
    paper = experiments.ratios(rows, "paper_iae")
    assert paper["T2 variable/constant at 0.1 m/s"] == pytest.approx(58.823 / 28.432)
    assert paper["T5 distance/variable at 0.2 m/s"] == pytest.approx(1283.5 / 130.3)
    partial = experiments.ratios([r for r in rows if r["table"] == 3])
    assert set(partial) == {"T3 variable/constant at 0.1 m/s", "T3 variable/constant at 0.2 m/s",
                            "T3 variable, 0.2/0.1 m/s", "T3 constant, 0.2/0.1 m/s"}


def test_normalised_mix_saturates_and_never_passes_nan():
    full = control.normalised_mix(LAYOUT, 1.0, 0.0, 0.0)
    assert np.allclose(full, [1, 1, 0])
    assert np.allclose(control.normalised_mix(LAYOUT, 5.0, 0.0, 0.0), full)
    for bad in (math.nan, math.inf, None):
        commands = control.normalised_mix(LAYOUT, bad, bad, bad)
        assert np.all(np.isfinite(commands)) and np.allclose(commands, 0)


def test_iae_against_a_hand_computed_integral():
    log = loop.Log()
    for k, (sp, value) in enumerate(((10.0, 0.0), (10.0, 5.0), (350.0, 10.0), (0.0, 0.0))):
        row = {c: 0.0 for c in loop.LOG_COLUMNS}
        row.update(t=0.2 * k, heading_setpoint_deg=sp, heading_deg=value)
        log.add(**row)
    # |10-0|*0.2 + |10-5|*0.2 + |wrap(350-10)| = 20 deg * 0.2 (the last sample closes the interval)
    assert scoring.iae(log, "heading") == pytest.approx(2.0 + 1.0 + 4.0)
    with pytest.raises(RovlibError, match="known: heading, surge, distance"):
        scoring.iae(log, "roll")


@pytest.mark.slow
def test_heading_step_settles_with_the_papers_factors():
    log = loop.run(missions.scenario("variable-heading", 0.2), 58.0,
                   loop_settings.LoopSettings(measurement="truth"))
    late = (log["t"] > 50) & (log["t"] < 58)
    error = (log["heading_setpoint_deg"] - log["heading_deg"] + 180) % 360 - 180
    # the 90 deg step of t = 30 s has settled to a few degrees (compass noise 1 deg, tether pull)
    assert np.abs(error[late]).max() < 6.0 and np.abs(error[late]).mean() < 3.0
    assert np.abs(log["surge_m_s"][late] - 0.2).max() < 0.03


@pytest.mark.slow
def test_stereo_in_the_loop_measures_and_commands_finite(monkeypatch):
    log = loop.run(missions.scenario("constant-distance", 0.1), 6.0, loop_settings.LoopSettings())
    assert log["vision_valid"][1:].mean() > 0.9
    for column in ("yaw_command", "surge_command", "heave_command", "surge_filtered_m_s",
                   "distance_filtered_m"):
        assert np.all(np.isfinite(log[column]))
    valid = log["vision_valid"] == 1
    assert np.abs(log["distance_raw_m"][valid] - log["distance_m"][valid]).max() < 0.01


def test_blind_cameras_never_reach_the_thrusters_as_nan(monkeypatch):
    from rovlib.sim.camera import StereoCamera

    def black(self, eta, *args, **kwargs):
        image = np.zeros((576, 768), np.uint8)
        return image, image, None

    monkeypatch.setattr(StereoCamera, "render", black)
    log = loop.run(missions.scenario("constant-surge", 0.2), 4.0, loop_settings.LoopSettings())
    assert not log["vision_valid"].any()
    for column in ("yaw_command", "surge_command", "heave_command"):
        assert np.all(np.isfinite(log[column]))
    assert np.all(log["surge_command"] == 0)
    # blind from the start: the safe state holds the starting depth on the pressure sensor
    assert log["status"][-1].startswith("safe")
    assert np.abs(log["distance_m"] - log["distance_m"][0]).max() < 0.01


@pytest.mark.slow
def test_experiment_table_rows_carry_the_papers_numbers():
    rows = campaigns.run_table(5, seeds=1, duration=3.0)
    assert [r["condition"] for r in rows] == [r.condition for r in experiments.TABLES[5]]
    assert [r["paper_iae"] for r in rows] == [57.268, 34.1, 1283.5]
    assert all(np.isfinite(r["iae"]) and r["iae"] >= 0 for r in rows)
    with pytest.raises(RovlibError, match="table must be one of 2, 3, 4, 5"):
        campaigns.run_table(7)
    with pytest.raises(RovlibError, match="unknown method 'mono'; known: stereo-paper, stereo-descriptor"):
        campaigns.run_table(2, method="mono")


@pytest.mark.slow
def test_cli_experiment_writes_csv_and_plot(tmp_path, capsys):
    out = tmp_path / "t4.csv"
    assert main(["experiment", "--table", "4", "--duration", "1.0", "--out", str(out)]) == 0
    assert out.exists() and out.with_suffix(".png").exists()
    text = out.read_text().splitlines()
    assert text[0].startswith("flight,scenario,speed_m_s,paper_rows,column,front_end,seeds,iae_heading")
    assert len(text) == 5  # Table 4's four flights
    assert main(["experiment", "--table", "4", "--out", str(tmp_path / "x.txt")]) == 2
    assert "must end in .csv" in capsys.readouterr().err


def test_the_loops_cpu_time_leaves_out_waiting_which_its_wall_time_counts(monkeypatch):
    """Table 6 compares columns by CPU per loop because wall time also counts time the process
    spends not running (here a sleep inside vision, as when other processes share the cores)."""
    import time

    from rovlib.vision import pipeline

    process = pipeline.VisionPipeline.process

    def waiting(self, left, right):
        time.sleep(0.05)  # 50 ms of wall time and no CPU
        return process(self, left, right)

    monkeypatch.setattr(pipeline.VisionPipeline, "process", waiting)
    import cv2

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # one thread: its CPU time cannot exceed the wall time it runs in
    try:
        log = loop.run(missions.scenario("combined", 0.2), 1.0, loop_settings.LoopSettings())
    finally:
        cv2.setNumThreads(threads)
    wall, cpu = np.asarray(log["loop_ms"]), np.asarray(log["loop_cpu_ms"])
    assert np.all(wall >= 50) and np.all(np.isfinite(cpu)) and np.all(cpu >= 0)
    assert np.all(wall - cpu >= 45)  # the sleep is in the wall time, not in the CPU time


def test_the_loops_cpu_time_counts_the_cpu_its_work_burns_and_a_peers(monkeypatch):
    """Table 6's CPU per loop: a vision method that burns 30 ms of CPU (counted on this thread's
    own clock, not the process clock the loop reads) and reports 400 ms of a peer process's CPU for
    its frame and 200 ms of this process's spent on frames between loops (each larger than the
    rest of the loop's work): each loop's CPU time holds all three, and its flight record (the
    campaign's row) says so."""
    import time

    process = pipeline.VisionPipeline.process

    def burning(self, left, right):
        start = time.thread_time()
        while time.thread_time() - start < 0.030:
            pass
        estimate = process(self, left, right)
        estimate.timings_ms.update(peer_cpu=400.0, between_cpu=200.0)
        return estimate

    monkeypatch.setattr(pipeline.VisionPipeline, "process", burning)
    log = loop.run(missions.scenario("combined", 0.2), 1.0, loop_settings.LoopSettings())
    cpu = np.asarray(log["loop_cpu_ms"])
    assert np.all(cpu >= 30 + 400 + 200) and np.all(np.asarray(log["ms_peer_cpu"]) == 400.0)
    assert np.all(cpu < 30 + 400 + 200 + 200)  # and nothing counted twice
    row = campaigns._flight_row(campaigns.Flight("combined", 0.2, "stereo-fast", 0, 1.0), log, "x")
    assert row["loop_cpu_ms_median"] == pytest.approx(np.median(cpu[1:]))
    assert row["loop_cpu_ms_mean"] == pytest.approx(np.mean(cpu[1:])) and row["peer_cpu_ms_mean"] == 400.0

@pytest.mark.slow
def test_fast_gyro_in_the_loop_is_given_the_gyro_turned_into_the_camera(monkeypatch):
    # the pipeline's rate about its optical axis against the compass's heading rate (the
    # downward camera's z is the body's: mount_rotation(0)), over a heading step
    seen = []
    process = pipeline.VisionPipeline.process

    def spy(self, left, right, gyro=None):
        seen.append(None if gyro is None else np.array(gyro))
        return process(self, left, right, gyro=gyro)
    monkeypatch.setattr(pipeline.VisionPipeline, "process", spy)
    settings = loop_settings.LoopSettings(pipeline=pipeline.FAST_GYRO)
    log = loop.run(missions.scenario("constant-heading", 0.2), 12.0, settings,
                   setpoints=lambda t: missions.Setpoints(math.radians(60.0 if t >= 2 else 0.0),
                                                          0.2, 0.4))
    assert seen[0] is None and all(g is not None and np.isfinite(g).all() for g in seen[1:])
    assert log["vision_valid"][1:].mean() > 0.9
    heading = np.unwrap(np.radians(log["heading_deg"]))
    compass_rate = np.diff(heading) / np.diff(log["t"])
    gyro_z = np.array([g[2] for g in seen[1:]])[:len(compass_rate)]
    turning = np.abs(compass_rate) > 0.1
    assert turning.sum() >= 5
    assert np.corrcoef(compass_rate, gyro_z)[0, 1] > 0.9
    np.testing.assert_allclose(np.abs(gyro_z[turning]).mean(),
                               np.abs(compass_rate[turning]).mean(), rtol=0.15)
