"""Laser dots in the simulator and the mono + laser odometry ("SLAM lasers" analogue) against truth
computed here: laser hit points from intersecting the beams with the known floor plane, pixels from
cv2.projectPoints, distances from the renderer's optical-axis distance, velocities from the poses."""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from rovlib.vision import motion
from rovlib.methods.laser_mono import LaserMonoOdometry
from rovlib.methods.mono import MonoOdometry
from rovlib.core.errors import RovlibError
from rovlib.core.measurements import ImuSample
from rovlib.calibration.rig import Lasers, Mount
from rovlib.control import missions
from rovlib.sim import recording
from rovlib.sim.camera import StereoCamera, simulated_calibration
from rovlib.sim.recording import Rig, build_camera
from rovlib.sim.scene import Seabed, uniform_texture

FLOOR = 2.0  # m below the surface


def pose_at(camera: StereoCamera, distance: float, roll=0.0, pitch=0.0, heading=0.3, x=0.0, y=0.0):
    """eta with the left optical axis ``distance`` from the flat floor (independent of render)."""
    eta = np.array([x, y, 0.0, roll, pitch, heading])
    (R, p), _ = camera.poses(eta)
    eta[2] = FLOOR - p[2] - distance * R[2, 2]
    return eta


def laser_truth(camera: StereoCamera, eta):
    """World points of the two dots and their distorted pixels in each camera, from scratch."""
    (R_l, p_l), (R_r, p_r) = camera.poses(eta)
    half = camera.lasers.separation_m / 2
    points = []
    for side in (-1, 1):
        origin = p_l + R_l @ np.array([side * half, 0.0, 0.0])
        t = (FLOOR - origin[2]) / R_l[2, 2]
        points.append(origin + t * R_l[:, 2])
    c = camera.calibration
    pixels = []
    for R, p, K, D in ((R_l, p_l, c.K1, c.D1), (R_r, p_r, c.K2, c.D2)):
        cam_points = (np.array(points) - p) @ R  # R^T (P - p), row-wise
        pixels.append(cv2.projectPoints(cam_points, np.zeros(3), np.zeros(3), K, D)[0][:, 0])
    return np.array(points), pixels[0], pixels[1]


def blob_centroid(image, near, threshold=200, radius=40):
    """Intensity-weighted centroid of the bright blob around pixel ``near`` (uniform floor)."""
    u, v = int(round(near[0])), int(round(near[1]))
    crop = image[v - radius:v + radius + 1, u - radius:u + radius + 1].astype(float)
    weights = np.clip(crop - threshold, 0, None)
    rows, cols = np.indices(crop.shape)
    return np.array([(weights * cols).sum() / weights.sum() + u - radius,
                     (weights * rows).sum() / weights.sum() + v - radius])


@pytest.mark.parametrize("tilt_deg", [0.0, 20.0])
def test_dots_are_rendered_where_the_beams_meet_the_floor(tilt_deg):
    seabed = Seabed(depth=FLOOR, texture=uniform_texture(0.4))
    calibration = simulated_calibration()
    camera = StereoCamera(calibration, seabed, Mount(tilt_rad=math.radians(tilt_deg)),
                          lasers=Lasers())
    for distance, roll, pitch in ((0.3, 0.0, 0.0), (0.6, 0.12, -0.05), (0.9, -0.1, 0.08)):
        eta = pose_at(camera, distance, roll, pitch)
        left, right, truth = camera.render(eta)
        points, left_px, right_px = laser_truth(camera, eta)
        assert np.allclose(truth.laser_points, points, atol=1e-9)
        assert np.allclose(truth.laser_left_px, left_px, atol=1e-6)
        for image, expected, reported in ((left, left_px, truth.laser_left_px),
                                          (right, right_px, truth.laser_right_px)):
            for pixel, told in zip(expected, reported):
                inside = 40 <= pixel[0] < image.shape[1] - 40 and 40 <= pixel[1] < image.shape[0] - 40
                if not inside:
                    continue
                assert np.allclose(told, pixel, atol=1e-6)
                assert image[int(round(pixel[1])), int(round(pixel[0]))] >= 250  # saturated core
                error = np.hypot(*(blob_centroid(image, pixel) - pixel))
                assert error < 0.5, (tilt_deg, distance, error)
        assert np.isfinite(truth.laser_left_px).all()  # both dots in the left view at these ranges


def test_without_lasers_the_render_is_unchanged_and_lasers_touch_only_the_spots():
    plain, lit = build_camera(Rig()), build_camera(Rig(lasers=True))
    assert plain.lasers is None and lit.lasers == Lasers()
    eta = pose_at(plain, 0.5, 0.05, -0.03)
    l0, r0, t0 = plain.render(eta)
    l1, r1, t1 = lit.render(eta)
    assert t0.laser_points is None and t0.laser_left_px is None and t0.laser_right_px is None
    again = build_camera(Rig()).render(eta)  # two rigs built alike render alike, byte for byte
    assert np.array_equal(again[0], l0) and np.array_equal(again[1], r0)
    for before, after, pixels in ((l0, l1, t1.laser_left_px), (r0, r1, t1.laser_right_px)):
        changed = np.argwhere(before != after)
        assert len(changed)
        near = np.min([np.hypot(changed[:, 1] - u, changed[:, 0] - v) for u, v in pixels], axis=0)
        assert near.max() < 30  # px: only around the two spots (a 4 mm spot at 0.5 m is ~7 px)
    timings = {}
    for _ in range(5):
        lit.render(eta, timings=timings)
    assert timings["lasers"] > 0  # timed as its own stage (its speed is measured, not asserted)


