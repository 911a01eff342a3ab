"""Dataset folders in (``rovlib.recordings.datasets``, ``rovlib odometry --dataset``): a rendered flight
written by the test in KITTI's layout (rectified images, calib.txt, times.txt, poses.txt) and in
EuRoC's (mav0/cam0, cam1, sensor.yaml with the cameras placed in a body, the body's ground truth):
the rig, the frame times and ``--truth-out`` come out as the simulator's own truth, the odometry
measures the flight, evo scores ``--tum`` against ``--truth-tum``; malformed calib.txt, times.txt
and sensor.yaml are refused in one line naming the file."""

import csv

import numpy as np
import pytest

from rovlib.estimation import trajectory
from rovlib.recordings import datasets
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.control import missions
from rovlib.sim import recording

FRAMES = 8
COMPONENTS = ("u", "v", "w", "p", "q", "r")


@pytest.fixture(scope="module")
def flight():
    camera = recording.build_camera()
    frames = recording.fly_window(missions.scenario("survey", 0.15), 29.6, FRAMES,
                                  camera=camera)
    return {"frames": frames, "calibration": camera.calibration,
            "pairs": [f.images for f in frames],
            "stamps": np.array([round(f.t * 1e9) for f in frames], np.int64),
            "truth": recording.truth_rows(frames)}


def read_rows(path):
    with open(path, newline="") as file:
        return [{k: float(v) for k, v in row.items() if k != "reason"}
                for row in csv.DictReader(file)]


def kitti_folder(flight, folder):
    """The flight as a KITTI sequence: the left rectified camera's poses in the first one's axes
    (x_rect = R1 x_left: the rectified camera is the left one turned by R1)."""
    R1 = flight["calibration"].R1
    poses = [(f.left_rotation @ R1.T, f.left_position) for f in flight["frames"]]
    R0, p0 = poses[0]
    relative = [(R0.T @ R, R0.T @ (p - p0)) for R, p in poses]
    return datasets.write_kitti(folder, flight["pairs"], flight["stamps"], flight["calibration"],
                                relative)


def test_kitti_truth_out_is_the_simulators_truth_in_the_rectified_frame(flight, tmp_path,
                                                                         capsys):
    folder = kitti_folder(flight, tmp_path / "06")
    out, truth, tum, ref = (tmp_path / n for n in ("est.csv", "truth.csv", "est.txt", "ref.txt"))
    assert main(["odometry", "--dataset", f"kitti:{folder}", "--out", str(out), "--truth-out",
                 str(truth), "--tum", str(tum), "--truth-tum", str(ref)]) == 0
    printed = capsys.readouterr().out
    assert "the dataset's own calibration files" in printed and str(truth) in printed
    got = read_rows(truth)
    assert len(got) == FRAMES - 1
    R1 = flight["calibration"].R1
    for row, expected in zip(got, flight["truth"]):
        v = R1 @ [expected[c] for c in "uvw"]
        w = R1 @ [expected[c] for c in "pqr"]
        np.testing.assert_allclose([row[c] for c in COMPONENTS], [*v, *w], atol=2e-6)
        assert row["dt"] == pytest.approx(0.2, abs=1e-6) and np.isnan(row["distance_m"])
    estimates = read_rows(out)
    assert [r["t"] for r in estimates] == pytest.approx([k * 0.2 for k in range(FRAMES - 1)],
                                                        abs=1e-6)
    valid = [k for k, r in enumerate(estimates) if r["valid"]]
    assert len(valid) >= FRAMES - 2
    errors = [abs(estimates[k]["v"] - got[k]["v"]) for k in valid]
    assert np.median(errors) < 0.005  # m/s, over a 0.15 m/s survey
    # evo's reading of the two TUM files scores them as rovlib does
    evo_metrics = pytest.importorskip("evo.core.metrics")
    from evo.tools import file_interface

    reference = file_interface.read_tum_trajectory_file(str(ref))
    estimated = file_interface.read_tum_trajectory_file(str(tum))
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((reference, estimated))
    ours = trajectory.ape_rmse(trajectory.read_tum(tum), trajectory.read_tum(ref))
    assert ape.get_statistic(evo_metrics.StatisticsType.rmse) == pytest.approx(ours, rel=1e-9)
    assert ours < 0.01  # m over 1.4 s


@pytest.mark.parametrize("calib, message", [
    ("P0: 1 2 3\n", "line 1: 3 values, 12"),
    ("P0: " + " ".join(["x"] * 12) + "\n", "line 1: not numbers"),
    ("P0: " + " ".join(["1"] * 12) + "\n", "has no P1"),
    ("no colon here\n", "line 1: not NAME: twelve numbers"),
])
def test_a_malformed_calib_txt_is_refused_in_one_line(flight, tmp_path, refused, calib, message):
    folder = datasets.write_kitti(tmp_path / "seq", flight["pairs"][:2], flight["stamps"][:2],
                                  flight["calibration"])
    (folder / "calib.txt").write_text(calib)
    line = refused(["odometry", "--dataset", f"kitti:{folder}", "--out",
                                   str(tmp_path / "est.csv")])
    assert "calib.txt" in line and message in line, line


