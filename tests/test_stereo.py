"""rovlib.vision.stereo against truth that does not come from the matcher.

- Rendered pairs over a flat floor: the disparity of a plane in the rectified left frame is
  d(x, y) = b f (n . ((x - cx)/f, (y - cy)/f, 1)) / h, with n the floor normal rotated into that
  frame and h the camera's height above the floor along it; triangulated points are mapped back into the
  distorted left camera and compared with the renderer's per-pixel depth.
- The real Middlebury Aloe pair with its structured-light ground-truth disparity.
- Synthetic shifts by known sub-pixel amounts, and images built to defeat the matcher (constant,
  black, saturated, periodic, noise) for the rejection rules.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from rovlib.vision import stereo
from rovlib.core.data import data_path
from rovlib.core.errors import RovlibError
from rovlib.vision.features import Method
from rovlib.core.images import read_gray
from rovlib.calibration.rig import Mount
from rovlib.sim.optics import CLEAR_WATER, POOL
from rovlib.sim.camera import StereoCamera, simulated_calibration
from rovlib.sim.scene import Rock, Seabed, euvp_texture

DEPTH = 2.0  # pool floor, metres below the surface
WINDOW = stereo.DEFAULT_WINDOW
HALF = WINDOW // 2


# --- fixtures and independent truth ---------------------------------------------------------------

@pytest.fixture(scope="module")
def calibration():
    return simulated_calibration()


@pytest.fixture(scope="module")
def rectifier(calibration):
    return calibration.rectifier()


@pytest.fixture(scope="module")
def floor():
    return Seabed(depth=DEPTH, texture=euvp_texture(seed=0))


@pytest.fixture(scope="module")
def orb():
    return Method("orb", max_features=500)


def render(calibration, seabed, optics, height, attitude=(0.0, 0.0, 0.0), seed=0):
    """A pair with the left optical centre ``height`` m above the floor, and its truth."""
    rig = StereoCamera(calibration, seabed, Mount(), optics, seed=seed)
    eta = np.array([0.3, -0.2, 0.0, *attitude])
    (_, position), _ = rig.poses(eta)
    eta[2] = DEPTH - height - position[2]
    return rig.render(eta)


def plane_disparity(calibration, truth, points):
    """b f (n . ray) / h for the flat floor, in the rectified left frame."""
    f, cx, cy, b = stereo.rectified_parameters(calibration)
    down = truth.left_rotation[2]  # world z (down) in the left camera frame: R_wc^T (0, 0, 1)
    n = calibration.R1 @ down
    h = truth.distance_m * down[2]  # distance along the optical axis -> height along the normal
    rays = np.column_stack([(points[:, 0] - cx) / f, (points[:, 1] - cy) / f, np.ones(len(points))])
    return b * f * (rays @ n) / h


def depth_at_points(calibration, truth, xyz_rect):
    """The renderer's depth Z (distorted left image) where the rectified-frame points project, and
    the points' own Z in the left camera frame."""
    xyz = xyz_rect @ calibration.R1  # R1^T applied to each row: rectified -> left camera frame
    uv = cv2.projectPoints(xyz.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), calibration.K1,
                           calibration.D1)[0].reshape(-1, 2).astype(np.float32)
    depth = cv2.remap(truth.depth, uv[:, 0].reshape(-1, 1), uv[:, 1].reshape(-1, 1),
                      cv2.INTER_LINEAR, borderValue=np.nan).ravel()
    return depth, xyz[:, 2]


def visible(points, expected, width, height):
    """Points whose true counterpart (window and all) is inside both images."""
    x, y = np.floor(points[:, 0] + 0.5), np.floor(points[:, 1] + 0.5)
    xr = x - expected
    return ((x >= HALF) & (x <= width - 1 - HALF) & (y >= HALF) & (y <= height - 1 - HALF)
            & (xr >= HALF + 1) & (xr <= width - 2 - HALF))


def range_for(calibration, height):
    f, _, _, b = stereo.rectified_parameters(calibration)
    return stereo.disparity_range(f, b, (0.8 * height, 1.25 * height))


