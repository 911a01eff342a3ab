"""The out-of-sample study's flights, scoring and command line (rovlib.studies.outofsample)."""

import numpy as np
import pytest

from rovlib.studies import outofsample
from rovlib.vision import pipeline
from rovlib.core.errors import RovlibError


def test_a_flight_flies_what_its_cell_says():
    # the poses' own finite differences: speed over the ground, height, heading rate
    spec = outofsample.cell("seabed 0.25 m 0.2 m/s turning skew-10ms")
    times, lefts, late = outofsample.trajectory(spec, seed=3, frames=61)
    p = np.array([pose[1] for pose in lefts])
    speed = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1) / np.diff(times)
    assert 0.17 < np.median(speed) < 0.23
    height = outofsample.DEPTH_M - p[:, 2]
    assert np.all(np.abs(height - 0.25) < 0.02)
    heading = np.unwrap([np.arctan2(R[1, 1], R[0, 1]) for R, _ in lefts])  # camera y = -body x
    assert np.abs(np.diff(heading) / np.diff(times)).max() > np.radians(25)  # turning
    # the right camera 10 ms late: where the left one is 10 ms later
    later = outofsample.trajectory(spec, seed=3, frames=61, rate_hz=100.0)[1]
    np.testing.assert_allclose(late[0][1], later[1][1], atol=1e-9)


def test_the_score_counts_wrong_as_the_design_says():
    spec = outofsample.cell("pool 1 m 0.3 m/s")  # wrong beyond max(20, 30) = 30 mm/s
    truth = np.zeros((4, 6))
    truth[:, 1] = -0.3
    flight = outofsample.Flight(spec, np.arange(5) * 0.2, [None] * 5, truth, np.ones(5), None)

    def estimate(v, r=0.0, distance=1.0, valid=True, distance_valid=True):
        twist = np.array([0, v, 0, 0, 0, r])
        return pipeline.Estimate(twist, valid, "ok" if valid else "lost", 0, 0, 0, 0, distance,
                                 distance, distance_valid, {})
    estimates = [estimate(0), estimate(-0.325), estimate(-0.335), estimate(-0.3, r=0.03),
                 estimate(-0.3, distance=1.03, valid=False)]
    m = outofsample.metrics(estimates, flight, [1.0] * 5)
    assert m["valid"][0] == 75
    assert m["wrong_kinds"] == {"translation": 1, "yaw rate": 1, "distance": 1}
    assert m["wrong"][0] == 75 and round(m["wrong_of_valid"][0]) == 67
    assert m["wrong"][1] < 75 < m["wrong"][2]  # with its Wilson interval
    assert m["invalid_reasons"] == {"lost": 1}


def test_gyro_rates_carry_the_assumed_bias_and_noise():
    spec = outofsample.cell("pool 0.45 m 0.2 m/s")
    times, lefts, _ = outofsample.trajectory(spec, 0, 11)
    truth = np.array([outofsample.kinematics.interval_twist(*a, *b, 0.2)
                      for a, b in zip(lefts, lefts[1:])])
    flight = outofsample.Flight(spec, times, [], truth, np.ones(11), None)
    errors = np.array([outofsample.gyro_rates(flight, seed) - truth[:, 3:]
                       for seed in range(300)])
    per_flight = errors.mean(axis=1)  # the bias, drawn once a flight
    np.testing.assert_allclose(per_flight.std(), outofsample.GYRO_BIAS, rtol=0.15)
    white = (errors - per_flight[:, None, :]).std() * np.sqrt(10 / 9)
    np.testing.assert_allclose(white, outofsample.GYRO_NOISE_DENSITY / np.sqrt(0.2), rtol=0.1)
    assert pipeline.GYRO_STD_RAD_S == pytest.approx(
        np.hypot(outofsample.GYRO_BIAS, outofsample.GYRO_NOISE_DENSITY / np.sqrt(0.2)))


