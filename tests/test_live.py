"""The live loop: run log as it goes, kill safety, faults, safe state, setpoint changes, deadline
monitor, the ``live`` and ``bench`` commands, and the same loop on a recording."""

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from rovlib.control import mixing as control
from rovlib.live import loop, loop_settings, piloting, scoring, sources
from rovlib.recordings import runlog
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.control import missions
from rovlib.control.vehicles import DryRunVehicle, Readings
from rovlib.sim import recording
from rovlib.studies import cache

COMMANDS = ("yaw_command", "surge_command", "heave_command")


def test_run_log_is_written_as_the_loop_runs_and_matches_the_log(tmp_path):
    path = tmp_path / "run.csv"
    log = loop.run(missions.scenario("constant-surge", 0.2), 3.0, log_path=path)
    record = runlog.read_log(path)
    assert not record.truncated and len(record) == len(log) == 16
    assert record.metadata["scenario"] == "constant-surge"
    for column in ("t", "surge_filtered_m_s", "distance_raw_m", "heave_command", "ms_detect"):
        assert np.allclose(record[column], log[column], equal_nan=True)
    assert scoring.iae(record, "distance") == pytest.approx(scoring.iae(log, "distance"))
    with pytest.raises(RovlibError, match="exists"):
        loop.run(missions.scenario("constant-surge", 0.2), 1.0, log_path=path)
    assert len(runlog.read_log(path)) == 16  # the refused run touched nothing


