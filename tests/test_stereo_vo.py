"""The stereo visual odometry baseline against the simulator's ground truth, and in the loop."""

import numpy as np
import pytest

from rovlib.calibration import formats as calibration_io
from rovlib.live import loop, loop_settings
from rovlib.studies import campaigns
from rovlib.methods.stereo_vo import StereoOdometry
from rovlib.calibration.rectification import pair_files
from rovlib.core.images import read_gray
from rovlib.control import missions
from rovlib.sim import recording
from rovlib.sim.camera import simulated_calibration


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    out = tmp_path_factory.mktemp("vo") / "run"
    recording.simulate(missions.scenario("survey", 0.15), out, duration=6.0, progress=False)
    return out


@pytest.mark.slow
def test_keyframe_vo_measures_the_camera_velocity(survey):
    calibration = calibration_io.load(survey / "calib.yaml")
    pairs = pair_files(str(survey / "left/*.png"), str(survey / "right/*.png"))
    truth = recording.read_truth(survey / "truth.csv")
    vo = StereoOdometry(calibration, rekey_inliers=400)  # re-keys often on this short run
    estimates = [vo.process(read_gray(left), read_gray(right)) for left, right in pairs]
    assert not estimates[0].valid and all(e.valid for e in estimates[1:])
    twist = np.array([e.twist for e in estimates[1:]])
    assert np.all(np.isfinite(twist))
    # mm/s, (median, p90): ~2.5 x the achieved 4.7/11, 7.3/24 and 0.9/2.2 (surge is -v, 0-0.2 m/s)
    for i, column, (median, p90) in ((0, "u", (12, 28)), (1, "v", (18, 60)), (2, "w", (2.2, 5.5))):
        error = np.abs(twist[:, i] - truth[column]) * 1e3
        print(f"{column}: median {np.median(error):.2f}, p90 {np.percentile(error, 90):.2f} mm/s")
        assert np.median(error) <= median and np.percentile(error, 90) <= p90, column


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


@pytest.mark.slow
def test_experiments_accept_the_stereo_vo_method():
    rows = campaigns.run_table(4, duration=2.0, method="stereo-vo")
    assert [r["method"] for r in rows] == ["stereo-vo"] * 4
    assert all(np.isfinite(r["iae"]) and r["loop_ms_mean"] > 0 for r in rows)
    with pytest.raises(Exception, match="unknown method"):
        loop.run(missions.scenario("combined"), 1.0, loop_settings.LoopSettings(method="mono"))
