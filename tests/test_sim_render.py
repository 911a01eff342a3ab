"""rovlib.sim.scene and rovlib.sim.camera against truth computed here, independently of the renderer.

Poses are rebuilt from Fossen's R_zyx and the mount; bottom points come from intersecting
undistorted rays with the known plane; the expected disparity is b f / Z of the rectified rig;
image motion is measured by tracking features, not taken from the renderer.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from rovlib.calibration import formats as calibration_io
from rovlib.core.errors import RovlibError
from rovlib.calibration.geometry import mount_rotation
from rovlib.calibration.rig import Mount
from rovlib.sim.optics import CLEAR_WATER, POOL, TURBID, Lamp, Optics
from rovlib.sim.camera import StereoCamera, camera_twist, simulated_calibration
from rovlib.sim.scene import Box, Marker, Rock, Seabed, euvp_texture, uniform_texture

DEPTH = 3.0  # pool floor, metres below the surface
UNDISTORT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


# --- independent reference geometry --------------------------------------------------------------

def rzyx(phi, theta, psi):
    rx = np.array([[1, 0, 0], [0, math.cos(phi), -math.sin(phi)], [0, math.sin(phi), math.cos(phi)]])
    ry = np.array([[math.cos(theta), 0, math.sin(theta)], [0, 1, 0],
                   [-math.sin(theta), 0, math.cos(theta)]])
    rz = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
    return rz @ ry @ rx


def tzyx(phi, theta):
    return np.array([[1, math.sin(phi) * math.tan(theta), math.cos(phi) * math.tan(theta)],
                     [0, math.cos(phi), -math.sin(phi)],
                     [0, math.sin(phi) / math.cos(theta), math.cos(phi) / math.cos(theta)]])


def step(eta, nu, dt):
    """Euler step of Fossen's kinematics, eta_dot = J(eta) nu."""
    out = np.array(eta, float)
    out[:3] += rzyx(*eta[3:]) @ nu[:3] * dt
    out[3:] += tzyx(eta[3], eta[4]) @ nu[3:] * dt
    return out


def left_pose(eta, mount):
    R_nb = rzyx(*eta[3:])
    return R_nb @ mount_rotation(mount.tilt_rad), np.asarray(eta[:3]) + R_nb @ np.array(
        mount.left_position_m)


def eta_at(distance, mount, attitude=(0.0, 0.0, 0.0), xy=(0.3, -0.2)):
    """Vehicle pose whose left camera is ``distance`` above the flat floor."""
    eta = np.array([*xy, 0.0, *attitude])
    _, position = left_pose(eta, mount)
    eta[2] = DEPTH - distance - position[2]
    return eta


def undistort(px, K, D):
    return cv2.undistortPoints(np.asarray(px, np.float64).reshape(-1, 1, 2), K, D,
                               criteria=UNDISTORT).reshape(-1, 2)


def floor_points(px, K, D, rotation, position):
    """Where raw pixels' rays meet the floor z = DEPTH: world points and depth Z."""
    x = undistort(px, K, D)
    rays = np.column_stack([x, np.ones(len(x))]) @ rotation.T
    z = (DEPTH - position[2]) / rays[:, 2]
    return position + rays * z[:, None], z


def project(points, K, D, rotation, position):
    rvec = cv2.Rodrigues(rotation.T)[0]
    tvec = -rotation.T @ position
    return cv2.projectPoints(np.asarray(points, np.float64), rvec, tvec, K, D)[0].reshape(-1, 2)


def first_hit(bed, position, rays, step=1e-3):
    """t of each ray position + t rays (N x 3) at its first meeting with the float64 bottom
    ``bed.depth_at``: marched in ``step`` deep steps from above the highest top, then bisected
    30 times within the step that ends below the bottom."""
    def below(t):
        points = position + rays * t[:, None]
        return points[:, 2] - bed.depth_at(points[:, 0], points[:, 1])

    low = np.full(len(rays), np.nan)
    t = (bed.shallowest - 1e-3 - position[2]) / rays[:, 2]  # each ray from above the highest top
    for _ in range(1000):  # march: the first step that ends below the bottom
        first = np.isnan(low) & (below(t + step) >= 0)
        low[first] = t[first]
        t = t + step
        if not np.isnan(low).any():
            break
    assert not np.isnan(low).any()
    high = low + step
    for _ in range(30):  # bisection within it
        middle = 0.5 * (low + high)
        above = below(middle) < 0
        low, high = np.where(above, middle, low), np.where(above, high, middle)
    return 0.5 * (low + high)


