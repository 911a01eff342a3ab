"""rovlib.calibration.geometry against independent truth: closed forms at zero tilt, brute-force ray casting
with tilt, and the direct computation of Z = b f / d for eq. (7)."""

import math

import numpy as np
import pytest

from rovlib.core.errors import RovlibError
from rovlib.calibration.geometry import (Camera, critical_ratio, depth_uncertainty, design_rig,
                             footprint, frame_overlap, min_distance, mount_rotation, overlap,
                             paper_camera, paper_conclusions, stereo_overlap)

CAMERA = paper_camera()


def brute_force_overlap(camera, distance, shift_xy, tilt, measure, n=240):
    """Share of view A (pixels or footprint area) that a view shifted by shift_xy also sees.

    Casts rays through a regular grid of pixel centres of A, or samples the footprint of A
    uniformly, and projects each bottom point into B: no polygon clipping involved.
    """
    K = camera.intrinsics
    R = mount_rotation(tilt)  # body <- camera
    shift = np.array([shift_xy[0], shift_xy[1], 0.0])

    def seen_by(points, offset):
        cam = (points - offset) @ R  # rows: R^T (p - c)
        uv = cam @ K.T
        uv = uv[:, :2] / uv[:, 2:3]
        return ((cam[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= camera.width_px)
                & (uv[:, 1] >= 0) & (uv[:, 1] <= camera.height_px))

    if measure == "image":
        u, v = np.meshgrid((np.arange(n) + 0.5) * camera.width_px / n,
                           (np.arange(n) + 0.5) * camera.height_px / n)
        rays = (R @ np.linalg.solve(K, np.stack([u.ravel(), v.ravel(), np.ones(u.size)]))).T
        points = rays * (distance / rays[:, 2:3])
        return seen_by(points, shift).mean()
    rng = np.random.default_rng(1)
    corners = footprint(camera, distance, tilt)
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    xy = rng.uniform(lo, hi, size=(n * n, 2))
    points = np.column_stack([xy, np.full(len(xy), distance)])
    inside_a = seen_by(points, np.zeros(3))
    return seen_by(points[inside_a], shift).mean()


def test_zero_tilt_matches_closed_form():
    for h, b in [(0.5, 0.05), (2.0, 0.3), (1.0, 0.2)]:
        expected = max(0.0, 1 - b * CAMERA.f_px / (h * CAMERA.width_px))
        for measure in ("ground", "image"):
            assert stereo_overlap(CAMERA, h, b, measure=measure) == pytest.approx(expected, abs=1e-6)
    for h, v, rate in [(0.6, 0.5, 5), (3.0, 2.5, 5), (0.3, 0.1, 5)]:
        expected = max(0.0, 1 - (v / rate) * CAMERA.f_px / (h * CAMERA.height_px))
        for measure in ("ground", "image"):
            got = frame_overlap(CAMERA, h, v, rate, measure=measure)
            assert got == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("measure", ["ground", "image"])
@pytest.mark.parametrize("tilt_deg, shift_xy", [(30, (0.0, 0.1)), (30, (0.1, 0.0)),
                                                (50, (0.15, 0.0)), (50, (-0.15, 0.0)),
                                                (20, (0.0, 0.25))])
def test_tilted_overlap_matches_ray_casting(measure, tilt_deg, shift_xy):
    tilt = math.radians(tilt_deg)
    h = 0.5
    direction = "across" if shift_xy[0] == 0 else "along"
    shift = shift_xy[1] if direction == "across" else shift_xy[0]
    got = overlap(CAMERA, h, shift, direction, tilt, measure)
    truth = brute_force_overlap(CAMERA, h, shift_xy, tilt, measure)
    assert got == pytest.approx(truth, abs=0.01)


def test_tilt_changes_image_and_ground_shares_differently():
    # The near bottom fills more pixels: losing it forward costs more pixels than area.
    tilt = math.radians(40)
    ground = frame_overlap(CAMERA, 0.4, 0.5, 5, tilt, "ground")
    earlier_frame_pixels = frame_overlap(CAMERA, 0.4, 0.5, 5, tilt, "image")
    later_frame_pixels = overlap(CAMERA, 0.4, -0.1, "along", tilt, "image")
    assert earlier_frame_pixels < ground < later_frame_pixels


def test_limiting_cases():
    for tilt in (0.0, math.radians(35)):
        assert stereo_overlap(CAMERA, 0.4, 0.0, tilt) == pytest.approx(1.0, abs=1e-6)
        assert frame_overlap(CAMERA, 0.4, 0.0, 5, tilt) == pytest.approx(1.0, abs=1e-6)
        assert stereo_overlap(CAMERA, 0.1, 5.0, tilt) == 0.0  # baseline wider than the view


def test_monotone_in_baseline_speed_and_distance():
    tilt = math.radians(25)
    by_baseline = [stereo_overlap(CAMERA, 1.0, b, tilt) for b in np.linspace(0, 0.8, 9)]
    by_speed = [frame_overlap(CAMERA, 1.0, v, 5, tilt) for v in np.linspace(0, 3, 9)]
    by_distance = [stereo_overlap(CAMERA, h, 0.3, tilt) for h in np.linspace(0.2, 4, 9)]
    assert np.all(np.diff(by_baseline) < 0)
    assert np.all(np.diff(by_speed) < 0)
    assert np.all(np.diff(by_distance) > 0)


def test_overlap_depends_only_on_shift_over_distance():
    tilt = math.radians(20)
    assert stereo_overlap(CAMERA, 0.5, 0.1, tilt) == pytest.approx(
        stereo_overlap(CAMERA, 2.0, 0.4, tilt), abs=1e-6)


def test_critical_ratio_lands_on_the_requirement():
    tilt = math.radians(30)
    for direction in ("across", "along"):
        ratio = critical_ratio(CAMERA, direction, tilt, required=0.75)
        assert overlap(CAMERA, 1.0, ratio, direction, tilt) == pytest.approx(0.75, abs=1e-6)
    h = min_distance(CAMERA, 0.1, "along", tilt)
    assert frame_overlap(CAMERA, h, 0.5, 5, tilt) == pytest.approx(0.75, abs=1e-6)


def test_paper_conclusions_for_the_reconstructed_camera():
    c = paper_conclusions(CAMERA)
    f_px = CAMERA.f_px
    assert c.max_baseline_at_2m == pytest.approx(0.25 * 2.0 * 768 / f_px, rel=1e-5)
    assert c.max_speed_at_3m == pytest.approx(0.25 * 3.0 * 576 / f_px * 5, rel=1e-5)
    assert c.min_distance_untilted == pytest.approx(4 * 0.1 * f_px / 576, rel=1e-5)
    assert c.stereo_min_distance_fig8 == pytest.approx(4 * 0.3 * f_px / 768, rel=1e-5)
    # The paper: Fig. 8's requirement is met from 0.6 m (untilted) down to 0.2 m (tilted).
    assert c.min_distance_untilted == pytest.approx(0.6, abs=0.01)
    assert 40 < c.tilt_for_20cm_deg < 65
    assert min_distance(CAMERA, 0.1, "along", math.radians(c.tilt_for_20cm_deg)) == \
        pytest.approx(0.2, abs=1e-6)


def test_depth_uncertainty_is_the_one_pixel_disparity_error():
    # Eq. (7) against Z = b f / d evaluated directly with d one pixel smaller.
    b = 0.3
    z = np.array([0.2, 0.6, 1.0, 2.0, 5.0])
    disparity_px = b * CAMERA.f_px / z
    z_one_pixel_less = b * CAMERA.f_px / (disparity_px - 1)
    np.testing.assert_allclose(depth_uncertainty(z, b, CAMERA), z_one_pixel_less - z, rtol=1e-12)
    # Beyond the depth where disparity is one pixel, the error is unbounded.
    assert math.isinf(depth_uncertainty(1.01 * b * CAMERA.f_px, b, CAMERA))
    assert isinstance(depth_uncertainty(1.0, b, CAMERA), float)


def test_design_rig_binds_at_the_smallest_distance():
    options = design_rig(CAMERA, (0.2, 0.6), speed=0.5, rate_hz=5, tilts_deg=(0, 30, 80))
    assert [o.tilt_deg for o in options] == [0.0, 30.0]  # 80 deg sees the horizon
    untilted = options[0]
    assert untilted.max_baseline_m == pytest.approx(0.25 * 0.2 * 768 / CAMERA.f_px, rel=1e-5)
    assert untilted.min_rate_hz == pytest.approx(0.5 / (0.25 * 0.2 * 576 / CAMERA.f_px), rel=1e-5)
    assert untilted.frame_overlap_at_rate == pytest.approx(1 - 0.1 * CAMERA.f_px / (0.2 * 576),
                                                           abs=1e-6)


@pytest.mark.parametrize("call, named", [
    (lambda: stereo_overlap(CAMERA, -0.5, 0.1), "distance"),
    (lambda: frame_overlap(CAMERA, 0.0, 0.5, 5), "distance"),
    (lambda: Camera(768, 576, 0.0, 5.5e-6), "focal"),
    (lambda: Camera(768, 576, 4.75e-3, -1.0), "pixel"),
    (lambda: Camera(0, 576, 4.75e-3, 5.5e-6), "width"),
    (lambda: stereo_overlap(CAMERA, 1.0, -0.1), "baseline"),
    (lambda: frame_overlap(CAMERA, 1.0, 0.5, 0.0), "frame rate"),
    (lambda: footprint(CAMERA, 1.0, math.radians(80)), "horizon"),
    (lambda: critical_ratio(CAMERA, "across", required=1.5), "required"),
    (lambda: overlap(CAMERA, 1.0, 0.1, "sideways"), "direction"),
    (lambda: depth_uncertainty(-1.0, 0.3, CAMERA), "distance"),
    (lambda: design_rig(CAMERA, (0.6, 0.2), 0.5, 5), "reversed"),
    (lambda: stereo_overlap(CAMERA, float("nan"), 0.1), "distance"),
])
def test_bad_arguments_raise_a_clear_error(call, named):
    with pytest.raises(RovlibError, match=named):
        call()


def test_mount_rotation_is_a_rotation_with_the_documented_axes():
    for tilt in (0.0, 0.4, 1.0):
        R = mount_rotation(tilt)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
    R0 = mount_rotation(0.0)
    np.testing.assert_allclose(R0[:, 0], [0, 1, 0])   # image x -> starboard
    np.testing.assert_allclose(R0[:, 2], [0, 0, 1])   # optical axis -> down
    tilted = mount_rotation(math.radians(30))[:, 2]
    assert tilted[0] > 0  # tilted forward