@pytest.mark.slow
def test_killing_a_run_keeps_every_completed_loop(tmp_path):
    path = tmp_path / "killed.csv"
    process = subprocess.Popen([sys.executable, "-m", "rovlib", "live", "--scenario",
                                "constant-surge", "--duration", "60", "--log", str(path)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               env={**os.environ, "TQDM_DISABLE": "1"})
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if path.exists() and path.read_text().count("\n") >= 12:  # magic, header, 10 rows
                break
            time.sleep(0.2)
        process.send_signal(signal.SIGKILL)
        process.wait(30)
    finally:
        if process.poll() is None:
            process.kill()
    record = runlog.read_log(path)
    assert len(record) >= 10
    t = record["t"]
    assert np.allclose(np.diff(t), 0.2)  # no row lost or garbled in between
    assert np.all(np.isfinite(np.column_stack([record[c] for c in COMMANDS])))


@pytest.mark.slow
def test_injected_faults_are_counted_and_never_reach_a_thruster():
    log = loop.run(missions.scenario("constant-surge", 0.2), 12.0,
                   frame_faults={"drop": 0.1, "black": 0.1, "stuck": 0.1},
                   sensor_faults={"compass": [2.0, 2.2, 5.0], "depth": [3.0]})
    s = log.summary
    assert s["frames_injected_drop"] > 0 and s["frames_injected_black"] > 0
    assert s["frames_injected_stuck"] > 0
    assert s["nan_sensor_readings"] == 4
    assert s["non_finite_commands"] == 0
    assert np.all(np.isfinite(np.column_stack([log[c] for c in COMMANDS])))
    assert np.isnan(log["compass_deg"][[10, 11, 25]]).all()
    # most loops still have valid vision, and surge is held near its setpoint despite the faults
    assert 0.5 < s["vision_valid_fraction"] < 0.95
    late = log["t"] > 8
    assert np.abs(log["surge_m_s"][late] - 0.2).max() < 0.05


@pytest.mark.slow
def test_lost_vision_holds_then_goes_safe_holding_depth_and_recovers():
    black = set(range(20, 45))  # frames 4.0-8.8 s black
    settings = loop_settings.LoopSettings(vision_timeout_s=1.0)
    log = loop.run(missions.scenario("constant-surge", 0.2), 14.0, settings,
                   frame_faults={"black": black})
    t, safe, status = log["t"], log["safe"] == 1, log["status"]
    lost = (t >= 4.0) & (t < 9.0)
    assert not log["vision_valid"][lost].any()
    holding = lost & ~safe
    assert holding.sum() >= 4 and all(s.startswith("holding") for s in status[holding])
    assert safe.sum() >= 15 and all(s.startswith("safe") for s in status[safe])
    assert np.all(log["surge_command"][safe] == 0)
    depth = log["depth_sensor_m"]
    held = depth[np.flatnonzero(lost)[0] - 1]
    assert np.abs(depth[safe] - held).max() < 0.05  # depth held on the pressure sensor
    assert not safe[t > 10.5].any() and log["vision_valid"][t > 10.5].all()  # recovered


@pytest.mark.slow
def test_a_setpoint_change_mid_run_is_followed():
    s = missions.scenario("constant-surge", 0.2)
    changed = missions.with_changes(s, ["6:surge=0.1", "6:distance=0.3"])
    log = loop.run(s, 20.0, loop_settings.LoopSettings(measurement="truth"), setpoints=changed)
    t = log["t"]
    assert np.all(log["surge_setpoint_m_s"][t < 6] == 0.2)
    assert np.all(log["surge_setpoint_m_s"][t >= 6] == 0.1)
    late = t > 16
    assert np.abs(log["surge_m_s"][late] - 0.1).max() < 0.03
    assert np.abs(log["distance_m"][late] - 0.3).max() < 0.02
    for bad in (["6:roll=1"], ["x:surge=0.1"], ["6:surge=nan"]):
        with pytest.raises(RovlibError, match="setpoint change"):
            missions.with_changes(s, bad)


class _SlowVision:
    def __init__(self, inner, seconds):
        self.inner, self.seconds = inner, seconds

    def process(self, left, right):
        time.sleep(self.seconds)
        return self.inner.process(left, right)

    def __setattr__(self, name, value):  # the loop sets the frame interval on the vision
        if name == "dt":
            self.inner.dt = value
        object.__setattr__(self, name, value)


@pytest.mark.slow
def test_deadline_monitor_counts_overruns_and_realtime_skips_late_ticks(monkeypatch):
    original = piloting.vision_method
    monkeypatch.setattr(piloting, "vision_method",
                        lambda *args, **kwargs: _SlowVision(original(*args, **kwargs), 0.45))
    log = loop.run(missions.scenario("constant-surge", 0.2), 1.0)
    assert log.summary["overruns"] == len(log) == 6
    assert log["overrun"].all()
    log = loop.run(missions.scenario("constant-surge", 0.2), 2.0, realtime=True)
    # each loop takes > 2 periods: the next tick is gone by then and is skipped, never queued
    assert log.summary["missed_ticks"] >= 4 and len(log) <= 6
    assert log.summary["missed_ticks"] + len(log) == 11  # every tick of 2 s at 0.2 s, once


@pytest.mark.slow
def test_the_same_loop_runs_on_a_recording(tmp_path):
    folder = recording.simulate(missions.scenario("survey", 0.15), tmp_path / "rec", 3.0)
    source = sources.RecordingSource(folder / "left", folder / "right")
    from rovlib.calibration import formats as calibration_io

    calibration = calibration_io.load(folder / "calib.yaml")
    vehicle = DryRunVehicle()
    s = missions.scenario("survey", 0.15)
    log = loop.fly(source, vehicle, s.setpoints, 3.0, loop_settings.LoopSettings(), calibration)
    truth = recording.read_truth(folder / "truth.csv")
    valid = log["vision_valid"][1:-1] == 1
    assert valid.mean() > 0.8
    error = np.abs(log["distance_raw_m"][1:-1] - truth["distance_m"][1:])[valid]
    assert np.median(error) < 0.005
    assert len(vehicle.sent) == len(log) and np.all(np.isfinite(vehicle.sent))


def test_a_camera_that_stops_delivering_ends_in_the_safe_state(tmp_path):
    folder = recording.simulate(missions.scenario("constant-surge", 0.2), tmp_path / "rec", 2.0)
    from rovlib.calibration import formats as calibration_io

    source = sources.RecordingSource(folder / "left", folder / "right")  # 11 frames, then none
    log = loop.fly(source, DryRunVehicle(), missions.scenario("constant-surge").setpoints,
                   6.0, loop_settings.LoopSettings(vision_timeout_s=1.0),
                   calibration_io.load(folder / "calib.yaml"))
    t, status = log["t"], log["status"]
    assert log["vision_valid"][1:11].all() and not log["vision_valid"][11:].any()
    assert all("source finished: end of recording" in s for s in status[11:])
    assert log["safe"][t > 3.3].all() and np.all(log["surge_command"][t > 3.3] == 0)


@pytest.mark.slow
def test_live_command_summary_and_errors(tmp_path, capsys):
    path = tmp_path / "live.csv"
    figure = tmp_path / "live.png"
    assert main(["live", "--scenario", "constant-distance", "--duration", "2", "--log",
                 str(path), "--plot", str(figure), "--black", "0.3", "--nan-sensor",
                 "compass@1"]) == 0
    out = capsys.readouterr().out
    assert "IAE heading" in out and "overruns" in out and "injected_black" in out
    assert "NaN sensor readings 1" in out and "non-finite commands 0" in out
    assert len(runlog.read_log(path)) == 11 and figure.stat().st_size > 10_000
    assert main(["live", "--scenario", "constant-distance", "--duration", "2", "--log",
                 str(path)]) == 2
    assert "exists already" in capsys.readouterr().err
    assert main(["live", "--scenario", "nowhere", "--log", str(tmp_path / "b.csv")]) == 2
    assert main(["live", "--scenario", "survey", "--log", str(tmp_path / "c.csv"),
                 "--nan-sensor", "sonar@3"]) == 2
    assert "unknown sensor 'sonar'" in capsys.readouterr().err
    assert not (tmp_path / "c.csv").exists()


def test_live_command_dry_run_on_a_recording(tmp_path, capsys):
    folder = recording.simulate(missions.scenario("survey", 0.15), tmp_path / "rec", 2.0)
    path = tmp_path / "dry.csv"
    assert main(["live", "--scenario", "survey", "--duration", "2", "--log", str(path),
                 "--recording", str(folder / "left"), str(folder / "right"), "--calib",
                 str(folder / "calib.yaml")]) == 0
    record = runlog.read_log(path)
    assert record.metadata["dry_run"] and len(record) == 11
    assert record["vision_valid"][1:].all()
    assert main(["live", "--scenario", "survey", "--log", str(tmp_path / "e.csv"),
                 "--recording", str(folder / "left"), str(folder / "right")]) == 2
    assert "need the rig's --calib" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_json_schema_and_accuracy_against_truth(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--frames", "8", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert "whole loop" in capsys.readouterr().out
    for name in ("paper", "fast"):
        r = result[name]
        assert set(r["loop_ms"]) >= {"median", "p95", "p99", "max"}
        assert {"detect", "filters", "control"} <= set(r["stages"])
        for stage in r["stages"].values():
            assert set(stage) >= {"median", "p95", "p99", "max"}
        # errors against the simulator's truth, ~2.5 x the achieved medians (paper 2.7 mm/s and
        # 6.5 um, fast 0.28 mm/s and 7.7 um): the surge accelerates 0.03 -> 0.2 m/s and the
        # distance drifts by 3 mm over these frames, so a held value would be far outside
        surge_limit = {"paper": 0.007, "fast": 0.001}[name]
        assert r["surge_error_m_s"]["median"] < surge_limit, r["surge_error_m_s"]
        assert r["distance_error_m"]["median"] < 2e-5, r["distance_error_m"]
    assert result["ratio_median"] > 0
    assert result["code"] == cache.code_version()  # the stamp make check-results reads
    assert main(["bench", "--frames", "2"]) == 2


def test_the_bottom_stops_the_vehicle_and_the_touch_is_counted():
    settings = loop_settings.LoopSettings()
    camera = recording.build_camera(settings.rig, 0)
    eta = recording.start_pose(camera, missions.scenario("constant-distance"))
    eta[2] += 0.4 - 0.07  # cameras 7 cm above the bottom
    vehicle = loop.SimulatedVehicle(settings, camera, eta)
    down = control.normalised_mix(vehicle.layout, 0.0, 0.0, 1.0)  # full thrust downwards
    for _ in range(10):
        vehicle.apply(down, 0.2)
    gaps = [camera.seabed.depth_at(p[0], p[1]) - p[2] for _, p in camera.poses(vehicle.pose())]
    assert min(gaps) >= loop.BOTTOM_CLEARANCE_M - 1e-9
    assert vehicle.bottom_contacts >= 5 and vehicle.vehicle.nu[2] <= 1e-9


@pytest.mark.slow
def test_surge_integral_action_removes_the_pds_drag_offset():
    s = missions.scenario("constant-surge", 0.2)

    def offset(ki):
        log = loop.run(s, 40.0, loop_settings.LoopSettings(measurement="truth", surge_integral=ki))
        return np.mean(log["surge_m_s"][log["t"] >= 15] - 0.2)

    assert offset(0.0) < -0.01  # the paper's PD pushes against the drag with a steady error
    assert abs(offset(1.0)) < 0.003
    with pytest.raises(RovlibError, match="surge integral gain"):
        loop_settings.LoopSettings(surge_integral=-1.0).check()


class ArmedVehicle:
    """A vehicle with a compass and a pressure sensor and no thrusters worth the name: its
    compass reads NaN until it is started (armed), then ``heading_deg`` (a link whose first
    ATTITUDE comes after arming); its depth is ``depth_m``. Each reading carries one sample,
    numbered, so that none can go missing unseen."""

    layout = DryRunVehicle().layout

    def __init__(self, heading_deg: float, depth_m: float, headings: str | None = None):
        self.heading_deg, self.depth_m = heading_deg, depth_m
        self.started, self.t, self.sample = False, 0.0, 0
        if headings is not None:
            self.headings = headings

    def start(self):
        self.started = True

    def readings(self):
        self.sample += 1
        heading = math.radians(self.heading_deg) if self.started and self.sample > 2 else math.nan
        return Readings(self.t, heading_rad=heading, depth_m=self.depth_m,
                             samples=(("sample", self.sample),))

    def apply(self, commands, period_s):
        self.t += period_s

    def stop(self):
        pass


class Samples:
    """A stand-in vision method that only records the samples it is given (``observe``)."""

    def __init__(self):
        self.seen = []

    def observe(self, sample):
        self.seen.append(sample[1])

    def process(self, left, right):
        raise AssertionError("no frame is given")


def test_headings_are_relative_to_the_first_compass_reading_after_arming(monkeypatch):
    method = Samples()
    monkeypatch.setattr(piloting, "vision_method", lambda *args, **kwargs: method)
    mission = missions.with_changes(missions.scenario("constant-surge"), ["0.4:heading_deg=300"])
    vehicle = ArmedVehicle(heading_deg=200.0, depth_m=3.0)
    log = loop.fly(None, vehicle, mission, 1.0, loop_settings.LoopSettings(), object())
    # the compass read NaN twice after arming, then 200 deg: 200 + 0, then 200 + 300 - 360
    expected = np.where(log["t"] < 0.4 - 1e-9, 200.0, 140.0)
    np.testing.assert_allclose(log["heading_setpoint_deg"], expected, atol=1e-9)
    assert log.summary["heading_reference"] == "arming"
    assert log.summary["heading_at_arming_deg"] == pytest.approx(200.0)
    assert "the mission's + 200.0°, the heading at arming" in scoring.describe_summary(log.summary)
    # the samples read while waiting for the heading reach the method, each once, in order
    assert method.seen == list(range(1, vehicle.sample + 1))
    # the simulator's vehicle (or any that says so) keeps the mission's absolute headings
    absolute = loop.fly(None, ArmedVehicle(200.0, 3.0, headings="absolute"), mission, 1.0,
                        loop_settings.LoopSettings(), object())
    np.testing.assert_allclose(absolute["heading_setpoint_deg"],
                               np.where(log["t"] < 0.4 - 1e-9, 0.0, 300.0), atol=1e-9)
    assert "heading_reference" not in absolute.summary
    with pytest.raises(RovlibError, match="unknown heading reference"):
        loop.fly(None, vehicle, mission, 1.0, loop_settings.LoopSettings(), object(), headings="north")


def test_with_no_vision_the_safe_state_holds_the_depth_of_the_start(monkeypatch):
    # the depth hold is relative to the vehicle's own pressure reading at the start, whatever
    # the surface pressure or the mission: 3.0 m here, held when the vehicle sinks to 3.2 m
    monkeypatch.setattr(piloting, "vision_method", lambda *args, **kwargs: Samples())
    vehicle = ArmedVehicle(heading_deg=10.0, depth_m=3.0)
    original = vehicle.readings

    def sinking():
        readings = original()
        return dataclasses.replace(readings, depth_m=3.0 if readings.t < 1.0 else 3.2)

    vehicle.readings = sinking
    log = loop.fly(None, vehicle, missions.scenario("constant-distance").setpoints, 4.0,
                   loop_settings.LoopSettings(vision_timeout_s=0.5), object())
    t, safe = log["t"], log["safe"] == 1
    assert safe[t > 0.6].all()
    assert np.all(log["heave_command"][safe & (t < 1.0 - 1e-9)] == pytest.approx(0.0, abs=1e-9))
    assert np.all(log["heave_command"][safe & (t > 1.0)] < 0)  # too deep: rise back to 3.0 m


class ConvergingMethod:
    """A stand-in monocular method whose features track in every frame but whose velocity is
    valid only from ``valid_from_s`` on; before, it says it is ``converging`` (its scale is
    short: ``rovlib.methods.imu_mono``) when ``converging`` is set, else it is simply lost."""

    def __init__(self, valid_from_s: float, converging: bool = True):
        self.valid_from_s, self.says_converging = valid_from_s, converging
        self.converging, self.dt, self.t = False, 0.2, 0.0

    def process(self, left, right):
        from rovlib.vision.pipeline import Estimate

        valid = self.t >= self.valid_from_s - 1e-9
        self.converging = self.says_converging and not valid
        self.t += 0.2
        twist = np.array([0.0, -0.2, 0.0, 0.0, 0.0, 0.0]) if valid else np.zeros(6)
        return Estimate(twist, valid, "ok" if valid else "scale converging", 100, 0, 100, 100,
                        0.4, 0.4, valid, {})


class Frames:
    """A source of synchronised frames stamped with the vehicle's clock."""

    finished, status = False, ""

    def __init__(self, vehicle):
        self.vehicle = vehicle

    def read(self):
        image = np.zeros((4, 4), np.uint8)
        return _Frame(image, image, self.vehicle.t)


@dataclasses.dataclass
class _Frame:
    left: np.ndarray
    right: np.ndarray
    t: float
    synchronised: bool = True


def _fly_converging(monkeypatch, method, seconds, excitation=None):
    monkeypatch.setattr(piloting, "vision_method", lambda *args, **kwargs: method)
    if excitation is not None:
        monkeypatch.setattr(piloting, "EXCITATION", excitation)
    vehicle = ArmedVehicle(heading_deg=0.0, depth_m=3.0)
    return loop.fly(Frames(vehicle), vehicle, missions.scenario("constant-surge").setpoints,
                    seconds, loop_settings.LoopSettings(vision_timeout_s=1.0), object())


def test_a_converging_method_is_flown_on_swinging_surge_not_stopped(monkeypatch):
    # the safe state would stop the vehicle, and a scale seen only while the camera accelerates
    # would never converge; instead the loop swings the surge command (Excitation)
    log = _fly_converging(monkeypatch, ConvergingMethod(valid_from_s=8.0), 10.0)
    t, safe, status = log["t"], log["safe"] == 1, log["status"]
    converging = t < 8.0 - 1e-9
    assert not safe.any()
    assert all(s.startswith("exciting the scale") for s in status[converging])
    command = log["surge_command"][converging]
    swing = piloting.EXCITATION.swing_command
    # the cruise command before any valid velocity is 0: the swing alone, both ways; its 2 s
    # period sampled every 0.2 s peaks at sin(0.4 pi) of the swing
    peak = swing * math.sin(0.4 * math.pi)
    assert command.max() == pytest.approx(peak) and command.min() == pytest.approx(-peak)
    assert np.all(np.isfinite(log["surge_command"]))
    assert all(s == "ok" or s.startswith("holding") for s in status[~converging])
    # a method that is merely lost (no ``converging``) still goes safe after the timeout
    lost = _fly_converging(monkeypatch, ConvergingMethod(8.0, converging=False), 4.0)
    late = lost["t"] > 1.0 + 1e-9
    assert (lost["safe"][late] == 1).all() and np.all(lost["surge_command"][late] == 0)


def test_an_excitation_that_does_not_converge_ends_in_the_safe_state(monkeypatch):
    short = piloting.Excitation(max_s=2.0)
    log = _fly_converging(monkeypatch, ConvergingMethod(valid_from_s=math.inf), 5.0, short)
    t, safe = log["t"], log["safe"] == 1
    assert not safe[t <= 2.0 + 1e-9].any()
    assert safe[t > 2.0 + 1e-9].all() and np.all(log["surge_command"][t > 2.0 + 1e-9] == 0)