@pytest.fixture(scope="module")
def pool_views():
    """Rendered left images over the pool floor, flat and tilted rigs, rolled and pitched."""
    rng = np.random.default_rng(7)
    views = []
    for tilt_deg in (0.0, 20.0):
        camera = build_camera(Rig(lasers=True, tilt_rad=math.radians(tilt_deg)))
        for distance in np.linspace(0.2, 1.0, 9):
            for _ in range(2):
                roll, pitch = rng.uniform(-0.12, 0.12, 2)
                eta = pose_at(camera, distance, roll, pitch, rng.uniform(0, 2 * math.pi),
                              *rng.uniform(-3, 3, 2))
                left, _, truth = camera.render(eta)
                views.append((tilt_deg, camera, eta, left, truth))
    return views


def test_distance_from_the_dots_against_the_optical_axis_distance(pool_views):
    errors, misses = [], 0
    for tilt_deg, camera, eta, left, truth in pool_views:
        odometry = LaserMonoOdometry(camera.calibration, tilt_rad=math.radians(tilt_deg))
        dots = odometry.find_dots(odometry.rectifier.rectify_left(left))
        if not dots.ok:
            misses += 1
            continue
        errors.append(abs(dots.distance_m / truth.distance_m - 1))
    errors = np.array(errors)
    # Measured: median 0.15-0.2 %, worst ~1.3 % where bright texture touches a dot.
    assert misses <= 2 and np.median(errors) < 0.004 and errors.max() < 0.015, \
        (misses, np.median(errors), errors.max())


def test_unit_depths_are_the_floor_at_unit_axis_distance(pool_views):
    """D x unit_depths(rectified point) is the depth of the floor point, found by ray casting."""
    for tilt_deg, camera, eta, _, truth in pool_views[::5]:
        odometry = MonoOdometry(camera.calibration, tilt_rad=math.radians(tilt_deg))
        odometry.observe(ImuSample(0.0, eta[3], eta[4], 0.0))
        rectified = np.array([[x, y] for x in (-0.3, 0.0, 0.25) for y in (-0.2, 0.1, 0.3)])
        R1 = np.asarray(camera.calibration.R1)
        rays = (R1.T @ np.column_stack([rectified, np.ones(len(rectified))]).T).T  # real camera
        world = rays @ truth.left_rotation.T
        t = (FLOOR - truth.left_position[2]) / world[:, 2]
        points_real = rays * t[:, None]
        expected = (points_real @ R1.T)[:, 2]  # Z in the rectified frame
        got = truth.distance_m * odometry.unit_depths(rectified)
        assert np.allclose(got, expected, rtol=1e-9), (tilt_deg, got, expected)


