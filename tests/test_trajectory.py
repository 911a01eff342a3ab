"""Trajectories out (``rovlib.estimation.trajectory``): ``rovlib odometry --tum`` on a rendered flight,
scored by evo (the SLAM papers' tool, as a reference library) against the true camera poses, which
this test builds itself from the simulator's truth (scipy's matrix exponential of each interval's
twist, independent of rovlib's integration); evo's APE and RPE equal rovlib's own scores."""

import numpy as np
import pytest
from scipy.linalg import expm

from rovlib.estimation import trajectory
from rovlib.recordings import runlog
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.control import missions
from rovlib.sim import recording

evo_metrics = pytest.importorskip("evo.core.metrics")
from evo.core import sync  # noqa: E402
from evo.tools import file_interface  # noqa: E402


def true_poses(truth, rate):
    """The left camera's true poses relative to frame 0: T_{k+1} = T_k expm(Δt [ω× v; 0 0])."""
    T, poses = np.eye(4), [(0.0, np.eye(3), np.zeros(3))]
    for k in range(len(truth["t"])):
        v = np.array([truth[c][k] for c in "uvw"])
        w = np.array([truth[c][k] for c in "pqr"])
        twist = np.zeros((4, 4))
        twist[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
        twist[:3, 3] = v
        T = T @ expm(twist / rate)
        poses.append(((k + 1) / rate, T[:3, :3].copy(), T[:3, 3].copy()))
    return poses


@pytest.mark.slow
def test_odometry_tum_scored_by_evo_equals_rovlibs_own_scoring(tmp_path, capsys):
    folder = recording.simulate(missions.scenario("variable-heading", 0.15), tmp_path / "rec",
                                3.0)
    tum = tmp_path / "est.txt"
    assert main(["odometry", "--left", str(folder / "left" / "*.png"), "--right",
                 str(folder / "right" / "*.png"), "--calib", str(folder / "calib.yaml"),
                 "--out", str(tmp_path / "est.csv"), "--tum", str(tum)]) == 0
    assert f"and {tum}" in capsys.readouterr().out
    truth = true_poses(recording.read_truth(folder / "truth.csv"), 5.0)
    trajectory.write_tum(truth, tmp_path / "truth.txt")
    estimate = trajectory.read_tum(tum)
    assert len(estimate) == len(truth) == 16
    reference = file_interface.read_tum_trajectory_file(str(tmp_path / "truth.txt"))
    estimated = file_interface.read_tum_trajectory_file(str(tum))
    reference, estimated = sync.associate_trajectories(reference, estimated)
    assert reference.num_poses == 16
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((reference, estimated))
    rpe = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, delta=1,
                          delta_unit=evo_metrics.Unit.frames, all_pairs=False)
    rpe.process_data((reference, estimated))
    evo_ape = ape.get_statistic(evo_metrics.StatisticsType.rmse)
    evo_rpe = rpe.get_statistic(evo_metrics.StatisticsType.rmse)
    assert evo_ape == pytest.approx(trajectory.ape_rmse(estimate, truth), rel=1e-9, abs=1e-12)
    assert evo_rpe == pytest.approx(trajectory.rpe_rmse(estimate, truth), rel=1e-9, abs=1e-12)
    # the estimate is the pipeline's (mm/s): over 3 s a few mm at most, per frame well under 1 mm
    assert 0 < evo_ape < 0.01 and 0 < evo_rpe < 0.001
    # the path itself is not trivial: it turns and moves
    assert np.linalg.norm(truth[-1][2]) > 0.2
    with pytest.raises(RovlibError, match="same poses' times"):
        trajectory.ape_rmse(estimate[:-1], truth)


def test_a_run_logs_track_in_tum(tmp_path):
    path = tmp_path / "run.csv"
    columns = ("t", "compass_deg", "surge_filtered_m_s", "depth_sensor_m")
    with runlog.RunLog(path, columns) as log:
        for k, (heading, surge, depth) in enumerate([(0, 0.1, 1.0), (90, 0.1, 1.1),
                                                     (np.nan, 0.2, 1.2), (180, 0.1, np.nan)]):
            log.write({"t": k * 0.5, "compass_deg": heading, "surge_filtered_m_s": surge,
                       "depth_sensor_m": depth})
    poses = trajectory.read_tum(trajectory.write_tum(
        trajectory.run_log_poses(runlog.read_log(path)), tmp_path / "track.txt"))
    # by hand: 0.05 m north, then 0.05 m east, then nothing (no compass), depth from the first
    expected = [(0, 0, 0), (0.05, 0, 0.1), (0.05, 0.05, 0.2), (0.05, 0.05, 0.2)]
    assert np.allclose([p for _, _, p in poses], expected, atol=1e-12)
    yaw = [np.degrees(np.arctan2(R[1, 0], R[0, 0])) for _, R, _ in poses]
    assert np.allclose(yaw, [0, 90, 90, 180])
