"""rovlib.calibration.rectification on the real OpenCV stereo sample (against OpenCV's own reference calibration
and the true 25 mm squares) and on renders of a rig whose parameters are known."""

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from rovlib.calibration import formats as calibration_io
from rovlib.calibration.rectification import (Views, adjacent_distances, calibrate,
                                calibrate_files, find_corners, rotation_angle_deg, triangulate)
from rovlib.sim.chessboard import board_poses, example_rig, render_pair

DATA = Path(__file__).resolve().parents[1] / "data" / "opencv_stereo_chessboard"
LEFT, RIGHT = str(DATA / "left*.jpg"), str(DATA / "right*.jpg")


@pytest.fixture(scope="module")
def real():
    return calibrate_files(LEFT, RIGHT, (9, 6), 0.025)


def test_real_sample_set_meets_the_targets(real):
    c = real.calibration
    assert c.rms <= 0.5
    reference = cv2.FileStorage(str(DATA / "left_intrinsics.yml"), cv2.FILE_STORAGE_READ)
    fx_reference = reference.getNode("camera_matrix").mat()[0, 0]
    assert abs(c.K1[0, 0] / fx_reference - 1) < 0.01
    rows, spacing = [], []
    for i in real.used:
        points, dy = triangulate(c, real.views.left[i], real.views.right[i])
        rows.append(np.abs(dy))
        spacing.append(adjacent_distances(points, (9, 6)))
    assert np.median(np.concatenate(rows)) <= 0.3
    assert np.median(np.concatenate(spacing)) == pytest.approx(0.025, abs=0.001)


def test_outlier_view_is_named(real):
    # OpenCV's own reference calibration gives left02 a per-view error of 1.18 px, three times
    # any other view: the rule drops it and only it.
    assert real.rejected == ["left02.jpg/right02.jpg"]
    assert len(real.used) == 12 and real.views.skipped == []


def test_rectified_images_put_corners_on_the_same_row(real):
    rectifier = real.calibration.rectifier()
    i = real.used[0]
    left, right = (cv2.imread(p, cv2.IMREAD_GRAYSCALE) for p in real.views.names[i])
    rect_left, rect_right = rectifier.rectify(left, right)
    corners_left, corners_right = find_corners(rect_left, (9, 6)), find_corners(rect_right, (9, 6))
    dy = corners_left.reshape(-1, 2)[:, 1] - corners_right.reshape(-1, 2)[:, 1]
    assert np.median(np.abs(dy)) < 0.5


def test_file_is_opencv_filestorage_with_the_documented_shapes(real, tmp_path):
    path = tmp_path / "rig.yaml"
    real.calibration.save(path)
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    shapes = {k: storage.getNode(k).mat().shape for k in
              ("K1", "D1", "K2", "D2", "R", "T", "E", "F", "R1", "R2", "P1", "P2", "Q")}
    assert shapes["D1"] == (1, 5) and shapes["D2"] == (1, 5) and shapes["T"] == (3, 1)
    assert shapes["P1"] == (3, 4) and shapes["Q"] == (4, 4)
    assert storage.getNode("image_width").real() == 640
    assert storage.getNode("rms").real() == pytest.approx(real.calibration.rms)
    loaded = calibration_io.load(path)
    np.testing.assert_allclose(loaded.Q, real.calibration.Q)
    assert loaded.image_size == (640, 480)
    assert not list(tmp_path.glob(".partial-*"))


def test_ros_camera_info_export(real, tmp_path):
    left, right = real.calibration.save_ros_camera_info(tmp_path)
    info = yaml.safe_load(left.read_text())
    assert info["distortion_model"] == "plumb_bob"
    assert info["camera_matrix"]["rows"] == 3 and len(info["camera_matrix"]["data"]) == 9
    assert len(info["projection_matrix"]["data"]) == 12
    assert yaml.safe_load(right.read_text())["camera_name"] == "right"


@pytest.mark.slow
def test_synthetic_rig_is_recovered():
    rig = example_rig()
    rng = np.random.default_rng(7)
    names, left, right = [], [], []
    for k, pose in enumerate(board_poses(10, rng, square=0.03)):
        image_left, image_right = render_pair(rig, pose, square=0.03, rng=rng)
        found = find_corners(image_left, (9, 6)), find_corners(image_right, (9, 6))
        if found[0] is not None and found[1] is not None:
            names.append((f"left{k}", f"right{k}"))
            left.append(found[0])
            right.append(found[1])
    assert len(names) >= 7
    c = calibrate(Views(names, left, right, rig.image_size), (9, 6), 0.03).calibration
    for got, true in ((c.K1, rig.K1), (c.K2, rig.K2)):
        for index in ((0, 0), (1, 1), (0, 2), (1, 2)):
            assert abs(got[index] / true[index] - 1) < 0.005, index
    assert abs(np.linalg.norm(c.T) / np.linalg.norm(rig.T) - 1) < 0.01
    assert rotation_angle_deg(c.R @ rig.R.T) < 0.2