# --- fixtures --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def calibration():
    return simulated_calibration()


@pytest.fixture(scope="module")
def floor():
    return Seabed(depth=DEPTH)


# --- calibration, scene ----------------------------------------------------------------------

def test_simulated_calibration_is_consistent(calibration, tmp_path):
    c = calibration
    assert c.image_size == (768, 576)
    assert c.K1[0, 0] == pytest.approx(864, abs=1)
    assert c.baseline == pytest.approx(0.10, rel=1e-3)
    assert c.D1[0, 0] < 0 and c.D2[0, 0] < 0  # barrel
    # E, F agree with R, T: x_r^T E x_l = 0 for a point seen by both cameras.
    point = np.array([0.03, -0.02, 0.5])
    right = c.R @ point + c.T.ravel()
    x_l, x_r = point / point[2], right / right[2]
    assert abs(x_r @ c.E @ x_l) < 1e-12
    p_l, p_r = c.K1 @ x_l, c.K2 @ x_r
    assert abs(p_r @ c.F @ p_l) < 1e-9
    c.save(tmp_path / "calib.yaml")
    loaded = calibration_io.load(tmp_path / "calib.yaml")
    assert np.allclose(loaded.P2, c.P2) and loaded.image_size == c.image_size


def test_texture_is_real_seamless_and_not_periodic_within_a_view():
    texture = euvp_texture()
    albedo = texture.albedo
    assert albedo.dtype == np.float32 and 0 <= albedo.min() and albedo.max() <= 1
    assert texture.period_m[0] > 1.5 and texture.period_m[1] > 1.5  # > 2x the 0.53 m view at 0.6 m
    # Texel (row, col) sits at world (row, col) x texel_m and repeats with the period.
    assert texture.albedo_at(7 * texture.texel_m, 11 * texture.texel_m) == pytest.approx(
        albedo[7, 11], abs=1e-6)
    assert texture.albedo_at(7 * texture.texel_m + texture.period_m[0], -texture.period_m[1]
                             + 11 * texture.texel_m) == pytest.approx(albedo[7, 11], abs=1e-6)
    # Seamless: the wrap-around step is like any other step between neighbouring texels.
    inner = np.abs(np.diff(albedo, axis=1)).mean()
    assert np.abs(albedo[:, 0] - albedo[:, -1]).mean() < 1.3 * inner
    # Plenty of real texture for ORB in a 0.53 x 0.40 m view (1060 x 800 texels).
    view = (albedo[:800, :1060] * 255).astype(np.uint8)
    assert len(cv2.ORB_create(2000).detect(view)) > 1000
    # No repeat inside the view: the patch's best match elsewhere in the view is poor.
    patch = view[300:364, 400:464]
    scores = cv2.matchTemplate(view, patch, cv2.TM_CCOEFF_NORMED)
    scores[300 - 32:300 + 33, 400 - 32:400 + 33] = -1
    assert scores.max() < 0.6


def test_seabed_heights_and_validation():
    bed = Seabed(depth=3.0, relief_amplitude=0.05, relief_wavelength=0.8,
                 obstacles=(Rock(1.0, 1.0, radius=0.1, height=0.08),
                            Box(-1.0, 0.5, length=0.4, width=0.2, height=0.1)), seed=2)
    assert Seabed(depth=3.0).depth_at(5.0, -7.0) == pytest.approx(3.0)
    relief = bed.depth_at(np.linspace(-3, 3, 200), np.linspace(2, -1, 200)) - 3.0
    assert 0.01 < np.abs(relief).max() <= 0.05 + 1e-9
    assert bed.depth_at(1.0, 1.0) < bed.depth_at(1.0, 1.15) - 0.05  # the rock stands 8 cm proud
    assert bed.depth_at(-1.0, 0.5) < bed.depth_at(-1.0, 0.8) - 0.08
    for bad, match in ((dict(depth=-1.0), "depth"), (dict(relief_amplitude=-0.1), "relief"),
                       (dict(obstacles=(Rock(0, 0, 0.1, 5.0),)), "surface"),
                       (dict(obstacles=("rock",)), "obstacles")):
        with pytest.raises(RovlibError, match=match):
            Seabed(**bad)
    with pytest.raises(RovlibError, match="radius"):
        Rock(0, 0, radius=0, height=0.1)


