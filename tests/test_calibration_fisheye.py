"""Fisheye (equidistant, Kannala-Brandt) rigs against cv2 as the reference: a synthetic rig of known
K, D (k1..k4), R, T; 3-D points projected into its raw images by ``cv2.fisheye.projectPoints``;
rovlib's rectification of those pixels (``rectify_points``, ``triangulate`` and the full and half
resolution remap maps) must land on the rectified pinhole projections of the same points, rows
equal left and right, Z = b f / d. Kalibr's pinhole-equi camchain, rovlib's own file and a ROS
equidistant camera_info pair load into exactly that calibration; where rovlib has no fisheye path
(the simulator, ORB-SLAM3's raw-camera settings) it says so."""

import cv2
import numpy as np
import pytest
import yaml

from rovlib.calibration import formats as calibration_io
from rovlib.methods import orbslam3
from rovlib.calibration.rectification import (project_points, rectified, rectify_points,
                                triangulate)
from rovlib.core.errors import RovlibError
from rovlib.sim import conditions
from rovlib.sim.camera import StereoCamera
from rovlib.vision.tracking import HalfRectifier

SIZE = (768, 576)
# a 130-degree lens (f 330 px on 768 px), the cameras 100 mm apart, slightly toed and rolled
K1 = np.array([[330.0, 0.0, 390.0], [0.0, 331.0, 285.0], [0.0, 0.0, 1.0]])
K2 = np.array([[334.0, 0.0, 380.0], [0.0, 333.5, 291.0], [0.0, 0.0, 1.0]])
D1 = np.array([[0.02, -0.01, 0.003, -0.0005]])
D2 = np.array([[0.018, -0.008, 0.002, -0.0004]])
R = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
T = np.array([[-0.1], [0.002], [0.001]])


@pytest.fixture(scope="module")
def rig():
    return rectified(SIZE, K1, D1, K2, D2, R, T, model="fisheye")


@pytest.fixture(scope="module")
def scene(rig):
    """Points (left camera frame) 0.3-4 m away seen inside both rectified images, their raw
    fisheye pixels (cv2.fisheye.projectPoints) and rectified pinhole pixels (P [R1 | 0])."""
    rng = np.random.default_rng(7)
    depth = rng.uniform(0.3, 4.0, 4000)
    angle = rng.uniform([-1.6, -1.2], [1.6, 1.2], (4000, 2))  # tan of the angles off the axis
    X = np.column_stack([angle * depth[:, None], depth])
    Xr = X @ R.T + T.ravel()
    raw_left = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K1,
                                         D1)[0].reshape(-1, 2)
    raw_right = cv2.fisheye.projectPoints(Xr.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K2,
                                          D2)[0].reshape(-1, 2)
    rect = X @ rig.R1.T  # the rectified left camera frame
    rect_left = _pinhole(rig.P1[:, :3], rect)
    rect_right = _pinhole(rig.P2[:, :3], Xr @ rig.R2.T)
    w, h = SIZE
    inside = np.ones(len(X), bool)
    for px in (rect_left, rect_right):
        inside &= (px[:, 0] > 2) & (px[:, 0] < w - 3) & (px[:, 1] > 2) & (px[:, 1] < h - 3)
    assert inside.sum() > 1000
    return {k: v[inside] for k, v in dict(X=X, rect=rect, raw_left=raw_left,
                                          raw_right=raw_right, rect_left=rect_left,
                                          rect_right=rect_right).items()}


def _pinhole(K, X):
    x = X @ K.T
    return x[:, :2] / x[:, 2:3]


def _bilinear(map_x, map_y, points):
    """The float maps sampled bilinearly at (x, y) points (N x 2): where each point comes from."""
    x, y = points[:, 0], points[:, 1]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    ax, ay = x - x0, y - y0
    out = []
    for m in (map_x, map_y):
        out.append((1 - ay) * ((1 - ax) * m[y0, x0] + ax * m[y0, x0 + 1]) +
                   ay * ((1 - ax) * m[y0 + 1, x0] + ax * m[y0 + 1, x0 + 1]))
    return np.column_stack(out)


def _float(maps):
    return cv2.convertMaps(maps[0], maps[1], cv2.CV_32FC1)


