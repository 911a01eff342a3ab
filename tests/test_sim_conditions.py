"""The simulated conditions of the operating envelope (rovlib.sim.conditions) against truth
computed here: renders at other instants, the model's own formula at known pixels, the file's
numbers, image statistics, and the vehicle's physics."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from rovlib.calibration import formats as calibration_io
from rovlib.core import kinematics
from rovlib.live import loop, loop_settings, piloting
from rovlib.calibration.rectification import rotation_angle_deg
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.control import missions
from rovlib.sim import conditions, recording
from rovlib.sim.autopilot import Autopilot
from rovlib.sim.optics import CLEAR_WATER, POOL
from rovlib.sim.camera import StereoCamera
from rovlib.sim.scene import Box, Seabed, uniform_texture
from rovlib.sim.vehicle import PARAMETER_SETS, Vehicle
from rovlib.live.sources import SimulatedSource

ETA = np.array([0.3, -0.2, 1.6, 0.01, -0.02, 0.2])   # left camera ~0.4 m above the pool floor
NU = np.array([0.25, 0.02, 0.0, 0.0, 0.0, 0.6])       # surge and a brisk turn


@pytest.fixture(scope="module")
def pool():
    return recording.build_camera(recording.Rig(), seed=0)


def noise(seed: int = 7) -> np.random.Generator:
    """The same noise draws for renders that are compared pixel for pixel."""
    return np.random.default_rng(seed)


def camera_with(pool, **changes) -> StereoCamera:
    """The pool rig (same calibration, floor, mount) with other optics or timing."""
    options = dict(calibration=pool.calibration, seabed=pool.seabed, mount=pool.mount,
                   optics=pool.optics, seed=0)
    options.update(changes)
    return StereoCamera(**options)


# --- registry ----------------------------------------------------------------------------------

def test_names_compose_and_bad_names_list_the_known_ones(capsys):
    assert conditions.NAMES[0] == "pool"
    both = conditions.condition("relief+blur-10ms")
    assert both.exposure_s == 0.01 and both.floor is not None
    assert conditions.condition(both) is both
    with pytest.raises(RovlibError, match=r"unknown condition 'murky'; known: pool, relief, "
                                          r"turbid, lamps, blur-5ms") as error:
        conditions.condition("pool+murky")
    assert "\n" not in str(error.value)
    for clash, what in (("blur-5ms+blur-10ms", "exposure_s"), ("relief+relief", "obstacles")):
        with pytest.raises(RovlibError, match=what):
            recording.build_camera(recording.Rig(condition=clash))
    assert main(["simulate", "--scenario", "survey", "--out", "x", "--condition", "fog"]) == 2
    assert "unknown condition 'fog'; known: pool" in capsys.readouterr().err
    assert conditions.CONDITIONS["chessboard-calibration"].calibration \
        is conditions.chessboard_calibration


def test_pool_is_the_default(pool):
    same = recording.build_camera(recording.Rig(condition="pool"), seed=0)
    first, second = pool.render(ETA, rng=noise()), same.render(ETA, nu=NU, rng=noise())
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])
    assert pool.reported_calibration is pool.calibration and not pool.timed


def test_envelope_scenarios_hold_a_cell_and_step_the_heading():
    cell = missions.scenario("envelope", 0.3, distance=0.2)
    assert cell.setpoints(12.0) == missions.Setpoints(0.0, 0.3, 0.2)
    yaw = missions.envelope(0.6, 0.1, fast_yaw=True)
    headings = [math.degrees(yaw.setpoints(t).heading_rad) for t in (1, 7, 13, 19, 25)]
    assert headings == pytest.approx([0, 90, 0, -90, 0]) and yaw.name == "envelope-yaw"
    with pytest.raises(RovlibError, match="own distance profile"):
        missions.scenario("survey", distance=0.3)


# --- timing: trigger skew and exposure ------------------------------------------------------------

def test_advance_is_the_screw_motion_and_close_to_the_physics():
    # A constant surge u and yaw rate r: a circle of radius u / r, in closed form.
    eta0 = np.array([1.0, 2.0, 1.5, 0.0, 0.0, 0.4])
    u, r, dt = 0.3, 0.9, 0.7
    expected = [1.0 + u / r * (math.sin(0.4 + r * dt) - math.sin(0.4)),
                2.0 - u / r * (math.cos(0.4 + r * dt) - math.cos(0.4)), 1.5, 0, 0, 0.4 + r * dt]
    assert kinematics.advance(eta0, [u, 0, 0, 0, 0, r], dt) == pytest.approx(expected, abs=1e-12)
    # The vehicle itself, 20 ms on, in a heading step (its largest accelerations): the
    # constant-twist pose is within 0.1 mm and 0.05 deg of the integrated one.
    vehicle = Vehicle(PARAMETER_SETS["videoray"], dt=recording.PHYSICS_DT_S,
                      eta0=np.array([0, 0, 1.5, 0, 0, 0.0]), nu0=np.array([0.2, 0, 0, 0, 0, 0.5]))
    demands = Autopilot().demands(missions.Setpoints(math.radians(90), 0.3, 0.4), 0.0, 0.5, 0.2,
                                  0.5, 0.0, 0.2)
    commands = vehicle.layout.mix(surge=demands[0], yaw=demands[1], heave=demands[2])
    eta, nu = vehicle.eta.copy(), vehicle.nu.copy()
    for _ in range(2):
        vehicle.step(commands, kind="commands")
    predicted = kinematics.advance(eta, nu, 2 * recording.PHYSICS_DT_S)
    assert np.abs(predicted[:3] - vehicle.eta[:3]).max() < 1e-4
    assert np.degrees(np.abs(predicted[3:] - vehicle.eta[3:])).max() < 0.05


def test_skewed_right_image_is_the_render_at_the_later_instant(pool):
    # A fixed gain: auto exposure would set the pair's gain from the left image, which the
    # reference renders at the later pose too.
    fixed = dataclasses.replace(POOL, auto_exposure=False, gain=1.4)
    late = camera_with(pool, optics=fixed, trigger_skew_s=0.02)
    left, right, truth = late.render(ETA, nu=NU, rng=noise())
    synchronised = camera_with(pool, optics=fixed)
    ref_left, _, ref_truth = synchronised.render(ETA, rng=noise())
    later = kinematics.advance(ETA, NU, 0.02)
    _, ref_right, later_truth = synchronised.render(later, rng=noise())
    assert np.array_equal(left, ref_left) and np.array_equal(right, ref_right)
    assert np.array_equal(truth.right_position, later_truth.right_position)
    assert np.array_equal(truth.left_position, ref_truth.left_position)  # truth: the left camera
    assert truth.trigger_skew_s == 0.02
    with pytest.raises(RovlibError, match="body twist"):
        late.render(ETA)
    with pytest.raises(RovlibError, match="twist"):
        SimulatedSource(late, lambda: ETA)
    frame = SimulatedSource(late, lambda: ETA, twist=lambda: NU).read()
    assert frame.skew_s == pytest.approx(0.02) and frame.synchronised


def test_motion_blur_is_the_mean_of_renders_over_the_exposure(pool):
    """Against independent truth: the mean of 32 renders at instants spread over the exposure."""
    exposure, samples = 0.02, 32
    eta = ETA.copy()
    eta[2] += 0.1  # 0.3 m: ~0.25 m/s and 0.6 rad/s move the image by 15 px in 20 ms
    sharp = camera_with(pool, optics=CLEAR_WATER)
    blurred = camera_with(pool, optics=CLEAR_WATER, exposure_s=exposure)
    image = blurred.render(eta, nu=NU)[0].astype(float)
    truth = np.mean([sharp.render(kinematics.advance(eta, NU, exposure * ((k + 0.5) / samples
                                                                          - 0.5)))[0]
                     for k in range(samples)], axis=0)
    still = sharp.render(eta)[0].astype(float)
    inner = (slice(40, -40), slice(40, -40))  # away from the replicated border
    error = np.abs(image - truth)[inner].mean()
    effect = np.abs(still - truth)[inner].mean()
    assert effect > 8 and error < 0.15 * effect, (error, effect)
    # It follows the motion, not a fixed kernel: a turn blurs the corners more than the
    # centre (turn about the optical axis only).
    spin = camera_with(pool, optics=CLEAR_WATER, exposure_s=exposure).render(
        eta, nu=[0, 0, 0, 0, 0, 1.0])[0].astype(float)
    loss = np.abs(spin - still)
    assert loss[:100, :100].mean() > 3 * loss[238:338, 334:434].mean()
    assert blurred.render(eta, nu=NU)[2].distance_m == sharp.render(eta)[2].distance_m


# --- calibration conditions -------------------------------------------------------------------

def test_wrong_calibrations_differ_by_exactly_what_was_asked(pool, tmp_path):
    true = pool.calibration
    cameras = {name: recording.build_camera(recording.Rig(condition=name), seed=0)
               for name in ("wrong-focal", "wrong-baseline", "wrong-rotation")}
    image = pool.render(ETA, rng=noise())[0]
    for name, camera in cameras.items():
        assert np.array_equal(camera.render(ETA, rng=noise())[0], image)  # the true rig's
        assert camera.calibration is not camera.reported_calibration
    focal = cameras["wrong-focal"].reported_calibration
    for K, K_true in ((focal.K1, true.K1), (focal.K2, true.K2)):
        assert K[0, 0] / K_true[0, 0] == pytest.approx(1.005, abs=1e-12)
        assert K[1, 1] / K_true[1, 1] == pytest.approx(1.005, abs=1e-12)
        assert np.array_equal(K[:, 2], K_true[:, 2]) and K[0, 1] == 0
    assert np.array_equal(focal.T, true.T) and np.array_equal(focal.R, true.R)
    base = cameras["wrong-baseline"].reported_calibration
    assert base.baseline / true.baseline == pytest.approx(1.005, abs=1e-12)
    assert np.allclose(base.T / np.linalg.norm(base.T), true.T / np.linalg.norm(true.T))
    assert np.array_equal(base.K1, true.K1) and np.array_equal(base.R, true.R)
    turned = cameras["wrong-rotation"].reported_calibration
    extra = turned.R @ true.R.T
    assert rotation_angle_deg(extra) == pytest.approx(0.1, abs=1e-9)
    axis = cv2.Rodrigues(extra)[0].ravel()
    assert abs(axis[1]) == pytest.approx(np.linalg.norm(axis), rel=1e-9)  # about y
    assert np.array_equal(turned.T, true.T)
    # rectification redone on the wrong numbers: rectified focal and baseline follow
    assert focal.P1[0, 0] / true.P1[0, 0] == pytest.approx(1.005, rel=2e-3)
    assert -base.P2[0, 3] / base.P2[0, 0] == pytest.approx(1.005 * true.baseline, rel=1e-9)
    # the recording carries the wrong file, the truth stays the left camera's
    assert main(["simulate", "--scenario", "envelope", "--distance", "0.3", "--duration", "0.2",
                 "--out", str(tmp_path / "rec"), "--condition", "wrong-baseline"]) == 0
    written = calibration_io.load(tmp_path / "rec" / "calib.yaml")
    assert written.baseline == pytest.approx(base.baseline, rel=1e-12)
    assert recording.read_truth(tmp_path / "rec" / "truth.csv")["distance_m"][0] == \
        pytest.approx(0.3, abs=2e-3)


@pytest.mark.slow
def test_chessboard_calibration_is_calibrates_result_not_the_truth(pool):
    true = pool.calibration
    found = conditions.chessboard_calibration(true, seed=0, pairs=6)
    assert 0.05 < found.rms < 0.5  # a real fit, not the exact rig (rms 0)
    assert found.K1[0, 0] != true.K1[0, 0]
    assert abs(found.K1[0, 0] / true.K1[0, 0] - 1) < 0.01
    assert abs(found.baseline / true.baseline - 1) < 0.01
    assert rotation_angle_deg(found.R @ np.asarray(true.R).T) < 1.0


# --- light and floors -------------------------------------------------------------------------

def test_lamps_light_the_bottom_as_the_model_says(pool):
    """Night-dive lamps, cos^4 vignetting: the image at known pixels is the model's value."""
    albedo, c = 0.5, POOL.attenuation_per_m
    optics = conditions.condition("lamps").optics(POOL)
    optics = dataclasses.replace(optics, blur_px=0.0, forward_scatter_px_per_m=0.0, noise_dn=0.0,
                                 auto_exposure=False, gain=1.5)
    floor = Seabed(depth=2.0, texture=uniform_texture(albedo, 256))
    camera = camera_with(pool, seabed=floor, optics=optics)
    eta = np.array([0.4, 0.7, 1.65, 0.03, -0.02, 1.1])
    image = camera.render(eta)[0].astype(np.float32)
    (R, p), _ = camera.poses(eta)
    K, D = np.asarray(camera.calibration.K1), np.asarray(camera.calibration.D1)
    rng = np.random.default_rng(3)
    px = np.column_stack([rng.uniform(8, 760, 300), rng.uniform(8, 568, 300)])
    xy = cv2.undistortPoints(px.reshape(-1, 1, 2), K, D).reshape(-1, 2)
    rays = np.column_stack([xy, np.ones(len(xy))]) @ R.T
    points = p + rays * ((2.0 - p[2]) / rays[:, 2])[:, None]
    r = np.linalg.norm(points - p, axis=1)
    R_nb = kinematics.rotation_matrix(*eta[3:])
    irradiance = np.full(len(px), optics.ambient)
    for lamp in optics.lamps:
        ray = points - (eta[:3] + R_nb @ np.array(lamp.position_m))
        d = np.linalg.norm(ray, axis=1)
        cos_beam = np.maximum(ray @ (R_nb @ np.array(lamp.direction)) / d, 0)
        irradiance += lamp.power * cos_beam ** lamp.beam_exponent * (ray[:, 2] / d) \
            * np.exp(-c * d) / d ** 2
    vignetting = (1 + (xy ** 2).sum(axis=1)) ** -2  # cos^4 of the angle off the axis
    expected = 255 * 1.5 * vignetting * (albedo * irradiance * np.exp(-c * r)
                                         + optics.backscatter * (1 - np.exp(-c * r)))
    values = cv2.remap(image, px[:, 0].astype(np.float32).reshape(-1, 1),
                       px[:, 1].astype(np.float32).reshape(-1, 1), cv2.INTER_LINEAR).ravel()
    assert np.abs(values - expected).max() < 1.5
    assert expected.max() > 2.5 * np.median(expected)  # the hot spots are there to be checked


