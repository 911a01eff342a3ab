"""The stereo visual odometry baseline against the simulator's ground truth, and in the loop."""

import numpy as np
import pytest

from rovlib import experiments, loop
from rovlib.baselines.stereo_vo import StereoOdometry
from rovlib.calibration import StereoCalibration, pair_files
from rovlib.images import read_gray
from rovlib.sim import recording, scenarios
from rovlib.sim.camera import simulated_calibration


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    out = tmp_path_factory.mktemp("vo") / "run"
    recording.simulate(scenarios.scenario("survey", 0.15), out, duration=6.0, progress=False)
    return out


def test_keyframe_vo_measures_the_camera_velocity(survey):
    calibration = StereoCalibration.load(survey / "calib.yaml")
    pairs = pair_files(str(survey / "left/*.png"), str(survey / "right/*.png"))
    truth = recording.read_truth(survey / "truth.csv")
    vo = StereoOdometry(calibration, rekey_inliers=400)  # re-keys often on this short run
    estimates = [vo.process(read_gray(l), read_gray(r)) for l, r in pairs]
    assert not estimates[0].valid and all(e.valid for e in estimates[1:])
    twist = np.array([e.twist for e in estimates[1:]])
    for i, column in enumerate("uvw"):
        error = np.abs(twist[:, i] - truth[column])
        assert np.median(error) < 0.015, (column, np.median(error))  # m/s
    assert np.all(np.isfinite(twist))


def test_blank_frames_restart_the_keyframe_without_nan():
    calibration = simulated_calibration(image_size=(160, 120), focal_px=180.0)
    vo = StereoOdometry(calibration)
    rng = np.random.default_rng(0)
    for _ in range(50):
        image = rng.integers(0, 256, (120, 160), dtype=np.uint8) if rng.random() < 0.5 else \
            np.zeros((120, 160), np.uint8)
        estimate = vo.process(image, image)
        assert np.all(np.isfinite(estimate.twist))
        assert estimate.valid or np.all(estimate.twist == 0)


def test_experiments_accept_the_stereo_vo_method_with_its_paper_column():
    rows = experiments.run_table(4, duration=2.0, method="stereo-vo")
    assert [r["method"] for r in rows] == ["stereo-vo"] * 4
    assert [r["paper_iae"] for r in rows] == [191.6, 199.7, 90.2, 90.3]  # the SLAM stereo column
    with pytest.raises(Exception, match="unknown method"):
        loop.run(scenarios.scenario("combined"), 1.0, loop.LoopSettings(method="mono"))
