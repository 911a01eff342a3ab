"""The out-of-sample renderer (rovlib.sim.photo_floor) against geometry it does not compute itself:
a feature's disparity in its rendered pair against b f / Z from the camera's height, the pair's
content against a plain warp of the same photograph, and the splits kept apart."""

import math

import cv2
import numpy as np
import pytest

from rovlib.vision import stereo
from rovlib.core.errors import RovlibError
from rovlib.calibration.geometry import mount_rotation
from rovlib.sim import photo_floor
from rovlib.sim.camera import simulated_calibration


@pytest.fixture(scope="module")
def floor():
    return photo_floor.mosaic("development", "pool", 0)


@pytest.mark.slow
@pytest.mark.parametrize("height", [0.3, 1.2])
def test_disparity_of_the_rendered_pair_is_b_f_over_z(floor, height):
    calibration = simulated_calibration(distortion=0, misalignment=0)
    rig = photo_floor.PhotoRig(calibration, floor, photo_floor.CLEAR, depth_m=5.0)
    R = mount_rotation(0.0)  # looking straight down
    p = np.array([0.7, 1.1, 5.0 - height])
    left, right = rig.render((R, p), rig.right_pose(R, p))
    f, b = float(calibration.P1[0, 0]), calibration.baseline
    seen = np.zeros_like(left)  # where the right camera sees the same bottom
    seen[:, int(b * f / height) + 20:] = 255
    points = cv2.goodFeaturesToTrack(left, 80, 0.01, 15, mask=seen).reshape(-1, 2)
    found = stereo.match(left, right, points, "ccoeff", window=15)
    assert found.valid.sum() > 30
    error = found.disparity[found.valid] - b * f / height
    assert abs(np.median(error)) < 0.15 and np.percentile(np.abs(error), 75) < 0.4, error


@pytest.mark.slow
def test_the_view_is_the_photo_floor_seen_through_the_lens(floor):
    # an ideal camera straight above the floor sees the mosaic scaled by f / Z: the same image a
    # plain affine warp of the albedo gives (up to the water's veil, vignetting and noise)
    calibration = simulated_calibration(distortion=0, misalignment=0)
    water = photo_floor.Water(attenuation=0.0, veil=0.0, light=1.0, blur_px=0.0, noise_dn=0.0)
    rig = photo_floor.PhotoRig(calibration, floor, water, depth_m=5.0)
    height = 0.3  # below 0.35 m the finest level alone is sampled
    R, p = mount_rotation(0.0), np.array([0.4, 0.6, 5.0 - height])
    left, _ = rig.render((R, p), rig.right_pose(R, p))
    K = calibration.K1
    texel = photo_floor.TEXEL_M
    # pixel (u, v): x = (u - cx) Z / f along camera x = east, y along camera y = south
    scale = height / K[0, 0] / texel
    M = np.array([[scale, 0, p[1] / texel - scale * K[0, 2]],
                  [0, -scale, p[0] / texel + scale * K[1, 2]]])
    expected = cv2.warpAffine(floor[0], M, left.shape[::-1], flags=cv2.WARP_INVERSE_MAP |
                              cv2.INTER_LINEAR)
    x, y = np.meshgrid(np.arange(left.shape[1]), np.arange(left.shape[0]))
    cos4 = 1 / (1 + ((x - K[0, 2]) ** 2 + (y - K[1, 2]) ** 2) / K[0, 0] ** 2) ** 2
    assert np.corrcoef((expected * cos4).ravel(), left.ravel())[0, 1] > 0.99


def test_the_splits_use_different_photographs():
    for family in ("seabed", "pool"):
        development = photo_floor.photographs("development", family)
        test = photo_floor.photographs("test", family)
        assert development and test
        digests = {hash(p.tobytes()) for p in development}
        assert not digests & {hash(p.tobytes()) for p in test}
    with pytest.raises(RovlibError, match="no photographs"):
        photo_floor.photographs("train", "seabed")


@pytest.mark.slow
def test_a_camera_that_does_not_look_down_is_refused(floor):
    rig = photo_floor.PhotoRig(simulated_calibration(), floor)
    R = mount_rotation(0.0) @ cv2.Rodrigues(np.array([math.pi / 2 + 0.1, 0, 0]))[0]
    with pytest.raises(RovlibError, match="look down"):
        rig.render((R, np.array([0, 0, 4.0])), (R, np.array([0.1, 0, 4.0])))