def test_sand_is_featureless_and_tiles_show_their_grout(pool):
    eta = np.array([0.3, -0.2, 1.6, 0.0, 0.0, 0.0])
    orb = cv2.ORB_create(1000)
    pool_image = pool.render(eta)[0]
    sand = recording.build_camera(recording.Rig(condition="sand"), seed=0).render(eta)[0]

    def contrast(image):  # texture: the image minus its own smooth shading
        image = image.astype(np.float32)
        return float((image - cv2.GaussianBlur(image, (0, 0), 8)).std())

    assert contrast(sand) < 0.35 * contrast(pool_image)
    assert len(orb.detect(sand, None)) < 0.1 * len(orb.detect(pool_image, None))
    tiles = recording.build_camera(recording.Rig(condition="tiles"), seed=0)
    image, _, truth = tiles.render(eta)
    (R, p), _ = tiles.poses(eta)
    # the grout's centre lines x = k 12.5 cm (north) and y = k 12.5 cm (east), 0.25 mm in from
    # the texel grid, against the tiles' middles, projected through the lens
    grid = np.arange(-2, 5) * 0.125
    along = np.linspace(-0.3, 0.3, 241)
    grout = [np.column_stack([np.full_like(along, g + 0.00025), along + p[1],
                              np.full_like(along, 2.0)]) for g in grid]
    middle = [np.column_stack([np.full_like(along, g + 0.0625), along + p[1],
                               np.full_like(along, 2.0)]) for g in grid]

    def mean_at(points):
        P = (np.vstack(points) - p) @ R
        px = cv2.projectPoints(P.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                               tiles.calibration.K1, tiles.calibration.D1)[0].reshape(-1, 2)
        inside = (px[:, 0] > 10) & (px[:, 0] < 758) & (px[:, 1] > 10) & (px[:, 1] < 566)
        assert inside.sum() > 200
        return image[np.round(px[inside, 1]).astype(int), np.round(px[inside, 0]).astype(int)]

    assert mean_at(grout).mean() < mean_at(middle).mean() - 25


