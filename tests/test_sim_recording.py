"""Scenarios, the reference autopilot and the recorded sequence: truth.csv against the images."""

import math

import cv2
import numpy as np
import pytest

from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.calibration.geometry import mount_rotation
from rovlib.calibration import formats as calibration_io
from rovlib.control import missions
from rovlib.sim import conditions, recording
from rovlib.sim.sensors import InertialUnit
from rovlib.core.kinematics import rotation_matrix


def test_scenarios_span_the_papers_ranges():
    for name in missions.NAMES:
        s = missions.scenario(name, 0.1)
        series = missions.setpoint_series(s, np.arange(0, s.duration_s, 1.0))
        heading, surge, distance = np.degrees(series[:, 0]), series[:, 1], series[:, 2]
        assert distance.min() >= 0.2 - 1e-12 and distance.max() <= 0.6 + 1e-12
        assert surge.min() >= 0 and surge.max() <= 0.1 + 1e-12
        if name in ("variable-heading", "combined"):
            assert heading.min() == 0 and heading.max() == 360  # "changed from 0 to 360 degrees"
        if name == "variable-distance":
            assert distance.min() == pytest.approx(0.2) and distance.max() == pytest.approx(0.6)
        if name.startswith("constant"):
            assert np.ptp(series, axis=0).max() == 0
    assert missions.scenario("combined").table == 5


def test_setpoints_hold_after_the_end_and_bad_names_are_listed():
    s = missions.scenario("variable-heading")
    assert s.setpoints(1e6) == s.setpoints(s.duration_s)
    with pytest.raises(RovlibError, match="known: variable-heading, constant-heading"):
        missions.scenario("zigzag")
    with pytest.raises(RovlibError, match="speed must be positive"):
        missions.scenario("combined", speed=0)
    with pytest.raises(RovlibError, match="envelope"):
        missions.scenario("combined", speed=3)


@pytest.mark.slow
def test_autopilot_settles_each_step_of_a_distance_and_a_heading_scenario():
    for name, index, tolerance in (("variable-distance", 2, 0.01), ("variable-heading", 0, 2.0)):
        s = missions.scenario(name, 0.2)
        frames = list(recording.fly(s, duration=3 * missions.STEP_S, render=False))
        for step in range(3):
            end = next(f for f in frames if f.t >= (step + 1) * missions.STEP_S - 0.5)
            if name == "variable-distance":
                error = end.distance_m - end.setpoints.distance_m
            else:
                error = math.degrees((end.setpoints.heading_rad - end.eta[5] + math.pi)
                                     % (2 * math.pi) - math.pi)
            assert abs(error) < tolerance, (name, step, error)
            assert abs(end.nu[0] - 0.2) < 0.01  # surge held meanwhile


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "run"
    recording.simulate(missions.scenario("variable-heading", 0.2), out, duration=2.0,
                       progress=False)
    return out


def test_recording_has_the_documented_layout(recorded):
    left = sorted((recorded / "left").glob("*.png"))
    right = sorted((recorded / "right").glob("*.png"))
    assert [p.name for p in left] == [f"{k:04d}.png" for k in range(11)] == [p.name for p in right]
    truth = recording.read_truth(recorded / "truth.csv")
    assert list(truth)[:8] == ["t", "u", "v", "w", "p", "q", "r", "distance_m"]
    assert len(truth["t"]) == 10 and np.allclose(np.diff(truth["t"]), 0.2)
    calibration = calibration_io.load(recorded / "calib.yaml")
    assert calibration.image_size == (768, 576)
    assert cv2.imread(str(left[0]), cv2.IMREAD_UNCHANGED).shape == (576, 768)