def test_kitti_times_images_and_poses_must_agree(flight, tmp_path, refused):
    folder = kitti_folder(flight, tmp_path / "seq")
    args = ["odometry", "--dataset", f"kitti:{folder}", "--out", str(tmp_path / "est.csv")]
    times = (folder / "times.txt").read_text()
    (folder / "times.txt").write_text("\n".join(times.splitlines()[:3]))
    assert "times.txt has 3 times for 8 frames" in refused(args)
    (folder / "times.txt").write_text(times)
    (folder / "image_1" / "000005.png").unlink()
    assert "000005.png is in one of image_0/, image_1/" in refused(args)
    (folder / "image_0" / "000005.png").unlink()
    (folder / "poses.txt").write_text((folder / "poses.txt").read_text().replace("e", "x", 1))
    assert "poses.txt line 1: not numbers" in refused(args)
    assert "kitti, euroc" in refused(["odometry", "--dataset", f"tum:{folder}",
                                                     "--out", str(tmp_path / "est.csv")])


def body_placement():
    """cam0 in the body frame: turned 90 deg about the body's z and 5 cm off its origin."""
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [0.05, -0.02, 0.01]
    return T


def euroc_folder(flight, folder, drop_right=None):
    T_BS0 = body_placement()
    body = []
    for stamp, f in zip(flight["stamps"], flight["frames"]):
        T_WC = np.eye(4)
        T_WC[:3, :3], T_WC[:3, 3] = f.left_rotation, f.left_position
        T_WB = T_WC @ np.linalg.inv(T_BS0)
        body.append((stamp, T_WB[:3, :3], T_WB[:3, 3]))
    mav0 = datasets.write_euroc(folder, flight["pairs"], flight["stamps"], flight["calibration"],
                                T_BS0, body)
    if drop_right is not None:
        lines = (mav0 / "cam1" / "data.csv").read_text().splitlines()
        del lines[1 + drop_right]
        (mav0 / "cam1" / "data.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_euroc_rig_through_sensor_yaml_and_its_truth_in_the_left_camera(flight, tmp_path,
                                                                        capsys):
    folder = euroc_folder(flight, tmp_path / "MH_01", drop_right=5)
    sequence = datasets.read(f"euroc:{folder}")
    original = flight["calibration"]
    np.testing.assert_allclose(sequence.calibration.R, original.R, atol=1e-12)
    np.testing.assert_allclose(sequence.calibration.T, original.T, atol=1e-12)
    np.testing.assert_allclose(sequence.calibration.P2, original.P2, atol=1e-6)
    assert len(sequence) == FRAMES - 1 and sequence.unpaired == 1
    out, truth = tmp_path / "est.csv", tmp_path / "truth.csv"
    assert main(["odometry", "--dataset", f"euroc:{folder}", "--out", str(out), "--truth-out",
                 str(truth)]) == 0
    assert "1 frames without a partner" in capsys.readouterr().out
    got = read_rows(truth)
    kept = [k for k in range(FRAMES) if k != 5]
    for row, (a, b) in zip(got, zip(kept, kept[1:])):
        first, second = flight["frames"][a], flight["frames"][b]
        from rovlib.core.kinematics import interval_twist

        expected = interval_twist(first.left_rotation, first.left_position,
                                  second.left_rotation, second.left_position,
                                  (flight["stamps"][b] - flight["stamps"][a]) / 1e9)
        np.testing.assert_allclose([row[c] for c in COMPONENTS], expected, atol=2e-6)
    assert got[4]["dt"] == pytest.approx(0.4)
    estimates = read_rows(out)
    valid = [k for k, r in enumerate(estimates) if r["valid"]]
    assert len(valid) >= FRAMES - 3
    assert np.median([abs(estimates[k]["v"] - got[k]["v"]) for k in valid]) < 0.005


def test_euroc_ground_truth_outside_the_frames_is_nan_not_a_shifted_row(flight, tmp_path):
    folder = euroc_folder(flight, tmp_path / "seq")
    path = folder / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0]] + lines[3:]) + "\n")  # starts at frame 2
    sequence = datasets.read(f"euroc:{folder}")
    assert sequence.poses[0] is None and sequence.poses[1] is None
    assert sequence.poses[2] is not None


@pytest.mark.parametrize("edit, message", [
    (lambda text: text.replace("T_BS:", "T_XX:"), "T_BS must be 16 finite numbers (absent)"),
    (lambda text: text.replace("intrinsics: [", "intrinsics: [1, "), "intrinsics must be 4"),
    (lambda text: text + "\n  : : [\n", "is not YAML"),
    (lambda text: text.replace("radial-tangential", "fov"), "distortion_model 'fov'"),
    (lambda text: "just a string", "is not a YAML mapping"),
])
def test_a_malformed_sensor_yaml_is_refused_in_one_line(flight, tmp_path, refused, edit, message):
    folder = euroc_folder(flight, tmp_path / "seq")
    sensor = folder / "mav0" / "cam1" / "sensor.yaml"
    sensor.write_text(edit(sensor.read_text()))
    line = refused(["odometry", "--dataset", f"euroc:{folder}", "--out",
                                   str(tmp_path / "est.csv")])
    assert "cam1/sensor.yaml" in line and message in line, line


def test_options_that_do_not_go_together_are_refused(flight, tmp_path, refused):
    folder = datasets.write_kitti(tmp_path / "seq", flight["pairs"][:2], flight["stamps"][:2],
                                  flight["calibration"])  # no poses.txt
    out = str(tmp_path / "est.csv")
    base = ["odometry", "--dataset", f"kitti:{folder}", "--out", out]
    assert "no ground truth" in refused(base + ["--truth-out",
                                                                str(tmp_path / "t.csv")])
    assert "--rate is for --left/--right" in refused(base + ["--rate", "10"])
    assert "fast-gyro" in refused(base + ["--config", "fast-gyro"])
    assert "one way" in refused(base + ["--bag", str(tmp_path)])
    assert "one way" in refused(["odometry", "--out", out])
    with pytest.raises(RovlibError, match="does not exist"):
        datasets.read(f"euroc:{tmp_path / 'none'}")