# --- geometry ------------------------------------------------------------------------------

def _disparity(left, right, u, v, guess, size):
    """Sub-pixel disparity by 1-D Lucas-Kanade along the row, and the patches' correlation."""
    template = cv2.getRectSubPix(left, size, (float(u), float(v)), patchType=cv2.CV_32F)
    d = guess
    for _ in range(20):
        patch = cv2.getRectSubPix(right, (size[0] + 2, size[1]), (float(u - d), float(v)),
                                  patchType=cv2.CV_32F)
        gradient = (patch[:, 2:] - patch[:, :-2]) / 2
        residual = patch[:, 1:-1] - template
        change = float((gradient * residual).sum() / (gradient * gradient).sum())
        d += change
        if abs(change) < 1e-4:
            break
    return d, np.corrcoef(patch[:, 1:-1].ravel(), template.ravel())[0, 1]


@pytest.mark.parametrize("tilt_deg, distance, attitude, patch", [
    (0.0, 0.40, (0.0, 0.0, 0.3), (21, 21)),
    (15.0, 0.35, (0.03, 0.02, -0.5), (31, 7)),
    (0.0, 1.2, (0.0, 0.0, 0.0), (21, 21)),  # far: sampled from a coarser texture level
])
def test_rectified_disparity_is_bf_over_z(calibration, floor, tilt_deg, distance, attitude, patch):
    c = calibration
    mount = Mount(tilt_rad=math.radians(tilt_deg))
    rig = StereoCamera(c, floor, mount, CLEAR_WATER)
    eta = eta_at(distance, mount, attitude)
    left, right, truth = rig.render(eta)
    rect_left, rect_right = c.rectifier().rectify(left, right)
    f, cx, cy = c.P1[0, 0], c.P1[0, 2], c.P1[1, 2]
    b = -c.P2[0, 3] / c.P2[0, 0]
    rotation, position = left_pose(eta, mount)
    normal = c.R1 @ rotation[2]  # floor normal (world down) in the rectified left frame
    errors = []
    for v in range(50, 530, 30):
        for u in range(50, 720, 30):
            expected = f * b * (normal @ [(u - cx) / f, (v - cy) / f, 1.0]) / (DEPTH - position[2])
            if not 40 < u - expected < 728:
                continue
            measured, correlation = _disparity(rect_left, rect_right, u, v,
                                               round(expected) + 0.4, patch)
            if correlation > 0.9:
                errors.append(measured - expected)
    errors = np.abs(errors)
    assert len(errors) > 150
    assert errors.max() < 0.25
    assert np.sqrt(np.mean(errors**2)) < 0.08
    assert truth.distance_m == pytest.approx(
        distance / (math.cos(attitude[0]) * math.cos(attitude[1] + math.radians(tilt_deg))),
        rel=2e-3)