def test_rectification_is_cv2_fisheye_with_zero_disparity_and_only_valid_pixels(rig):
    R1, R2, P1, P2, _ = cv2.fisheye.stereoRectify(K1, D1, K2, D2, SIZE, R, T,
                                                  cv2.CALIB_ZERO_DISPARITY, newImageSize=SIZE,
                                                  balance=0.0, fov_scale=1.0)
    assert rig.model == "fisheye"
    assert np.array_equal(rig.R1, R1) and np.array_equal(rig.R2, R2)
    assert np.array_equal(rig.P1[:2, 2], P1[:2, 2]) and np.array_equal(rig.P2[:2, 2], P1[:2, 2])
    f = rig.P1[0, 0]
    assert f == rig.P1[1, 1] == rig.P2[0, 0] == rig.P2[1, 1]
    assert 0.9 < f / P1[0, 0] < 1.1  # balance 0, then scaled to the valid region (alpha = 0)
    tx = (R2 @ T).ravel()
    assert abs(tx[1]) < 1e-15 and abs(tx[2]) < 1e-15  # the baseline is along the rows
    assert rig.P2[0, 3] == pytest.approx(f * tx[0], rel=1e-15)
    assert rig.Q[2, 3] == f and rig.Q[3, 2] == pytest.approx(-1 / tx[0], rel=1e-15)
    w, h = SIZE
    for maps in (rig.rectifier()._left, rig.rectifier()._right):
        x, y = _float(maps)
        excursion = np.maximum.reduce([-x, -y, x - (w - 1), y - (h - 1)])
        # alpha = 0 as cv2.stereoRectify: its border grid spans 0..w, so up to half a pixel
        # (here 0.44 px on 0.011 % of the right image; cv2's own on rovlib's simulated pinhole
        # rig: 0.03 px on 0.012 %), and the crop is tight: within 2 px of the raw border
        assert (excursion > 0).mean() < 5e-4 and excursion.max() < 0.5
        assert excursion.max() > -2


def test_rectified_points_and_maps_land_on_the_pinhole_projections(rig, scene):
    left, right = rectify_points(rig, scene["raw_left"], scene["raw_right"])
    assert np.abs(left - scene["rect_left"]).max() < 1e-6
    assert np.abs(right - scene["rect_right"]).max() < 1e-6
    assert np.abs(left[:, 1] - right[:, 1]).max() < 1e-6  # epipolar: one row in both images
    xyz, rows = triangulate(rig, scene["raw_left"], scene["raw_right"])
    Z = scene["rect"][:, 2]
    b, f = -rig.P2[0, 3] / rig.P2[0, 0], rig.P1[0, 0]
    assert np.abs(b * f / (left[:, 0] - right[:, 0]) / Z - 1).max() < 1e-6
    assert np.abs(xyz / scene["rect"] - 1).max() < 1e-6 and np.abs(rows).max() < 1e-6
    # the maps: rectified pixel -> raw pixel, 1/32 px fixed point (CV_16SC2) as rovlib remaps
    rectifier = rig.rectifier()
    for maps, rect, raw in ((rectifier._left, "rect_left", "raw_left"),
                            (rectifier._right, "rect_right", "raw_right")):
        assert np.abs(_bilinear(*_float(maps), scene[rect]) - scene[raw]).max() < 0.03
    # half resolution: half rectified (u, v) is full (2u + 0.5, 2v + 0.5); raw likewise. Float
    # maps (0.002 px here, the map's own bilinear interpolation; fixed point's 1/32 half px
    # would be up to 0.03 px)
    half = HalfRectifier(rig)
    for maps, rect, raw in ((half._maps[0], "rect_left", "raw_left"),
                            (half._maps[1], "rect_right", "raw_right")):
        source = _bilinear(*_float(maps), (scene[rect] - 0.5) / 2)
        assert np.abs(2 * source + 0.5 - scene[raw]).max() < 0.01
    # and back through the lens (what the dashboard draws)
    assert np.abs(project_points(rig, scene["X"], 0) - scene["raw_left"]).max() < 1e-9