def check_invariants(result: stereo.StereoMatches, n: int) -> None:
    assert len(result) == n
    assert result.disparity.shape == result.score.shape == result.valid.shape == (n,)
    assert result.reason.dtype == np.int8 and np.all((0 <= result.reason)
                                                     & (result.reason < len(stereo.REASONS)))
    assert np.array_equal(result.valid, result.reason == stereo.OK)
    v = result.valid
    assert np.all(np.isfinite(result.disparity[v])) and np.all(result.disparity[v] > 0)
    assert np.all(np.isfinite(result.score[v]))
    assert np.all(np.isnan(result.disparity[~v]))
    assert sum(result.counts().values()) == n


# --- rendered flat floor: disparity and depth against the plane ----------------------------------

CASES = [
    pytest.param(CLEAR_WATER, 0.25, (0.0, 0.0, 0.0), id="clear-0.25"),
    pytest.param(CLEAR_WATER, 0.40, (0.0, 0.0, 0.0), id="clear-0.40"),
    pytest.param(CLEAR_WATER, 0.60, (0.0, 0.0, 0.0), id="clear-0.60"),
    pytest.param(POOL, 0.25, (0.0, 0.0, 0.0), id="pool-0.25"),
    pytest.param(POOL, 0.40, (0.0, 0.0, 0.0), id="pool-0.40"),
    pytest.param(POOL, 0.60, (0.0, 0.0, 0.0), id="pool-0.60"),
    pytest.param(POOL, 0.40, (0.06, -0.05, 0.4), id="pool-0.40-rolled-pitched"),
]


@pytest.mark.parametrize("optics, height, attitude", CASES)
def test_rendered_floor_disparity_and_depth(calibration, rectifier, floor, orb, optics, height,
                                            attitude):
    left, right, truth = render(calibration, floor, optics, height, attitude)
    rect_left, rect_right = rectifier.rectify(left, right)
    points = orb.detect(rect_left).points
    expected = plane_disparity(calibration, truth, points)
    seen = visible(points, expected, *calibration.image_size)
    assert len(points) > 300 and seen.sum() > 150
    f, cx, cy, b = stereo.rectified_parameters(calibration)
    for method in stereo.METHODS:
        result = stereo.match(rect_left, rect_right, points, method,
                              disparity_range=range_for(calibration, height))
        check_invariants(result, len(points))
        error = np.abs(result.disparity - expected)[result.valid]
        assert result.valid[seen].mean() > 0.6, (method, result.counts())
        assert np.median(error) <= 0.1, method
        assert np.mean(error < 0.5) >= 0.95, method
        assert not result.valid[~seen].any() or result.valid[~seen].mean() < 0.1, method
    # The paper's choice, ccoeff: the tight bounds, and most of what can be seen is matched.
    result = stereo.match(rect_left, rect_right, points, "ccoeff",
                          disparity_range=range_for(calibration, height))
    error = np.abs(result.disparity - expected)[result.valid]
    assert result.valid[seen].mean() >= 0.9
    assert np.median(error) <= 0.05 and np.mean(error < 0.5) >= 0.97
    # What ccoeff gets wrong is a look-alike for a point whose counterpart is out of the right
    # image; matching back from the right image finds the look-alike's own counterpart instead.
    checked = stereo.match(rect_left, rect_right, points, "ccoeff", cross_check=True,
                           disparity_range=range_for(calibration, height))
    check_invariants(checked, len(points))
    assert checked.valid[seen].mean() >= 0.9
    assert np.all(np.abs(checked.disparity - expected)[checked.valid] < 0.5)
    assert np.array_equal(checked.valid, result.valid & (checked.reason != stereo.INCONSISTENT))
    # Eq. (6) against the renderer's depth, in the (distorted) left camera.
    xyz = stereo.triangulate(points, result.disparity, f, cx, cy, b)
    assert np.array_equal(np.isfinite(xyz).all(axis=1), result.valid)
    depth, z = depth_at_points(calibration, truth, xyz[result.valid])
    relative = np.abs(z - depth) / depth
    assert np.median(relative) < 1e-3 and np.percentile(relative, 95) < 5e-3