def test_imu_csv_integrates_to_the_recorded_heading_and_speed(recorded):
    """The 100 Hz gyro and accelerometer of imu.csv against truth.csv's own state: the yaw rate
    integrated over the recording gives the heading change (the gyro's turn-on bias, ~0.1°/s at
    most, and its noise allow ±0.1° over 2 s), the forward specific force (flat, level flight:
    u̇ − r v) integrated gives the surge change, and gravity reads about −g on body z."""
    imu = recording.read_imu(recorded / "imu.csv")
    truth = recording.read_truth(recorded / "truth.csv")
    t, gyro, accel = imu[:, 0], imu[:, 1:4], imu[:, 4:7]
    assert np.allclose(np.diff(t), 0.01, atol=1e-9) and 0 < t[0] <= 0.01 + 1e-9
    assert t[-1] <= truth["t"][-1] + 0.2 + 1e-9
    span = (t > truth["t"][0]) & (t <= truth["t"][-1])
    turned = np.degrees(np.sum(gyro[span, 2]) * 0.01)
    heading = np.unwrap(np.radians(truth["heading_deg"]))
    assert abs(turned - np.degrees(heading[-1] - heading[0])) < 0.2, turned
    assert abs(np.median(accel[:, 2]) + 9.81) < 0.05
    sped = np.sum(accel[span, 0]) * 0.01
    assert abs(sped - (truth["surge_m_s"][-1] - truth["surge_m_s"][0])) < 0.03, sped


@pytest.mark.slow
def test_the_inertial_stream_follows_a_heading_step():
    """Over the first heading step of variable-heading (no rendering), the integrated gyro gives
    the heading the vehicle turned through, once the unit's own turn-on bias (its true value,
    kept for tests) is taken out: measured 1.9° apart before, 0.02° after."""
    unit = InertialUnit(seed=3)
    frames, samples = [], []
    for frame in recording.fly(missions.scenario("variable-heading", 0.2), 40.0, render=False,
                               inertial=unit):
        frames.append(frame)
        samples += unit.drain()
    t = np.array([x.time for x in samples])
    r = np.array([x.angular_rate[2] for x in samples])
    heading = np.unwrap([f.eta[5] for f in frames])
    assert np.degrees(abs(heading[-1] - heading[0])) > 30  # a real turn
    kept = t <= frames[-1].t + 1e-9
    turned = np.sum(r[kept]) * 0.01 - unit.gyro_bias[2] * 0.01 * kept.sum()
    assert abs(np.degrees(turned - (heading[-1] - heading[0]))) < 0.3