def test_relief_has_obstacles_under_the_camera(pool):
    camera = recording.build_camera(recording.Rig(condition="relief"), seed=0)
    box = next(o for o in camera.seabed.obstacles if isinstance(o, Box) and o.x > 1)
    eta = np.array([box.x, box.y, 0.0, 0.0, 0.0, 0.0])
    eta[2] = 2.0 - box.height - 0.3
    _, _, truth = camera.render(eta)
    assert truth.distance_m == pytest.approx(
        recording.axis_distance(camera, eta), abs=1e-6)
    depth = truth.depth[np.isfinite(truth.depth)]
    assert np.ptp(depth) > 0.8 * box.height  # the box's top and the floor around it
    jumps = np.abs(np.diff(truth.depth, axis=1))
    assert np.nanmax(jumps) > 0.1 * box.height  # a wall: a depth step between neighbours


# --- the closed loop ----------------------------------------------------------------------------

def test_closed_loop_flies_a_condition_with_its_calibration_and_skew(monkeypatch):
    given, frames = [], []
    method = piloting.vision_method

    def spy(settings, calibration, mount):
        given.append(calibration)
        return method(settings, calibration, mount)

    monkeypatch.setattr(piloting, "vision_method", spy)
    rig = recording.Rig(condition="wrong-baseline+skew-10ms")
    log = loop.run(missions.envelope(0.3, 0.2), duration=0.4, settings=loop_settings.LoopSettings(rig=rig),
                   on_loop=lambda row, frame, pilot: frames.append(frame))
    assert frames[-1].skew_s == pytest.approx(0.01) and len(log) == 3
    true = recording.build_camera(recording.Rig(), 0).calibration
    assert given[0].baseline == pytest.approx(1.005 * true.baseline, rel=1e-12)