def test_whole_row_search_the_papers_configuration(calibration, rectifier, floor, orb):
    left, right, truth = render(calibration, floor, POOL, 0.40)
    rect_left, rect_right = rectifier.rectify(left, right)
    points = orb.detect(rect_left).points
    expected = plane_disparity(calibration, truth, points)
    seen = visible(points, expected, *calibration.image_size)
    whole = stereo.match(rect_left, rect_right, points, "ccoeff", disparity_range=None)
    check_invariants(whole, len(points))
    error = np.abs(whole.disparity - expected)[whole.valid]
    assert whole.valid[seen].mean() >= 0.9
    assert np.median(error) <= 0.05 and np.mean(error < 0.5) >= 0.95
    # Points whose counterpart is outside the right image find nothing good enough on their row.
    assert whole.valid[~seen].mean() < 0.1
    # A restricted range agrees where both are valid.
    narrow = stereo.match(rect_left, rect_right, points, "ccoeff",
                          disparity_range=range_for(calibration, 0.40))
    both = whole.valid & narrow.valid
    assert both.sum() > 150
    assert np.max(np.abs(whole.disparity[both] - narrow.disparity[both])) < 1e-3  # float32 scores


def test_relief_depth_against_the_renderer(calibration, rectifier, orb):
    seabed = Seabed(depth=DEPTH, texture=euvp_texture(seed=0), relief_amplitude=0.01,
                    relief_wavelength=0.5, obstacles=(Rock(0.32, -0.18, 0.08, 0.05),), seed=2)
    left, right, truth = render(calibration, seabed, POOL, 0.40)
    rect_left, rect_right = rectifier.rectify(left, right)
    points = orb.detect(rect_left).points
    f, cx, cy, b = stereo.rectified_parameters(calibration)
    result = stereo.match(rect_left, rect_right, points, "ccoeff",
                          disparity_range=stereo.disparity_range(f, b, (0.25, 0.55)))
    xyz = stereo.triangulate(points, result.disparity, f, cx, cy, b)[result.valid]
    depth, z = depth_at_points(calibration, truth, xyz)
    relative = np.abs(z - depth) / depth
    assert result.valid.sum() > 200
    assert np.median(relative) < 2e-3 and np.mean(relative < 0.01) > 0.9


def test_exposure_difference_ranks_the_methods_as_the_paper(calibration, rectifier, floor, orb):
    """A right camera 25 % brighter: ccoeff and ccorr are gain-invariant, sqdiff is not (and then
    rejects its matches as weak instead of returning wrong ones)."""
    left, right, truth = render(calibration, floor, POOL, 0.40)
    rect_left, rect_right = rectifier.rectify(left, right)
    brighter = cv2.convertScaleAbs(rect_right, alpha=1.25)
    points = orb.detect(rect_left).points
    expected = plane_disparity(calibration, truth, points)
    seen = visible(points, expected, *calibration.image_size)
    share = {}
    for method in stereo.METHODS:
        result = stereo.match(rect_left, brighter, points, method,
                              disparity_range=range_for(calibration, 0.40))
        check_invariants(result, len(points))
        share[method] = result.valid[seen].mean()
        if method != "sqdiff":
            error = np.abs(result.disparity - expected)[result.valid]
            assert np.median(error) <= 0.1 and np.mean(error < 0.5) >= 0.95
    assert share["ccoeff"] >= 0.9 and share["ccorr"] >= 0.9
    assert share["sqdiff"] < 0.2
    assert (stereo.match(rect_left, brighter, points, "sqdiff").reason == stereo.WEAK).mean() > 0.5


# --- sub-pixel: known shifts --------------------------------------------------------------------

def smooth_texture(shape, sigma=1.5, seed=0):
    rng = np.random.default_rng(seed)
    noise = rng.normal(0, 1, shape).astype(np.float32)
    blurred = cv2.GaussianBlur(noise, (0, 0), sigma)
    return cv2.normalize(blurred, None, 20, 235, cv2.NORM_MINMAX).astype(np.uint8)


@pytest.mark.parametrize("shift", [20.0, 20.25, 20.5, 20.75, 33.4])
def test_subpixel_shift(shift):
    left = smooth_texture((160, 320))
    transform = np.float32([[1, 0, shift], [0, 1, 0]])
    right = cv2.warpAffine(left, transform, (320, 160),
                           flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP,
                           borderMode=cv2.BORDER_REFLECT)  # right(x) = left(x + shift): d = shift
    ys, xs = np.mgrid[20:140:10, 70:300:10]
    points = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
    for method in stereo.METHODS:
        result = stereo.match(left, right, points, method, disparity_range=(5, 60))
        check_invariants(result, len(points))
        assert result.valid.mean() > 0.9, (method, result.counts())
        error = result.disparity[result.valid] - shift
        assert np.median(np.abs(error)) < 0.06 and np.max(np.abs(error)) < 0.2, method