def test_truth_twist_predicts_the_image_motion_between_recorded_frames(recorded):
    """Track the floor from frame k to k+1 in the written PNGs and compare with the motion that
    truth.csv's twist and distance predict for a plane (independent of the renderer's code)."""
    calibration = calibration_io.load(recorded / "calib.yaml")
    K, D = calibration.K1, calibration.D1
    truth = recording.read_truth(recorded / "truth.csv")
    checked = 0
    for k in (3, 7):  # accelerating forward and pitching
        first = cv2.imread(str(recorded / "left" / f"{k:04d}.png"), cv2.IMREAD_GRAYSCALE)
        second = cv2.imread(str(recorded / "left" / f"{k + 1:04d}.png"), cv2.IMREAD_GRAYSCALE)
        corners = cv2.goodFeaturesToTrack(first, 300, 0.01, 15)
        # ~100 px per frame at 0.2 m/s and 0.4 m: start LK from the global shift (phase
        # correlation of the whole frames), which knows nothing of the truth
        shift, _ = cv2.phaseCorrelate(first.astype(np.float32), second.astype(np.float32))
        guess = (corners + np.float32(shift)).astype(np.float32)
        tracked, status, _ = cv2.calcOpticalFlowPyrLK(
            first, second, corners, guess, winSize=(31, 31), maxLevel=3,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        ok = status.ravel() == 1
        start, end = corners[ok].reshape(-1, 2), tracked[ok].reshape(-1, 2)
        # the floor plane in camera k: normal n_c (world down), at distance h along it
        R_wc = rotation_matrix(*np.radians([truth["roll_deg"][k], truth["pitch_deg"][k],
                                            truth["heading_deg"][k]])) @ mount_rotation(0.0)
        n_c = R_wc.T @ np.array([0.0, 0.0, 1.0])
        h = truth["distance_m"][k] * n_c[2]
        rays = cv2.undistortPoints(start.reshape(-1, 1, 2), K, D).reshape(-1, 2)
        rays = np.hstack([rays, np.ones((len(rays), 1))])
        points = rays * (h / (rays @ n_c))[:, None]
        v = np.array([truth[c][k] for c in "uvw"])
        omega = np.array([truth[c][k] for c in "pqr"])
        R_rel, displacement = held(np.concatenate([v, omega]), 0.2)
        moved = (points - displacement) @ R_rel  # P_{k+1} = R_relᵀ (P_k - d), row-vector form
        predicted = cv2.projectPoints(moved, np.zeros(3), np.zeros(3), K, D)[0].reshape(-1, 2)
        motion = np.linalg.norm(end - start, axis=1)
        error = np.linalg.norm(predicted - end, axis=1)
        assert np.median(motion) > 50
        print(f"frame {k}: median motion {np.median(motion):.1f} px, error {np.median(error):.3f} px")
        assert np.median(error) < 0.25, (k, np.median(error))
        checked += len(error)
    assert checked > 200


def test_an_interrupted_recording_leaves_nothing_behind(tmp_path, monkeypatch):
    calls = {"n": 0}
    original = recording.StereoCamera.render

    def failing(self, eta, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 3:
            raise KeyboardInterrupt
        return original(self, eta, *args, **kwargs)

    monkeypatch.setattr(recording.StereoCamera, "render", failing)
    with pytest.raises(KeyboardInterrupt):
        recording.simulate(missions.scenario("combined"), tmp_path / "run", duration=2.0,
                           progress=False)
    assert list(tmp_path.iterdir()) == []


def test_cli_lists_scenarios_and_refuses_bad_input(tmp_path, capsys):
    assert main(["simulate", "--list"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    # the paper's scenarios, the envelope's and rovlib's own, then the conditions
    # (rovlib.sim.conditions)
    names = list(missions.NAMES + missions.ENVELOPE_NAMES + tuple(missions.OWN))
    assert listed[:len(names)] == names and listed[len(names)] == "conditions"
    assert listed[len(names) + 1:] == list(conditions.NAMES)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    for args, message in ((["--scenario", "zigzag", "--out", str(tmp_path / "a")], "known:"),
                          (["--scenario", "combined", "--out", str(tmp_path / "full")],
                           "already exists"),
                          (["--scenario", "combined", "--out", str(tmp_path / "b"),
                            "--duration", "0"], "duration must be positive"),
                          (["--scenario", "combined"], "--out is required")):
        assert main(["simulate", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("rovlib: error: ") and message in err and "\n" not in err
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full"]


@pytest.mark.slow
def test_interval_twist_held_constant_carries_camera_k_to_camera_k_plus_1():
    """The truth twist, integrated numerically as a constant body twist over Δt, must land on the
    next frame's pose; the 0 -> 90 deg heading step turns at up to 52 deg/s, where the mean
    velocity in camera k's axes (R_kᵀ Δp / Δt) would miss by ~6 mm per frame."""
    frames = list(recording.fly(missions.scenario("combined", 0.2), 31.0, render=False))
    turning = [(a, b) for a, b in zip(frames, frames[1:]) if a.t >= 30.0]
    assert max(abs(recording.interval_twist(a, b)[5]) for a, b in turning) > 0.8  # rad/s
    for a, b in turning:
        R_rel, displacement = held(recording.interval_twist(a, b), b.t - a.t)
        assert np.abs(a.left_position + a.left_rotation @ displacement
                      - b.left_position).max() < 1e-6  # m
        assert np.abs(a.left_rotation @ R_rel - b.left_rotation).max() < 1e-9


def held(twist, dt, steps=2000):
    """(R_rel, displacement) of a camera holding ``twist`` (its own axes) for ``dt``, by
    numerical integration (midpoint rule: each step moves along the half-turned axes)."""
    h = dt / steps
    half_turn = cv2.Rodrigues(np.asarray(twist[3:], float) * h / 2)[0]
    R, p = np.eye(3), np.zeros(3)
    for _ in range(steps):
        p = p + R @ half_turn @ np.asarray(twist[:3], float) * h
        R = R @ half_turn @ half_turn
    return R, p