@pytest.mark.parametrize("optics", [CLEAR_WATER, POOL], ids=["clear", "pool"])
def test_image_motion_matches_the_twist(calibration, floor, optics):
    c = calibration
    mount = Mount(tilt_rad=math.radians(10), left_position_m=(0.2, -0.05, 0.1))
    rig = StereoCamera(c, floor, mount, optics, seed=3)
    eta0 = np.array([0.5, -0.2, 2.45, 0.03, -0.02, 0.4])
    nu = np.array([0.25, 0.05, 0.03, 0.02, -0.03, 0.15])
    dt = 0.02
    eta1 = step(eta0, nu, dt)
    first, _, truth0 = rig.render(eta0)
    second, _, truth1 = rig.render(eta1)
    r0, p0 = left_pose(eta0, mount)
    r1, p1 = left_pose(eta1, mount)
    assert np.allclose(truth0.left_rotation, r0) and np.allclose(truth0.left_position, p0)
    assert np.allclose(truth1.left_rotation, r1) and np.allclose(truth1.left_position, p1)

    corners = cv2.goodFeaturesToTrack(first, 400, 0.01, 15, blockSize=7)
    lk = dict(winSize=(21, 21), maxLevel=3,
              criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
    tracked, status, _ = cv2.calcOpticalFlowPyrLK(first, second, corners, None, **lk)
    back, _, _ = cv2.calcOpticalFlowPyrLK(second, first, tracked, None, **lk)
    good = (status.ravel() == 1) & (np.linalg.norm(back - corners, axis=2).ravel() < 0.1)
    assert good.sum() > 200
    start, end = corners[good].reshape(-1, 2), tracked[good].reshape(-1, 2)
    x0, x1 = undistort(start, c.K1, c.D1), undistort(end, c.K1, c.D1)
    f = c.K1[0, 0]
    flow = np.linalg.norm(x1 - x0, axis=1) * f
    assert np.median(flow) > 5  # a real motion, several pixels

    # (a) The floor points under the features, projected into the second camera.
    points, z = floor_points(start, c.K1, c.D1, r0, p0)
    in_second = (points - p1) @ r1
    predicted = in_second[:, :2] / in_second[:, 2:3]
    assert np.median(np.linalg.norm(predicted - x1, axis=1) * f) < 0.1

    # (b) First-order prediction from the camera twist: point interaction matrix (eq. 13 with its
    # erratum corrected: docs/design.md, § Errata), Z from the known floor.
    twist = camera_twist(nu, mount)
    v, w = twist.v, twist.omega
    x, y = x0[:, 0], x0[:, 1]
    xdot = -v[0] / z + x * v[2] / z + x * y * w[0] - (1 + x**2) * w[1] + y * w[2]
    ydot = -v[1] / z + y * v[2] / z + (1 + y**2) * w[0] - x * y * w[1] - x * w[2]
    predicted = x0 + np.column_stack([xdot, ydot]) * dt
    assert np.median(np.linalg.norm(predicted - x1, axis=1) * f) < 0.15


def test_camera_twist_is_the_derivative_of_the_camera_pose():
    mount = Mount(tilt_rad=0.3, left_position_m=(0.25, -0.06, 0.12))
    eta = np.array([1.0, 2.0, 1.5, 0.1, -0.05, 0.7])
    nu = np.array([0.3, -0.1, 0.05, 0.2, 0.1, -0.3])
    dt = 1e-6
    r0, p0 = left_pose(eta, mount)
    r1, p1 = left_pose(step(eta, nu, dt), mount)
    velocity = r0.T @ (p1 - p0) / dt
    spin = (r0.T @ r1 - np.eye(3)) / dt
    omega = np.array([spin[2, 1], spin[0, 2], spin[1, 0]])
    twist = camera_twist(nu, mount)
    assert np.allclose(twist.v, velocity, atol=1e-5)
    assert np.allclose(twist.omega, omega, atol=1e-5)
    # Zero tilt, lever arm at the origin: camera x = sway, y = -surge, z = heave.
    plain = camera_twist([1.0, 2.0, 3.0, 0, 0, 0], Mount(left_position_m=(0, 0, 0)))
    assert np.allclose(plain.v, [2.0, -1.0, 3.0])


def test_optical_centres_are_the_poses_centres_a_baseline_apart(calibration, floor):
    from rovlib.core.kinematics import rotation_matrix

    mount = Mount(tilt_rad=0.3, left_position_m=(0.25, -0.06, 0.12))
    camera = StereoCamera(calibration, floor, mount)
    baseline = float(np.linalg.norm(calibration.T))
    for eta in ([1.0, 2.0, 1.5, 0.1, -0.05, 0.7], [0.0, 0.0, 0.5, 0.0, 0.0, 0.0],
                [-3.0, 1.0, 2.5, -0.3, 0.4, -2.0]):
        eta = np.array(eta)
        left, right = camera.optical_centres(eta)
        # where the mount puts the left camera, and the calibration's baseline to the right one
        assert np.allclose(left, eta[:3] + rotation_matrix(*eta[3:]) @ mount.position, atol=1e-12)
        assert np.linalg.norm(right - left) == pytest.approx(baseline, abs=1e-12)
        # the bottom check in the loop reads these instead of poses(): the very same numbers
        (_, p_left), (_, p_right) = camera.poses(eta)
        assert left.tobytes() == p_left.tobytes() and right.tobytes() == p_right.tobytes()
    with pytest.raises(RovlibError, match="eta"):
        camera.optical_centres([0.0, 0.0, np.nan, 0.0, 0.0, 0.0])


def test_depth_map_and_distance_over_a_flat_floor(calibration, floor):
    c = calibration
    for tilt_deg in (0.0, 10.0, 25.0):
        mount = Mount(tilt_rad=math.radians(tilt_deg), left_position_m=(0.1, -0.05, 0.08))
        rig = StereoCamera(c, floor, mount, CLEAR_WATER)
        eta = eta_at(0.45, mount, (0.0, 0.0, 1.1))
        _, _, truth = rig.render(eta)
        assert truth.distance_m == pytest.approx(0.45 / math.cos(math.radians(tilt_deg)), rel=1e-9)
        rotation, position = left_pose(eta, mount)
        vv, uu = np.mgrid[0:576:7, 0:768:7]
        px = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
        _, z = floor_points(px, c.K1, c.D1, rotation, position)
        assert truth.depth.shape == (576, 768)
        assert np.abs(truth.depth[vv, uu].ravel() - z).max() < 1e-4


def test_relief_and_rock_depth_map_lies_on_the_bottom(calibration):
    c = calibration
    bed = Seabed(depth=DEPTH, relief_amplitude=0.03, relief_wavelength=0.6,
                 obstacles=(Rock(0.32, -0.18, radius=0.08, height=0.06),), seed=4)
    mount = Mount()
    rig = StereoCamera(c, bed, mount, CLEAR_WATER)
    eta = eta_at(0.45, mount, (0.0, 0.0, 0.0), xy=(0.3, -0.13))
    left, _, truth = rig.render(eta)
    rotation, position = left_pose(eta, mount)
    vv, uu = np.mgrid[2:576:9, 2:768:9]
    x = undistort(np.column_stack([uu.ravel(), vv.ravel()]), c.K1, c.D1)
    z = truth.depth[vv, uu].ravel()
    points = position + (np.column_stack([x, np.ones(len(x))]) @ rotation.T) * z[:, None]
    gap = points[:, 2] - bed.depth_at(points[:, 0], points[:, 1])
    assert np.all(np.isfinite(z))
    assert np.percentile(np.abs(gap), 99) < 5e-4
    assert z.min() < 0.45 - 0.05  # the rock rises towards the camera
    # The rock's top is seen where its apex projects.
    apex = project([[0.32, -0.18, bed.depth_at(0.32, -0.18)]], c.K1, c.D1, rotation, position)[0]
    assert truth.depth[int(round(apex[1])), int(round(apex[0]))] == pytest.approx(
        np.nanmin(truth.depth), abs=3e-3)


def test_relief_depth_is_the_first_hit_of_a_brute_force_ray_march(calibration):
    """The fast relief renderer (coarse hits, interpolation, refinement only near obstacles)
    against rays marched here in 1 mm steps through the float64 bottom, then bisected: the
    depth is exact to micrometres on the smooth bottom, and only pixels on the silhouettes and
    walls of obstacles (under 1.5 %) may see the other side of the edge."""
    c = calibration
    bed = Seabed(depth=DEPTH, relief_amplitude=0.02, relief_wavelength=0.8, seed=3,
                 obstacles=(Box(0.35, -0.1, length=0.2, width=0.12, height=0.06, yaw=0.4,
                                edge=0.015),
                            Rock(0.25, 0.05, radius=0.1, height=0.05),
                            Rock(0.5, -0.25, radius=0.06, height=0.04)))
    mount = Mount()
    eta = eta_at(0.35, mount, (0.02, -0.03, 0.4), xy=(0.33, -0.08))
    truth = StereoCamera(c, bed, mount, CLEAR_WATER).render(eta)[2]
    rotation, position = left_pose(eta, mount)
    rng = np.random.default_rng(0)
    px = np.column_stack([rng.integers(0, 768, 2000), rng.integers(0, 576, 2000)])
    x = undistort(px.astype(float), c.K1, c.D1)
    rays = np.column_stack([x, np.ones(len(x))]) @ rotation.T  # per metre of depth Z
    hit = first_hit(bed, position, rays)
    error = np.abs(truth.depth[px[:, 1], px[:, 0]] - hit)
    assert np.ptp(hit) > 0.05  # obstacles in view
    assert np.median(error) < 1e-5 and np.percentile(error, 98) < 5e-4, error
    assert np.mean(error > 1e-3) < 0.015, np.sort(error)[-40:]


def relief_condition_bed():
    """The ``relief`` condition's bottom: the dense field of rocks and boxes the envelope flies."""
    from rovlib.sim import recording
    return recording.build_camera(recording.Rig(condition="relief"), seed=0).seabed


def test_relief_condition_depth_is_the_first_hit_of_a_brute_force_ray_march(calibration):
    """As above, over the ``relief`` condition's dense field, at poses where a rock or a box
    is in view (the renderer's crops around obstacles' supports)."""
    c = calibration
    bed = relief_condition_bed()
    mount = Mount()
    rig = StereoCamera(c, bed, mount, CLEAR_WATER)
    rng = np.random.default_rng(1)
    seen = 0
    for xy, distance, attitude in (((0.35, 0.25), 0.3, (0.03, -0.02, 0.7)),
                                   ((1.2, -0.4), 0.45, (-0.02, 0.04, -0.3)),
                                   ((2.5, 0.6), 0.55, (0.0, 0.0, 1.2))):
        eta = eta_at(distance, mount, attitude, xy=xy)
        eta[2] = 2.0 - distance  # over the condition's 2 m pool floor
        truth = rig.render(eta)[2]
        rotation, position = left_pose(eta, mount)
        px = np.column_stack([rng.integers(0, 768, 1500), rng.integers(0, 576, 1500)])
        x = undistort(px.astype(float), c.K1, c.D1)
        hit = first_hit(bed, position, np.column_stack([x, np.ones(len(x))]) @ rotation.T)
        error = np.abs(truth.depth[px[:, 1], px[:, 0]] - hit)
        seen += np.ptp(hit) > 0.03
        assert np.median(error) < 1e-5 and np.percentile(error, 98) < 5e-4, error
        assert np.mean(error > 1e-3) < 0.015, np.sort(error)[-40:]
    assert seen >= 2  # obstacles in view


@pytest.mark.parametrize("scene", ["rocks and boxes", "relief condition"])
def test_coarse_ray_hits_match_a_brute_force_ray_march(calibration, scene):
    """The renderer's coarse-grid intersection (``_intersect_coarse``: fixed-point steps off
    the obstacles, else a 12 mm linear search and Illinois steps that stop once they move an
    estimate less than 0.1 um, with the float32 relief look-up) against the dense float64 march
    here: depth within 1 um (median 0.1 um) on all but 0.1 % of the rays; those few (8 of
    20736 over the rocks and boxes, as before the Illinois steps stopped early) are rays whose
    12 mm search step skips a sliver of an obstacle's edge and see the ground behind it."""
    from rovlib.sim.raycast import _intersect_coarse

    c = calibration
    if scene == "rocks and boxes":
        bed = Seabed(depth=DEPTH, relief_amplitude=0.03, relief_wavelength=0.8, seed=1,
                     obstacles=(Rock(0.6, 0.0, 0.12, 0.08), Rock(1.5, 0.2, 0.08, 0.05),
                                Box(2.4, -0.1, 0.3, 0.2, 0.08), Box(0.9, 0.3, 0.2, 0.1, 0.06,
                                                                     yaw=0.7, edge=0.015)))
        floor = DEPTH
    else:
        bed = relief_condition_bed()
        floor = bed.depth
    mount = Mount()
    vv, uu = np.mgrid[3.5:576:8, 3.5:768:8]  # the renderer's 8-px grid of block centres
    x = undistort(np.column_stack([uu.ravel(), vv.ravel()]), c.K1, c.D1)
    errors = []
    for xy, distance, attitude in (((0.6, 0.05), 0.25, (0.02, 0.0, 0.3)),
                                   ((0.95, 0.3), 0.4, (-0.03, 0.05, 1.0)),
                                   ((2.4, -0.1), 0.6, (0.0, -0.04, -0.5))):
        eta = eta_at(distance, mount, attitude, xy=xy)
        eta[2] = floor - distance
        rotation, position = left_pose(eta, mount)
        rays = np.column_stack([x, np.ones(len(x))]) @ rotation.T
        fast = _intersect_coarse(bed, position, rays.T.copy())
        errors.append(np.abs(fast - first_hit(bed, position, rays)))
    error = np.concatenate(errors)
    assert np.median(error) < 2e-7
    assert np.mean(error > 1e-6) < 1e-3, np.sort(error)[-20:]


def test_markers_appear_where_projectpoints_puts_them(calibration):
    c = calibration
    mount = Mount(tilt_rad=math.radians(12), left_position_m=(0.15, -0.05, 0.05))
    eta = eta_at(0.4, mount, (0.04, -0.03, 0.6), xy=(0.2, 0.1))
    rotation, position = left_pose(eta, mount)
    # Markers on the floor at points seen by the left camera across the image.
    grid = np.array([[u, v] for u in (120, 300, 470, 650) for v in (100, 290, 470)], float)
    world, _ = floor_points(grid, c.K1, c.D1, rotation, position)
    markers = [Marker(x, y, radius=0.004, albedo=1.0) for x, y, _ in world]
    background = 0.3
    bed = Seabed(depth=DEPTH, texture=uniform_texture(background, 1024, texel_m=1e-3),
                 markers=markers)
    rig = StereoCamera(c, bed, mount, CLEAR_WATER)
    left, right, truth = rig.render(eta)
    for image, K, D, rot, pos in ((left, c.K1, c.D1, truth.left_rotation, truth.left_position),
                                  (right, c.K2, c.D2, truth.right_rotation, truth.right_position)):
        expected = project(world, K, D, rot, pos)
        errors = []
        for u, v in expected:
            if not (25 < u < 743 and 25 < v < 551):
                continue
            u0, v0 = int(round(u)), int(round(v))
            window = image[v0 - 20:v0 + 21, u0 - 20:u0 + 21].astype(float) - 255 * background
            weight = np.clip(window, 0, None)
            yy, xx = np.mgrid[v0 - 20:v0 + 21, u0 - 20:u0 + 21]
            centroid = np.array([(weight * xx).sum(), (weight * yy).sum()]) / weight.sum()
            errors.append(np.linalg.norm(centroid - (u, v)))
        assert len(errors) >= 8
        assert max(errors) < 0.5
    # The right camera's pose follows the calibration: x_r = R x_l + T.
    in_left = truth.left_rotation.T @ (truth.right_position - truth.left_position)
    assert np.allclose(in_left, -c.R.T @ c.T.ravel(), atol=1e-12)
    assert np.allclose(truth.right_rotation, truth.left_rotation @ c.R.T, atol=1e-12)


# --- image formation -----------------------------------------------------------------------

def test_radiometry_follows_the_model(calibration, floor):
    c = calibration
    albedo = 0.5
    bed = Seabed(depth=DEPTH, texture=uniform_texture(albedo, 256))
    lamp = Lamp((0.1, 0.0, 0.0), (0.0, 0.0, 1.0), power=0.05, beam_exponent=3.0)
    optics = Optics(attenuation_per_m=0.9, backscatter=0.3, ambient=0.4, lamps=(lamp,))
    mount = Mount(tilt_rad=0.2)
    eta = eta_at(0.4, mount, (0.02, 0.0, 0.0))
    left, _, truth = StereoCamera(c, bed, mount, optics).render(eta)
    rotation, position = left_pose(eta, mount)
    rng = np.random.default_rng(1)
    px = np.column_stack([rng.uniform(5, 762, 300), rng.uniform(5, 570, 300)])
    points, _ = floor_points(px, c.K1, c.D1, rotation, position)
    r = np.linalg.norm(points - position, axis=1)
    source = eta[:3] + rzyx(*eta[3:]) @ np.array(lamp.position_m)
    ray = points - source
    d = np.linalg.norm(ray, axis=1)
    axis = rzyx(*eta[3:]) @ np.array([0.0, 0.0, 1.0])
    lit = 0.05 * (ray @ axis / d) ** 3 * (ray[:, 2] / d) * np.exp(-0.9 * d) / d**2
    expected = 255 * (albedo * (0.4 + lit) * np.exp(-0.9 * r) + 0.3 * (1 - np.exp(-0.9 * r)))
    values = cv2.remap(left.astype(np.float32), px[:, 0].astype(np.float32).reshape(-1, 1),
                       px[:, 1].astype(np.float32).reshape(-1, 1), cv2.INTER_LINEAR).ravel()
    assert np.abs(values - expected).max() < 1.0
    assert np.ptp(expected) > 10  # the lamp's pool of light is there to be checked


def test_farther_bottom_has_less_contrast_and_more_veil(calibration, floor):
    c = calibration
    optics = dataclasses.replace(TURBID, auto_exposure=False, gain=1.5, noise_dn=0.0)
    dark = Seabed(depth=DEPTH, texture=uniform_texture(0.0, 256))
    mount = Mount()
    contrast, veil = [], []
    for distance in (0.25, 0.4, 0.6):
        eta = eta_at(distance, mount)
        image, _, _ = StereoCamera(c, floor, mount, optics).render(eta)
        veiled, _, _ = StereoCamera(c, dark, mount, optics).render(eta)
        contrast.append(image.std() / image.mean())
        veil.append(veiled.mean())
    assert contrast[0] > contrast[1] > contrast[2]
    assert contrast[0] > 2 * contrast[2]
    assert veil[0] < veil[1] < veil[2]


def test_noise_is_as_set_and_seeded(calibration):
    c = calibration
    bed = Seabed(depth=DEPTH, texture=uniform_texture(0.47, 256))  # 119.85 DN: no rounding tie
    noisy = Optics(noise_dn=4.0)
    mount = Mount()
    eta = eta_at(0.4, mount)
    clean, _, _ = StereoCamera(c, bed, mount, Optics()).render(eta)
    assert np.all(clean == 120)
    image, right, _ = StereoCamera(c, bed, mount, noisy, seed=11).render(eta)
    difference = image.astype(float) - 255 * 0.47
    assert difference.std() == pytest.approx(math.sqrt(4.0**2 + 1 / 12), rel=0.03)
    assert abs(difference.mean()) < 0.05
    assert not np.array_equal(image, right)
    again, again_right, _ = StereoCamera(c, bed, mount, noisy, seed=11).render(eta)
    assert np.array_equal(image, again) and np.array_equal(right, again_right)
    other, _, _ = StereoCamera(c, bed, mount, noisy, seed=12).render(eta)
    assert not np.array_equal(image, other)


def test_pool_and_turbid_presets_look_underwater(calibration, floor):
    mount = Mount()
    eta = eta_at(0.5, mount)
    for optics in (POOL, TURBID):
        left, right, truth = StereoCamera(calibration, floor, mount, optics).render(eta)
        assert left.dtype == np.uint8 and left.shape == (576, 768) and right.shape == (576, 768)
        assert left.mean() == pytest.approx(255 * optics.target_level, rel=0.05)
        assert truth.blur_px[0] > optics.blur_px
    orb = cv2.ORB_create(1000)
    pool, _, _ = StereoCamera(calibration, floor, mount, POOL).render(eta)
    assert len(orb.detect(pool)) > 500


# --- errors --------------------------------------------------------------------------------

def test_errors_name_the_problem(calibration, floor):
    c = calibration
    rig = StereoCamera(c, floor, Mount(), CLEAR_WATER)
    with pytest.raises(RovlibError, match="below the seabed"):
        rig.render([0, 0, DEPTH + 0.1, 0, 0, 0])
    rocky = Seabed(depth=DEPTH, obstacles=(Rock(0.0, -0.05, radius=0.3, height=0.3),))
    with pytest.raises(RovlibError, match="inside the bottom"):
        StereoCamera(c, rocky, Mount(), CLEAR_WATER).render([0, 0, DEPTH - 0.1, 0, 0, 0])
    with pytest.raises(RovlibError, match="sees no bottom"):
        rig.render([0, 0, 2.0, math.pi / 2, 0, 0])
    with pytest.raises(RovlibError, match="above the water surface"):
        rig.render([0, 0, -1.0, 0, 0, 0])
    with pytest.raises(RovlibError, match="eta"):
        rig.render([0, 0, 2.0])
    for field, value, match in (("K1", np.eye(2), "K1"), ("D2", np.zeros((1, 3)), "D2"),
                                ("R", np.ones((3, 3)), "R must be"), ("T", np.zeros(3), "T must"),
                                ("image_size", (768,), "image_size"),
                                ("image_size", (0, 576), "image_size")):
        with pytest.raises(RovlibError, match=match):
            StereoCamera(dataclasses.replace(c, **{field: value}), floor)
    with pytest.raises(RovlibError, match="image_size"):
        simulated_calibration(image_size=(768.5, 576))
    with pytest.raises(RovlibError, match="baseline"):
        simulated_calibration(baseline=-0.1)
    for bad, match in ((dict(attenuation_per_m=-1), "attenuation_per_m"),
                       (dict(backscatter=1.5), "backscatter"),
                       (dict(noise_dn=float("nan")), "noise_dn"),
                       (dict(ambient=0.0), "no light"),
                       (dict(target_level=1.2), "target_level")):
        with pytest.raises(RovlibError, match=match):
            Optics(**bad)
    with pytest.raises(RovlibError, match="tilt"):
        Mount(tilt_rad=2.0)
    with pytest.raises(RovlibError, match="left_position_m"):
        Mount(left_position_m=(0, 0))