# --- the real Middlebury Aloe pair ----------------------------------------------------------------

def aloe_half():
    """Aloe at half size: images by area averaging, GT by 2x2 blocks whose four known values agree
    within 1 px (mean / 2; elsewhere unknown)."""
    left = read_gray(data_path("middlebury_aloe", "aloeL.jpg"))
    right = read_gray(data_path("middlebury_aloe", "aloeR.jpg"))
    gt = read_gray(data_path("middlebury_aloe", "aloeGT.png")).astype(float)
    h, w = gt.shape[0] // 2 * 2, gt.shape[1] // 2 * 2
    size = (w // 2, h // 2)
    left = cv2.resize(left[:h, :w], size, interpolation=cv2.INTER_AREA)
    right = cv2.resize(right[:h, :w], size, interpolation=cv2.INTER_AREA)
    blocks = gt[:h, :w].reshape(h // 2, 2, w // 2, 2)
    known = (blocks > 0).all(axis=(1, 3)) & (np.ptp(blocks, axis=(1, 3)) <= 1)
    return left, right, np.where(known, blocks.mean(axis=(1, 3)) / 2, 0.0)


@pytest.fixture(scope="module")
def aloe():
    left, right, gt = aloe_half()
    points = Method("orb", max_features=1000).detect(left).points
    px = np.floor(points + 0.5).astype(int)
    truth = gt[px[:, 1], px[:, 0]]
    return left, right, points[truth > 0], truth[truth > 0]


def test_middlebury_aloe_per_method(aloe):
    left, right, points, truth = aloe
    assert len(points) > 500
    for method in stereo.METHODS:
        result = stereo.match(left, right, points, method)  # whole row, as the paper
        check_invariants(result, len(points))
        error = np.abs(result.disparity - truth)[result.valid]
        # Unfiltered: the best integer match of every searched point, nothing rejected but ties.
        loose = 10.0 if method == "sqdiff" else -1.0
        raw = stereo.match(left, right, points, method, score_threshold=loose, ratio=1.0)
        raw_error = np.abs(raw.disparity - truth)[raw.valid]
        assert raw.valid.mean() > 0.9
        assert result.valid.mean() > 0.5, (method, result.counts())
        # The GT is integer at full size and sits ~0.24 px (0.12 here) below every matcher's
        # estimate, OpenCV's SGBM included: 0.3 px leaves room for that offset.
        assert np.median(error) < 0.3, method
        assert np.mean(error <= 1) > 0.8, method
        # ORB keypoints crowd onto the leaves' edges, where a window straddles two depths:
        # rejection removes most of those gross errors.
        gross, raw_gross = np.mean(error > 3), np.mean(raw_error > 3)
        assert gross < 0.5 * raw_gross and gross < 0.12, (method, gross, raw_gross)


# --- rejection ------------------------------------------------------------------------------------

def grid_points(width, height, step=20, margin=30):
    ys, xs = np.mgrid[margin:height - margin:step, margin:width - margin:step]
    return np.column_stack([xs.ravel(), ys.ravel()]).astype(float)


@pytest.mark.parametrize("method", list(stereo.METHODS))
def test_featureless_image_is_flat(method):
    image = np.full((120, 200), 128, np.uint8)
    points = grid_points(200, 120)
    result = stereo.match(image, image, points, method)
    check_invariants(result, len(points))
    assert not result.valid.any()
    assert np.all(result.reason == stereo.FLAT_TEXTURE)
    assert np.all(np.isnan(result.score))
    # Sensor noise alone (2 DN) is still flat.
    rng = np.random.default_rng(1)
    noisy = np.clip(128 + rng.normal(0, 2, image.shape), 0, 255).astype(np.uint8)
    assert (stereo.match(noisy, noisy, points, method).reason == stereo.FLAT_TEXTURE).mean() > 0.95


@pytest.mark.parametrize("method", list(stereo.METHODS))
def test_periodic_stripes_are_ambiguous(method):
    x = np.arange(320)
    row = 128 + 60 * np.sin(2 * np.pi * x / 9.0)  # vertical stripes, period 9 px
    rng = np.random.default_rng(2)
    base = np.tile(row, (100, 1))
    left = np.clip(base + rng.normal(0, 1, base.shape), 0, 255).astype(np.uint8)
    right = np.clip(np.roll(base, -30, axis=1) + rng.normal(0, 1, base.shape), 0, 255).astype(
        np.uint8)  # true disparity 30 px
    points = grid_points(320, 100, step=11)
    points = points[points[:, 0] > 90]
    result = stereo.match(left, right, points, method, disparity_range=(4, 80))
    check_invariants(result, len(points))
    assert not result.valid.any()
    assert (result.reason == stereo.AMBIGUOUS).mean() > 0.8
    assert set(result.reason_names) <= {"ambiguous", "edge_of_range"}


@pytest.mark.parametrize("method", list(stereo.METHODS))
def test_black_and_saturated_frames(method):
    textured = smooth_texture((120, 240))
    points = grid_points(240, 120)
    black, white = np.zeros_like(textured), np.full_like(textured, 255)
    for left, right, reasons in ((black, black, {"flat_texture"}),
                                 (white, white, {"flat_texture"}),
                                 (black, textured, {"flat_texture"}),
                                 (textured, black, {"weak", "edge_of_range", "ambiguous"}),
                                 (textured, white, {"weak", "edge_of_range", "ambiguous"})):
        for search in (None, (3, 60)):
            result = stereo.match(left, right, points, method, disparity_range=search)
            check_invariants(result, len(points))
            assert not result.valid.any()
            assert set(result.reason_names) <= reasons | {"border"}, result.counts()


def test_half_black_right_frame_rejects_only_the_black_half():
    left = smooth_texture((120, 300))
    right = cv2.warpAffine(left, np.float32([[1, 0, 25], [0, 1, 0]]), (300, 120),
                           flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    right[:, 150:] = 0
    points = grid_points(300, 120, step=10)
    result = stereo.match(left, right, points, "ccoeff", disparity_range=(10, 40))
    check_invariants(result, len(points))
    lit = points[:, 0] - 25 + HALF < 150
    dark = points[:, 0] - 40 - HALF >= 150
    assert result.valid[lit].mean() > 0.9
    assert not result.valid[dark].any()
    assert np.all(np.abs(result.disparity[result.valid] - 25) < 0.1)


def test_points_near_and_beyond_the_border():
    image = smooth_texture((100, 200))
    points = np.array([[HALF - 1, 50], [HALF, 50], [199 - HALF, 50], [200 - HALF, 50],
                       [100, HALF - 1], [100, 99 - HALF + 0.4], [100, 99 - HALF + 0.6],
                       [-5, 50], [250, 50], [100, -3], [100, 1e6], [-1e30, 1e30], [30, 50]])
    result = stereo.match(image, image, points, "ccoeff")
    check_invariants(result, len(points))
    border = result.reason == stereo.BORDER
    assert border.tolist() == [True, True, False, True, True, False, True, True, True, True, True,
                               True, False]
    # [HALF, 50] has its template inside but no room to search: d can only be 0.
    assert result.reason[5] != stereo.BORDER and result.reason[12] != stereo.BORDER
    # The search itself stops at the image: a right window must fit, x - d >= HALF.
    tight = stereo.match(image, image, np.array([[HALF + 2.0, 50.0]]), "ccoeff")
    assert tight.reason[0] == stereo.EDGE_OF_RANGE  # best d = 0 is the end of [0, 2]


@pytest.mark.parametrize("method", list(stereo.METHODS))
def test_range_excluding_the_truth(calibration, rectifier, floor, orb, method):
    left, right, truth = render(calibration, floor, POOL, 0.40)
    rect_left, rect_right = rectifier.rectify(left, right)
    points = orb.detect(rect_left).points
    expected = plane_disparity(calibration, truth, points)
    seen = visible(points, expected, *calibration.image_size)
    below = (int(expected.min()) - 60, int(expected.min()) - 8)  # farther than the floor
    result = stereo.match(rect_left, rect_right, points[seen], method, disparity_range=below)
    check_invariants(result, int(seen.sum()))
    assert result.valid.mean() < 0.03
    reasons = result.counts()
    assert reasons["edge_of_range"] + reasons["weak"] >= 0.9 * seen.sum()


def test_negative_disparities_are_not_positive():
    left = smooth_texture((80, 200))
    right = cv2.warpAffine(left, np.float32([[1, 0, -6.3], [0, 1, 0]]), (200, 80),
                           flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP)  # d = -6.3
    points = grid_points(200, 80, step=10, margin=25)
    result = stereo.match(left, right, points, "ccoeff", disparity_range=(-15, 15))
    check_invariants(result, len(points))
    assert (result.reason == stereo.NON_POSITIVE).mean() > 0.9


# --- triangulation, ranges, the result type -------------------------------------------------------

def test_triangulate_round_trip():
    rng = np.random.default_rng(3)
    f, cx, cy, b = 864.0, 383.5, 287.5, 0.1
    xyz = np.column_stack([rng.uniform(-0.2, 0.2, 50), rng.uniform(-0.15, 0.15, 50),
                           rng.uniform(0.2, 0.6, 50)])
    points = np.column_stack([f * xyz[:, 0] / xyz[:, 2] + cx, f * xyz[:, 1] / xyz[:, 2] + cy])
    disparity = b * f / xyz[:, 2]  # x_l - x_r with the right camera b to the right
    assert np.allclose(stereo.triangulate(points, disparity, f, cx, cy, b), xyz, atol=1e-12)
    disparity[[0, 1, 2, 3]] = [np.nan, 0.0, -2.0, np.inf]
    out = stereo.triangulate(points, disparity, f, cx, cy, b)
    assert np.all(np.isnan(out[:4])) and np.all(np.isfinite(out[4:]))
    assert stereo.triangulate(np.empty((0, 2)), [], f, cx, cy, b).shape == (0, 3)


def test_rectified_parameters_and_disparity_range(calibration):
    f, cx, cy, b = stereo.rectified_parameters(calibration)
    assert f == calibration.P1[0, 0] and cx == calibration.P1[0, 2] and cy == calibration.P1[1, 2]
    assert b == pytest.approx(calibration.baseline, rel=0.02)
    d_min, d_max = stereo.disparity_range(f, b, (0.2, 0.6), margin=0.0)
    assert (d_min, d_max) == (int(np.floor(b * f / 0.6)) - stereo.RANGE_PAD_PX,
                              int(np.ceil(b * f / 0.2)) + stereo.RANGE_PAD_PX)
    wide = stereo.disparity_range(f, b, (0.2, 0.6), margin=0.2)
    assert wide[0] < d_min and wide[1] > d_max
    assert stereo.disparity_range(f, b, (0.4, np.inf)) == (0, int(np.ceil(b * f / 0.4 * 1.1)) + 2)
    for bad in [dict(f_px=0), dict(baseline_m=-1), dict(distance_range_m=(0.5, 0.2)),
                dict(distance_range_m=(0, 1)), dict(distance_range_m=0.4),
                dict(distance_range_m=(np.nan, 1)), dict(margin=-0.1)]:
        args = dict(f_px=f, baseline_m=b, distance_range_m=(0.2, 0.6)) | bad
        with pytest.raises(RovlibError):
            stereo.disparity_range(**args)


def test_matches_are_frozen_and_read_only():
    image = smooth_texture((80, 160))
    result = stereo.match(image, image, grid_points(160, 80), "ccoeff", disparity_range=(-3, 3))
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.method = "sqdiff"
    with pytest.raises(ValueError):
        result.disparity[0] = 1.0
    assert result.method == "ccoeff" and len(result.reason_names) == len(result)
    assert set(result.counts()) == set(stereo.REASONS)
    empty = stereo.match(image, image, np.empty((0, 2)))
    assert len(empty) == 0 and empty.counts()["ok"] == 0


def test_opencv_point_layout_is_accepted():
    image = smooth_texture((80, 160))
    points = grid_points(160, 80)
    flat = stereo.match(image, image, points, disparity_range=(-3, 3))
    nested = stereo.match(image, image, points.reshape(-1, 1, 2).astype(np.float32),
                          disparity_range=(-3, 3))
    assert np.array_equal(flat.disparity, nested.disparity, equal_nan=True)


def test_bad_arguments_raise_rovlib_error():
    image = smooth_texture((60, 100))
    points = np.array([[50.0, 30.0]])
    bad_calls = {
        "method": dict(method="ssd"),
        "left_rect": dict(left_rect=image.astype(np.float32)),
        "right_rect": dict(right_rect=cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)),
        "same size": dict(right_rect=image[:, :90]),
        "points shape": dict(points=np.zeros((3, 3))),
        "finite": dict(points=np.array([[1.0, np.nan]])),
        "points": dict(points="here"),
        "window even": dict(window=14),
        "window small": dict(window=1),
        "window bool": dict(window=True),
        "window float": dict(window=15.0),
        "ratio": dict(ratio=0.0),
        "ratio > 1": dict(ratio=1.5),
        "min_separation": dict(min_separation=0),
        "min_std": dict(min_std=-1),
        "cross_check": dict(cross_check="yes"),
        "range span": dict(disparity_range=(10, 11)),
        "range finite": dict(disparity_range=(0, np.inf)),
        "range shape": dict(disparity_range=(1, 2, 3)),
        "range type": dict(disparity_range=20),
        "threshold": dict(score_threshold=1.5),
        "threshold nan": dict(score_threshold=np.nan),
        "sqdiff threshold": dict(method="sqdiff", score_threshold=-0.1),
    }
    for name, bad in bad_calls.items():
        args = dict(left_rect=image, right_rect=image, points=points) | bad
        with pytest.raises(RovlibError):
            stereo.match(**args)
    with pytest.raises(RovlibError, match="sqdiff, ccorr, ccoeff"):
        stereo.match(image, image, points, method="SAD")
    with pytest.raises(RovlibError, match="disparity"):
        stereo.triangulate(points, [1.0, 2.0], 864, 383.5, 287.5, 0.1)
    with pytest.raises(RovlibError, match="f must be positive"):
        stereo.triangulate(points, [1.0], 0, 383.5, 287.5, 0.1)
    with pytest.raises(RovlibError, match="baseline"):
        stereo.triangulate(points, [1.0], 864, 383.5, 287.5, -0.1)


# --- fuzz -----------------------------------------------------------------------------------------

def random_image(rng, shape, kind):
    if kind == "noise":
        return rng.integers(0, 256, shape, dtype=np.uint8)
    if kind == "constant":
        return np.full(shape, rng.integers(0, 256), np.uint8)
    if kind == "stripes":
        period = rng.uniform(2, 12)
        row = 128 + 100 * np.sign(np.sin(2 * np.pi * np.arange(shape[1]) / period))
        return np.tile(row, (shape[0], 1)).astype(np.uint8)
    if kind == "gradient":
        return np.tile(np.linspace(0, 255, shape[1]), (shape[0], 1)).astype(np.uint8)
    if kind == "faint":
        return (120 + rng.integers(0, 4, shape)).astype(np.uint8)
    return smooth_texture(shape, sigma=rng.uniform(0.5, 3), seed=int(rng.integers(1 << 30)))


KINDS = ("noise", "constant", "stripes", "gradient", "faint", "texture")


def test_fuzz_image_content_never_crashes_or_leaks_nan():
    rng = np.random.default_rng(2026)
    for _ in range(1000):
        shape = (int(rng.integers(1, 50)), int(rng.integers(1, 90)))
        left = random_image(rng, shape, KINDS[rng.integers(len(KINDS))])
        if rng.random() < 0.3:  # a shifted copy: real matches to be found
            right = np.roll(left, -int(rng.integers(0, 12)), axis=1)
        else:
            right = random_image(rng, shape, KINDS[rng.integers(len(KINDS))])
        n = int(rng.integers(0, 25))
        points = np.column_stack([rng.uniform(-15, shape[1] + 15, n),
                                  rng.uniform(-15, shape[0] + 15, n)])
        if rng.random() < 0.1:
            points[:, 0] *= 1e20
        method = list(stereo.METHODS)[rng.integers(3)]
        window = int(rng.choice([3, 5, 7, 9, 15, 21]))
        search = None
        if rng.random() < 0.5:
            low = int(rng.integers(-10, 40))
            search = (low, low + int(rng.integers(2, 60)))
        result = stereo.match(left, right, points, method, disparity_range=search, window=window,
                              ratio=float(rng.uniform(0.3, 1.0)),
                              min_std=float(rng.choice([0.0, 3.0])))
        check_invariants(result, n)


def test_fuzz_malformed_arguments_raise_rovlib_error_only():
    rng = np.random.default_rng(7)
    image = smooth_texture((40, 80))
    makers = [
        lambda: dict(points=np.array([[rng.uniform(0, 80), np.nan]])),
        lambda: dict(points=np.array([[np.inf, rng.uniform(0, 40)]] * int(rng.integers(1, 5)))),
        lambda: dict(points=rng.uniform(0, 40, (int(rng.integers(1, 6)), int(rng.integers(3, 5))))),
        lambda: dict(points=rng.uniform(0, 40, int(rng.integers(1, 7)) * 2 + 1)),
        lambda: dict(left_rect=image.astype(rng.choice([np.float32, np.uint16, np.int8]))),
        lambda: dict(right_rect=image[:int(rng.integers(1, 40))]),
        lambda: dict(left_rect=np.zeros((0, int(rng.integers(1, 9))), np.uint8)),
        lambda: dict(window=int(rng.integers(-3, 3)) * 2),
        lambda: dict(disparity_range=(int(rng.integers(0, 50)), np.nan)),
        lambda: dict(method=str(rng.integers(1000))),
        lambda: dict(ratio=float(rng.choice([-1, 0, 2, np.nan]))),
    ]
    for _ in range(300):
        args = dict(left_rect=image, right_rect=image, points=np.array([[40.0, 20.0]]))
        args |= makers[rng.integers(len(makers))]()
        with pytest.raises(RovlibError):
            stereo.match(**args)


def test_negative_strides_and_huge_ranges_are_handled():
    image = smooth_texture((60, 120))
    mirrored = image[:, ::-1]
    points = grid_points(120, 60, step=10, margin=15)
    result = stereo.match(mirrored, mirrored, points, "ccoeff", disparity_range=(-1e300, 1e300))
    check_invariants(result, len(points))
    loose = stereo.match(image, np.zeros_like(image), points, "sqdiff", score_threshold=1e9)
    check_invariants(loose, len(points))  # every sqdiff score is 1 against black: a tie


# --- the benchmark script -------------------------------------------------------------------------

@pytest.mark.slow
def test_benchmark_reports_every_method(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    top = Path(__file__).resolve().parents[1]
    out = tmp_path / "stereo.json"
    env = dict(os.environ, PYTHONPATH=str(top))
    subprocess.run([sys.executable, str(top / "benchmarks" / "stereo_matching.py"), "--repeats",
                    "1", "--json", str(out)], check=True, capture_output=True, env=env)
    result = json.loads(out.read_text())
    assert result["size"] == [768, 576] and result["points"] > 400
    for method in stereo.METHODS:
        for search in ("prior", "working", "row"):
            assert f"{method} {search}" in result["time_ms"]
            assert result["rendered"][f"{method} {search}"]["within_0.5px"] >= 0.95
        assert result["middlebury_half"]["methods"][method]["within_1px"] > 0.8


def test_a_per_point_range_of_two_disparities_is_border_three_are_searched():
    # ``border`` (module docstring): fewer than 3 disparities to search leave no best with two
    # neighbours for the parabola. Per-point ranges are not held to the 2 px span a single
    # range is; the right image is the left one moved 20 px left (true disparity 20)
    rng = np.random.default_rng(4)
    noise = rng.uniform(0, 255, (120, 200)).astype(np.float32)
    left = cv2.normalize(cv2.GaussianBlur(noise, (0, 0), 2.0), None, 0, 255,
                         cv2.NORM_MINMAX).astype(np.uint8)
    right = np.roll(left, -20, axis=1)
    points = np.array([[100.0, 60.0], [120.0, 50.0], [140.0, 70.0]])
    two = stereo.match(left, right, points, disparity_range=np.tile([20.0, 21.0], (3, 1)))
    assert two.reason_names == ["border"] * 3 and np.isnan(two.disparity).all()
    three = stereo.match(left, right, points, disparity_range=np.tile([19.0, 21.0], (3, 1)))
    assert three.valid.all() and np.abs(three.disparity - 20.0).max() < 0.2