def test_tangential_distortion_is_2y_squared():
    """The paper's eq. (4) prints y_t = k3 (r^2 + 2 y_u) + 2 k4 x_u y_u; Brown's model, and OpenCV
    (which the paper uses), has 2 y_u^2 (docs/design.md, § Errata): only the square keeps the
    term homogeneous in r^2, as the x row's 2 x_u^2 is."""
    rng = np.random.default_rng(4)
    xy = rng.uniform(-0.4, 0.4, (50, 2))
    p1, p2 = 0.02, -0.015  # the paper's k3, k4; no radial terms
    projected, _ = cv2.projectPoints(np.column_stack([xy, np.ones(50)]), np.zeros(3), np.zeros(3),
                                     np.eye(3), np.array([0.0, 0.0, p1, p2, 0.0]))
    x, y = xy.T
    r2 = x**2 + y**2
    brown = np.column_stack([x + 2 * p1 * x * y + p2 * (r2 + 2 * x**2),
                             y + p1 * (r2 + 2 * y**2) + 2 * p2 * x * y])
    np.testing.assert_allclose(projected.reshape(-1, 2), brown, atol=1e-12)
    printed_y = y + p1 * (r2 + 2 * y) + 2 * p2 * x * y
    assert np.max(np.abs(printed_y - brown[:, 1])) > 1e-3


def run_cli(*args):
    command = str(Path(sys.executable).with_name("rovlib"))
    # this checkout's rovlib, also when the console script belongs to another (editable) install
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "PYTHONPATH": str(DATA.parents[1])}
    return subprocess.run([command, "calibrate", *args], capture_output=True, text=True, env=env)


def copy_images(folder, names):
    folder.mkdir(exist_ok=True)
    for name in names:
        (folder / name).write_bytes((DATA / name).read_bytes())


@pytest.fixture
def sample(tmp_path):
    pairs = ["01", "03", "04", "05", "06", "07"]
    copy_images(tmp_path / "img", [f"{s}{n}.jpg" for n in pairs for s in ("left", "right")])
    return tmp_path


def expect_error(result, out, *words):
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rovlib: error:"), result.stderr
    for word in words:
        assert word in lines[0]
    assert not out.exists() and not list(out.parent.glob(".partial-*"))


@pytest.mark.slow
def test_cli_bad_inputs_give_one_line_and_no_file(sample):
    img, out = sample / "img", sample / "rig.yaml"
    base = ["--pattern", "9x6", "--square", "0.025", "--out", str(out)]
    expect_error(run_cli("--left", str(img / "nothing*.jpg"), "--right", str(img / "right*.jpg"),
                         *base), out, "no left images")
    (img / "right99.jpg").write_bytes((DATA / "right09.jpg").read_bytes())
    expect_error(run_cli("--left", str(img / "left*.jpg"), "--right", str(img / "right*.jpg"),
                         *base), out, "6 left images", "7 right images")
    (img / "right99.jpg").unlink()
    original = (img / "left05.jpg").read_bytes()
    (img / "left05.jpg").write_bytes(original[: len(original) // 2])
    expect_error(run_cli("--left", str(img / "left*.jpg"), "--right", str(img / "right*.jpg"),
                         *base), out, "left05.jpg")
    cv2.imwrite(str(img / "left05.jpg"), cv2.resize(cv2.imread(str(DATA / "left05.jpg")), (320, 240)))
    expect_error(run_cli("--left", str(img / "left*.jpg"), "--right", str(img / "right*.jpg"),
                         *base), out, "left05.jpg", "320x240")
    (img / "left05.jpg").write_bytes(original)


@pytest.mark.slow
def test_cli_too_few_pairs_says_how_many_and_which(sample):
    img, out = sample / "img", sample / "rig.yaml"
    blank = np.full((480, 640), 128, np.uint8)
    for name in ("right04.jpg", "right06.jpg"):
        cv2.imwrite(str(img / name), blank)
    result = run_cli("--left", str(img / "left*.jpg"), "--right", str(img / "right*.jpg"),
                     "--pattern", "9x6", "--square", "0.025", "--out", str(out))
    expect_error(result, out, "only 4 pair(s)", "left04.jpg/right04.jpg", "left06.jpg/right06.jpg")


@pytest.mark.slow
def test_cli_skips_and_names_a_view_without_the_pattern(sample, tmp_path):
    img, out = sample / "img", sample / "rig.yaml"
    copy_images(img, ["left08.jpg", "right08.jpg", "left09.jpg", "right09.jpg"])
    cv2.imwrite(str(img / "right03.jpg"), np.full((480, 640), 128, np.uint8))
    result = run_cli("--left", str(img / "left*.jpg"), "--right", str(img / "right*.jpg"),
                     "--pattern", "9x6", "--square", "0.025", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "skipped left03.jpg/right03.jpg: pattern not found in right" in result.stdout
    assert "pairs used: 7 of 8" in result.stdout
    assert calibration_io.load(out).rms < 0.5
