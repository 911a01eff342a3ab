"""Calibrations from other tools (``rovlib.calibration.formats``): the rendered rig's calibration
written by hand in each format (rovlib's full file, a minimal OpenCV file, Kalibr's camchain, a
ROS camera_info pair) gives the same rectification and the same odometry, and a missing or
malformed key is named."""

import csv

import cv2
import numpy as np
import pytest
import yaml

from rovlib.calibration import formats as calibration_io
from rovlib.estimation import odometry as odometry_module
from rovlib.calibration.rectification import pair_files
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.core.images import read_gray
from rovlib.control import missions
from rovlib.sim import recording

COLUMNS = ("u", "v", "w", "p", "q", "r", "distance_m", "surge_filtered_m_s")


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    folder = recording.simulate(missions.scenario("survey", 0.15),
                                tmp_path_factory.mktemp("formats") / "rec", 1.2)
    return folder, calibration_io.load(folder / "calib.yaml")


def minimal_opencv(c, path):
    """What anyone's cv2.stereoCalibrate leaves: the image size and K1 D1 K2 D2 R T."""
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    storage.write("image_width", int(c.image_size[0]))
    storage.write("image_height", int(c.image_size[1]))
    for name in ("K1", "D1", "K2", "D2", "R", "T"):
        storage.write(name, np.asarray(getattr(c, name), float))
    storage.release()
    return path


def kalibr_camchain(c, path, model="radtan"):
    """Kalibr's camchain.yaml: pinhole-radtan (k1, k2, r1, r2), T_cn_cnm1 from cam0 to cam1."""
    def camera(K, D):
        return {"camera_model": "pinhole", "distortion_model": model,
                "intrinsics": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
                "distortion_coeffs": [float(v) for v in np.ravel(D)[:4]],
                "resolution": [int(v) for v in c.image_size], "rostopic": "/cam/image_raw"}

    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = c.R, np.ravel(c.T)
    chain = {"cam0": camera(c.K1, c.D1),
             "cam1": {**camera(c.K2, c.D2), "cam_overlaps": [0],
                      "T_cn_cnm1": transform.tolist()}}
    path.write_text(yaml.safe_dump(chain))
    return path


def odometry(folder, calib, out):
    assert main(["odometry", "--left", str(folder / "left" / "*.png"), "--right",
                 str(folder / "right" / "*.png"), "--calib", str(calib), "--out", str(out)]) == 0
    with open(out) as file:
        rows = list(csv.DictReader(file))
    return np.array([[float(row[k]) for k in COLUMNS] for row in rows])


@pytest.mark.slow
def test_four_formats_of_one_rig_give_the_same_odometry(rig, tmp_path, capsys):
    folder, full = rig
    assert np.ravel(full.D1)[4] == 0 and np.ravel(full.D2)[4] == 0  # radtan can hold this rig
    ros = tmp_path / "ros"
    ros.mkdir()
    full.save_ros_camera_info(ros)
    forms = {"rovlib": folder / "calib.yaml",
             "opencv-minimal": minimal_opencv(full, tmp_path / "minimal.yaml"),
             "kalibr": kalibr_camchain(full, tmp_path / "camchain.yaml"), "ros": ros}
    reference = odometry(folder, forms["rovlib"], tmp_path / "rovlib.csv")
    assert np.isfinite(reference).all() and (reference[:, 6] > 0.3).all()
    for name, calib in forms.items():
        loaded = calibration_io.load(calib)
        for matrix in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
            assert np.allclose(getattr(loaded, matrix), getattr(full, matrix), rtol=0,
                               atol=1e-9), (name, matrix)
        assert loaded.image_size == full.image_size
        estimates = odometry(folder, calib, tmp_path / f"{name}.csv")
        assert np.abs(estimates - reference).max() <= 1e-6, name
    capsys.readouterr()