@pytest.mark.slow
def test_a_short_run_scores_every_method_and_bad_names_are_refused(capsys):
    # "pool 1 m 0.3 m/s": seed 8, the mosaic tests/test_photo_floor.py builds too (seed 8 % 4)
    result = outofsample.run("development", [outofsample.cell("pool 1 m 0.3 m/s")], frames=4)
    cell = result["pool 1 m 0.3 m/s"]
    assert set(cell) == {"fast", "fast-gyro", "paper"}
    assert all(m["intervals"] == 3 for m in cell.values())
    with pytest.raises(SystemExit) as stop:
        outofsample.main(["--cells", "pool 9 m 0.2 m/s", "--no-peer"])
    assert stop.value.code == 2 and "no cell 'pool 9 m 0.2 m/s'" in capsys.readouterr().err
    with pytest.raises(RovlibError, match="unknown split"):
        outofsample.render(outofsample.CELLS[0], "validation", 3)


@pytest.mark.slow
def test_rovlib_odometry_at_1_5_m_with_the_default_options(tmp_path, capsys):
    # a sequence 1.5 m over the held-out pool photographs, written as a recording folder: the
    # default front end (no depth range given) measures it; fixed 0.15-1.2 m bounds refused it
    import cv2

    from rovlib.cli import main

    spec = outofsample.FlightSpec("pool", (1.5, 1.5), 0.3)
    flight = outofsample.render(spec, "test", frames=8, seed=1008)
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
    for k, pair in enumerate(flight.images):
        for side, image in zip(("left", "right"), pair):
            assert cv2.imwrite(str(tmp_path / side / f"{k:04d}.png"), image)
    flight.calibration.save(tmp_path / "calib.yaml")
    out = tmp_path / "odometry.csv"
    assert main(["odometry", "--left", str(tmp_path / "left/*.png"), "--right",
                 str(tmp_path / "right/*.png"), "--calib", str(tmp_path / "calib.yaml"),
                 "--out", str(out)]) == 0
    rows = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding=None)
    valid = rows["valid"] == 1
    assert valid.mean() >= 6 / 7, rows["reason"]
    surge_error = np.abs(rows["v"] - flight.truth[:, 1])[valid]
    assert np.median(surge_error) < 0.01  # 3 % of the speed
    distance_error = np.abs(rows["distance_m"] - flight.distances[:-1])[rows["distance_valid"] == 1]
    assert np.median(distance_error) < 0.015  # 1 %


@pytest.mark.slow
def test_the_whole_image_shift_measures_the_rendered_twist():
    # fast-gyro's rescue (pipeline._shift_twist) on every interval of a flight 0.2 m over the
    # seabed at 0.3 m/s (130 of 288 half-resolution rows of image motion a frame), against the
    # renderer's own twist
    spec = outofsample.cell("seabed 0.2 m 0.3 m/s")
    flight = outofsample.render(spec, "development", frames=9, seed=7)
    gyro = outofsample.gyro_rates(flight, 7)
    vision = pipeline.VisionPipeline(flight.calibration, pipeline.FAST_GYRO)
    # scaled by the mean of the two frames' distances, and by the last one alone (a frame whose
    # stereo gives none: pipeline._rescue_depth)
    errors, alone, last = [], [], None
    for k, pair in enumerate(flight.images):
        before = vision._klt
        estimate = vision.process(*pair, gyro=gyro[k - 1] if k else None)
        if last is not None and before.twist is not None and estimate.distance_valid:
            depth = 0.5 * (last.distance_m + estimate.distance_m)
            twist, covariance = vision._shift_twist(before, vision._klt.small, depth)
            errors.append(vision.R1.T @ twist[:3] - flight.truth[k - 1, :3])
            assert np.all(np.diag(covariance) > 0)
            twist, _ = vision._shift_twist(before, vision._klt.small, last.distance_m)
            alone.append(vision.R1.T @ twist[:3] - flight.truth[k - 1, :3])
        last = estimate if estimate.distance_valid else None
    for found in (errors, alone):
        found = np.abs(found) * 1e3  # mm/s
        assert len(found) >= 5
        assert np.median(found[:, 1]) < 4 and found[:, 1].max() < 10  # surge, of 300 mm/s
        assert np.linalg.norm(found, axis=1).max() < 20  # w: the last twist's