def test_the_twist_is_linear_in_the_axis_distance():
    """Solving with depths D Z_unit gives (D v_unit, omega): the interaction matrix's translational
    columns scale with 1/Z (eq. 13), its rotational ones do not depend on Z."""
    rng = np.random.default_rng(3)
    n = 60
    s1 = rng.uniform(-0.4, 0.4, (n, 2))
    Z1 = 1.0 / (1.0 + 0.3 * s1[:, 0] - 0.2 * s1[:, 1])  # a tilted plane at unit axis distance
    truth = np.array([0.02, -0.15, 0.01, 0.03, -0.02, 0.05])
    dt = 0.2
    L1 = motion.interaction_matrix(s1[:, 0], s1[:, 1], Z1)
    s2 = s1 + (L1 @ truth).reshape(-1, 2) * dt + rng.normal(0, 1e-4, (n, 2))
    unit = motion.solve_velocity(s1, s2, Z1, dt, jacobian="current", robust=False)
    for D in (0.2, 0.55, 1.7):
        scaled = motion.solve_velocity(s1, s2, D * Z1, dt, jacobian="current", robust=False)
        assert np.allclose(scaled.twist[:3], D * unit.twist[:3], rtol=1e-9, atol=1e-12)
        assert np.allclose(scaled.twist[3:], unit.twist[3:], rtol=1e-9, atol=1e-12)
        robust = motion.solve_velocity(s1, s2, D * Z1, dt, Z_second=D * Z1, robust=True,
                                       rng=np.random.default_rng(0))
        unit_robust = motion.solve_velocity(s1, s2, Z1, dt, Z_second=Z1, robust=True,
                                            rng=np.random.default_rng(0))
        assert np.allclose(robust.twist[:3], D * unit_robust.twist[:3], rtol=1e-7, atol=1e-10)
        assert np.allclose(robust.twist[3:], unit_robust.twist[3:], rtol=1e-7, atol=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("tilt_deg", [0.0, 20.0])
def test_laser_mono_measures_the_camera_velocity_on_a_survey(tilt_deg):
    rig = Rig(lasers=True, tilt_rad=math.radians(tilt_deg))
    camera = build_camera(rig)
    frames = list(recording.fly(missions.scenario("survey", 0.15), duration=3.0, rig=rig,
                                camera=camera))
    odometry = LaserMonoOdometry(camera.calibration, tilt_rad=rig.tilt_rad)
    estimates = []
    for frame in frames:
        odometry.observe(ImuSample(frame.t, frame.eta[3], frame.eta[4], frame.nu[5]))
        estimates.append(odometry.process(*frame.images))
    assert not estimates[0].valid and estimates[0].reason.startswith("first frame")
    valid = np.array([e.valid for e in estimates[1:]])
    assert valid.mean() >= 0.85, [e.reason for e in estimates]
    true = np.array([recording.interval_twist(a, b) for a, b in zip(frames, frames[1:])])
    twist = np.array([e.twist for e in estimates[1:]])
    # Measured (15 intervals): |error| medians 1.2-1.9 mm/s in u, v, w (the stereo method: 2-3 mm/s
    # on the same frames) — with the true attitude and an exactly flat floor, the model's best case.
    for i, column in enumerate("uvw"):
        error = np.abs(twist[valid, i] - true[valid, i])
        assert np.median(error) < 0.004, (column, np.median(error))
    distance = np.array([e.distance_m for e in estimates])
    truth = np.array([f.distance_m for f in frames])
    ok = np.array([e.distance_valid for e in estimates])
    assert np.median(np.abs(distance[ok] / truth[ok] - 1)) < 0.005
    assert all(np.isfinite(e.twist).all() and np.isfinite(e.distance_m) for e in estimates)
    assert set(estimates[3].timings_ms) >= {"rectify", "enhance", "detect", "track", "solve",
                                            "total"}


@pytest.fixture(scope="module")
def small():
    return simulated_calibration(image_size=(160, 120), focal_px=180.0)


def test_bad_frames_give_invalid_estimates_with_reasons_and_no_nan(small):
    rng = np.random.default_rng(0)
    odometry = LaserMonoOdometry(small)
    frames = [np.zeros((120, 160), np.uint8), np.full((120, 160), 255, np.uint8),
              rng.integers(0, 256, (120, 160), dtype=np.uint8),
              rng.integers(0, 256, (120, 160), dtype=np.uint8),
              np.zeros((100, 160), np.uint8), np.zeros((120, 160), np.float32),
              rng.integers(0, 256, (120, 160, 3), dtype=np.uint8), "not an image"]
    for image in frames * 3:
        estimate = odometry.process(image)
        assert not estimate.valid and estimate.reason and estimate.reason != "ok"
        assert np.all(estimate.twist == 0) and np.isfinite(estimate.distance_m)
        assert np.isfinite(estimate.altitude_m) and np.isfinite(estimate.timings_ms["total"])
    assert "calibration is for 160x120" in odometry.process(np.zeros((100, 160), np.uint8)).reason


def test_without_dots_there_is_no_distance_and_no_velocity():
    rig = Rig(lasers=False)
    camera = build_camera(rig)
    frames = list(recording.fly(missions.scenario("survey", 0.15), duration=0.6, rig=rig,
                                camera=camera))
    odometry = LaserMonoOdometry(camera.calibration)
    for estimate in [odometry.process(*frame.images) for frame in frames][1:]:
        assert not estimate.distance_valid and not estimate.valid
        assert "laser dot" in estimate.reason and estimate.n_tracked > 50  # tracking was fine
        assert np.all(estimate.twist == 0) and estimate.distance_m == 0.0


def test_mono_alone_has_no_scale_and_parameters_are_checked(small):
    mono = MonoOdometry(small)
    texture = cv2.GaussianBlur(np.random.default_rng(1).integers(0, 256, (120, 160), np.uint8),
                               (0, 0), 1.0)
    mono.process(texture)
    estimate = mono.process(np.roll(texture, 2, axis=1))
    assert not estimate.valid and "no scale source" in estimate.reason
    with pytest.raises(RovlibError, match="tilt_rad"):
        MonoOdometry(small, tilt_rad=2.0)
    with pytest.raises(RovlibError, match="separation_m"):
        LaserMonoOdometry(small, separation_m=0.0)
    with pytest.raises(RovlibError, match="roll and pitch"):
        mono.observe(SimpleNamespace(roll=0.1))
    with pytest.raises(RovlibError, match="finite"):
        mono.observe(SimpleNamespace(roll=math.nan, pitch=0.0))
    with pytest.raises(RovlibError, match="lasers"):
        StereoCamera(small, Seabed(), lasers="yes")
    with pytest.raises(RovlibError, match="spot_radius_m"):
        Lasers(spot_radius_m=-1.0)