def test_a_missing_or_malformed_key_is_named(rig, tmp_path):
    _, full = rig
    storage = cv2.FileStorage(str(tmp_path / "no_t.yaml"), cv2.FILE_STORAGE_WRITE)
    storage.write("image_width", 768)
    storage.write("image_height", 576)
    for name in ("K1", "D1", "K2", "D2", "R"):
        storage.write(name, np.asarray(getattr(full, name), float))
    storage.release()
    with pytest.raises(RovlibError, match="no_t.yaml has no matrix 'T'"):
        calibration_io.load(tmp_path / "no_t.yaml")
    chain = yaml.safe_load(kalibr_camchain(full, tmp_path / "camchain.yaml").read_text())
    cases = {"cam1 has no 'T_cn_cnm1'": lambda c: c["cam1"].pop("T_cn_cnm1"),
             "cam0.intrinsics must be 4": lambda c: c["cam0"]["intrinsics"].pop(),
             "the camchain has no 'cam1'": lambda c: c.pop("cam1"),
             "cam0 has no 'distortion_model'": lambda c: c["cam0"].pop("distortion_model"),
             "cam0 is pinhole-equi and cam1 pinhole-radtan": lambda c: c["cam0"].update(
                 distortion_model="equidistant"),
             "distortion_model 'fov'; rovlib reads radtan and equidistant":
                 lambda c: c["cam1"].update(distortion_model="fov")}
    for message, spoil in cases.items():
        spoiled = yaml.safe_load(yaml.safe_dump(chain))
        spoil(spoiled)
        (tmp_path / "spoiled.yaml").write_text(yaml.safe_dump(spoiled))
        with pytest.raises(RovlibError, match=message):
            calibration_io.load(tmp_path / "spoiled.yaml")
    ros = tmp_path / "ros"
    ros.mkdir()
    left, right = full.save_ros_camera_info(ros)
    right.unlink()
    with pytest.raises(RovlibError, match="right.yaml does not exist"):
        calibration_io.load(ros)
    with pytest.raises(RovlibError, match="one ROS camera_info file"):
        calibration_io.load(left)
    left.write_text(left.read_text().replace("projection_matrix", "projection"))
    (ros / "right.yaml").write_text(left.read_text())
    with pytest.raises(RovlibError, match="has no 'projection_matrix'"):
        calibration_io.load(ros)


def test_a_fisheye_rig_seeing_the_same_scene_flies_true(rig, tmp_path):
    """End to end through a Kalibr pinhole-equi camchain: the rendered rectified pair re-imaged
    through an equidistant lens pair (the cameras are the rectified ones, 115 % of their focal
    length, k1 = -0.03, so the raw view lies inside the rendered one); odometry with that rig
    measures the recording's true twist and distance (rectification by cv2.fisheye)."""
    folder, full = rig
    f, cx, cy = full.P1[0, 0], full.P1[0, 2], full.P1[1, 2]
    K = np.array([[1.15 * f, 0, cx + 2], [0, 1.15 * f, cy - 1], [0, 0, 1]])
    D = np.array([[-0.03, 0.004, 0.001, 0.0]])
    w, h = full.image_size
    grid = np.stack(np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float)), -1)
    ray = cv2.fisheye.undistortPoints(grid.reshape(-1, 1, 2), K, D).reshape(h, w, 2)
    to_rendered = [(f * ray[..., i] + c).astype(np.float32) for i, c in ((0, cx), (1, cy))]
    pairs, rectifier = [], full.rectifier()
    for left, right in pair_files(str(folder / "left" / "*.png"),
                                  str(folder / "right" / "*.png"))[:3]:
        rendered = rectifier.rectify(read_gray(left), read_gray(right))
        pairs.append(tuple(cv2.remap(image, *to_rendered, cv2.INTER_CUBIC) for image in rendered))
    camera = {"camera_model": "pinhole", "distortion_model": "equidistant",
              "intrinsics": [float(v) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2])],
              "distortion_coeffs": D.ravel().tolist(), "resolution": [w, h]}
    transform = np.eye(4)
    transform[0, 3] = float(full.P2[0, 3] / f)  # -b: the right camera is the rectified right one
    (tmp_path / "camchain.yaml").write_text(yaml.safe_dump(
        {"cam0": camera, "cam1": {**camera, "T_cn_cnm1": transform.tolist()}}))
    fisheye = calibration_io.load(tmp_path / "camchain.yaml")
    assert fisheye.model == "fisheye"
    rows = odometry_module.run(pairs, fisheye)
    with open(folder / "truth.csv") as file:
        truth = list(csv.DictReader(file))
    assert len(rows) == 2
    for row, true in zip(rows, truth):
        assert row["valid"]
        assert abs(row["v"] - float(true["v"])) < 0.01  # m/s; measured 4 mm/s (pinhole 1.4)
        assert abs(row["distance_m"] - float(true["distance_m"])) < 1e-3  # measured 0.2 mm