def kalibr_equi(path, size=SIZE, cameras=((K1, D1), (K2, D2)), models=("equidistant",) * 2):
    def camera(K, D, model):
        return {"camera_model": "pinhole", "distortion_model": model,
                "intrinsics": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
                "distortion_coeffs": [float(v) for v in np.ravel(D)],
                "resolution": list(size), "rostopic": "/cam/image_raw"}

    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = R, T.ravel()
    chain = {"cam0": camera(*cameras[0], models[0]),
             "cam1": {**camera(*cameras[1], models[1]), "cam_overlaps": [0],
                      "T_cn_cnm1": transform.tolist()}}
    path.write_text(yaml.safe_dump(chain))
    return path


def _same(a, b):
    assert a.model == b.model and a.image_size == b.image_size
    for name in ("K1", "D1", "K2", "D2", "R", "T", "E", "F", "R1", "R2", "P1", "P2", "Q"):
        assert np.array_equal(np.asarray(getattr(a, name), float).ravel(),
                              np.asarray(getattr(b, name), float).ravel()), name


def test_kalibr_equi_rovlib_and_ros_files_load_into_that_rig(rig, tmp_path):
    loaded = calibration_io.load(kalibr_equi(tmp_path / "camchain.yaml"))
    _same(loaded, rig)
    assert np.array_equal(loaded.D1, D1) and np.array_equal(loaded.K2, K2)
    rig.save(tmp_path / "rig.yaml")
    assert "model: fisheye" in (tmp_path / "rig.yaml").read_text()
    again = calibration_io.load(tmp_path / "rig.yaml")
    _same(again, rig)
    assert np.isnan(again.rms)
    # a minimal OpenCV file says fisheye with a model key; the rest is computed as above
    storage = cv2.FileStorage(str(tmp_path / "minimal.yaml"), cv2.FILE_STORAGE_WRITE)
    storage.write("image_width", SIZE[0])
    storage.write("image_height", SIZE[1])
    for name, value in (("K1", K1), ("D1", D1), ("K2", K2), ("D2", D2), ("R", R), ("T", T)):
        storage.write(name, value)
    storage.write("model", "fisheye")
    storage.release()
    _same(calibration_io.load(tmp_path / "minimal.yaml"), rig)
    ros = tmp_path / "ros"
    ros.mkdir()
    rig.save_ros_camera_info(ros)
    assert "distortion_model: equidistant" in (ros / "left.yaml").read_text()
    from_ros = calibration_io.load(ros)
    assert from_ros.model == "fisheye"
    for name in ("K1", "D1", "K2", "D2", "R1", "R2", "P1", "P2"):
        assert np.array_equal(getattr(from_ros, name), getattr(rig, name)), name
    for name in ("R", "T", "Q"):
        assert np.allclose(getattr(from_ros, name), getattr(rig, name), rtol=1e-12,
                           atol=1e-15), name


def test_what_has_no_fisheye_path_says_so(rig, tmp_path):
    with pytest.raises(RovlibError, match="simulator .* pinhole .* lens model is 'fisheye'"):
        StereoCamera(rig, None)
    with pytest.raises(RovlibError, match="calibration conditions .* pinhole"):
        conditions.rectified(rig, T=T * 1.01)
    with pytest.raises(RovlibError, match="ORB-SLAM3 .* raw cameras .* pinhole"):
        orbslam3.settings_text(rig, rectified=False)
    assert "Camera1.fx" in orbslam3.settings_text(rig)  # the rectified pair is pinhole
    with pytest.raises(RovlibError, match="cam0 is pinhole-equi and cam1 pinhole-radtan"):
        calibration_io.load(kalibr_equi(tmp_path / "mixed.yaml",
                                           models=("equidistant", "radtan")))
    with pytest.raises(RovlibError, match="D1 must be 4 finite fisheye coefficients"):
        rectified_file = tmp_path / "five.yaml"
        storage = cv2.FileStorage(str(rectified_file), cv2.FILE_STORAGE_WRITE)
        storage.write("image_width", SIZE[0])
        storage.write("image_height", SIZE[1])
        for name, value in (("K1", K1), ("D1", np.zeros((1, 5))), ("K2", K2), ("D2", D2),
                            ("R", R), ("T", T)):
            storage.write(name, value)
        storage.write("model", "fisheye")
        storage.release()
        calibration_io.load(rectified_file)
    with pytest.raises(RovlibError, match="lens model 'omni' is not one of pinhole, fisheye"):
        rectified(SIZE, K1, D1, K2, D2, R, T, model="omni")
