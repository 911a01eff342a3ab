"""Interaction matrix against finite differences, the robust velocity solve against exact rigid
motion, and the frame transforms against the simulator's own (independently written) kinematics."""

import cv2
import numpy as np
import pytest

from rovlib.vision import motion
from rovlib.core.errors import RovlibError
from rovlib.core.kinematics import kinematics_J
from rovlib.calibration.rig import Mount
from rovlib.sim.camera import camera_twist


def project(P):
    return P[:, :2] / P[:, 2:3]


def move(P, twist, dt):
    """Points in camera frame k -> camera frame k+1 for a camera moving with a constant twist:
    P' = R_rel^T (P - t), with R_rel = exp(ω dt) and t the translation of the constant-twist screw
    motion (exact, via the SE(3) exponential)."""
    v, w = np.asarray(twist[:3]), np.asarray(twist[3:])
    theta = np.linalg.norm(w) * dt
    R = cv2.Rodrigues(w * dt)[0]
    if theta < 1e-12:
        t = v * dt
    else:
        k = w / np.linalg.norm(w)
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        V = np.eye(3) + (1 - np.cos(theta)) / theta * K + (theta - np.sin(theta)) / theta * K @ K
        t = V @ v * dt
    return (P - t) @ R


@pytest.fixture()
def floor_points():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.4, 0.4, (200, 2))
    Z = 0.45 + 0.05 * xy[:, 0] + 0.02 * rng.standard_normal(200)  # a gently sloping rough floor
    return np.column_stack([xy * Z[:, None], Z])


def test_point_velocity_is_eq_9_written_out_as_corrected_eq_10(floor_points):
    # eq. (10) corrected (docs/design.md, § Errata): X' = rY - qZ - u, Y' = pZ - rX - v,
    # Z' = qX - pY - w, the components of eq. (9), P' = -w x P - v; against the exact motion
    twist = np.array([0.03, -0.15, 0.02, 0.08, -0.05, 0.12])
    u, v, w, p, q, r = twist
    X, Y, Z = floor_points.T
    corrected = np.column_stack([r * Y - q * Z - u, p * Z - r * X - v, q * X - p * Y - w])
    h = 1e-6
    numeric = (move(floor_points, twist, h) - move(floor_points, twist, -h)) / (2 * h)
    np.testing.assert_allclose(corrected, numeric, atol=1e-7)
    np.testing.assert_allclose(corrected, -np.cross(twist[3:], floor_points) - twist[:3],
                               atol=1e-15)
    printed_first_row = Y * r * Z - q - u  # "X' = YrZ - q - u" as printed
    assert not np.allclose(printed_first_row, numeric[:, 0], atol=1e-3)


def test_interaction_matrix_is_the_derivative_of_the_projection(floor_points):
    twist = np.array([0.03, -0.15, 0.02, 0.08, -0.05, 0.12])
    L = motion.interaction_matrix(*project(floor_points).T, floor_points[:, 2])
    h = 1e-6
    numeric = (project(move(floor_points, twist, h)) - project(floor_points)).ravel() / h
    assert np.allclose(L @ twist, numeric, rtol=1e-5, atol=1e-7)


def test_the_papers_printed_element_would_be_wrong(floor_points):
    x, y = project(floor_points).T
    L = motion.interaction_matrix(x, y, floor_points[:, 2])
    twist = np.array([0, 0, 0, 0, 0.1, 0])  # rotation about y only
    numeric = (project(move(floor_points, twist, 1e-6)) - project(floor_points))[:, 0] / 1e-6
    assert np.allclose(L[0::2, 4] * 0.1, numeric, atol=1e-6)  # -(1 + x^2): right
    assert not np.allclose(-(1 + x) ** 2 * 0.1, numeric, atol=1e-3)  # -(1 + x)^2: eq. (13) as printed


def test_velocity_of_a_finite_motion_is_recovered(floor_points):
    twist = np.array([0.01, -0.15, 0.015, 0.04, -0.03, 0.05])  # 0.15 m/s surge, small rest
    dt = 0.2
    after = move(floor_points, twist, dt)
    s1, s2 = project(floor_points), project(after)
    mean = motion.solve_velocity(s1, s2, floor_points[:, 2], dt, after[:, 2], jacobian="mean")
    current = motion.solve_velocity(s1, s2, floor_points[:, 2], dt, jacobian="current")
    assert mean.valid and current.valid and mean.n_inliers == 200
    assert np.abs(mean.twist[:3] - twist[:3]).max() < 2e-3  # m/s
    assert np.abs(mean.twist[3:] - twist[3:]).max() < 5e-3  # rad/s
    # linearising at the first frame only (the paper's eq. 16) is worse over a 0.2 s interval
    assert np.abs(current.twist - twist).max() > 2 * np.abs(mean.twist - twist).max()


def test_wrong_matches_are_outvoted(floor_points):
    twist = np.array([0.0, -0.15, 0.01, 0.02, 0.0, 0.03])
    after = move(floor_points, twist, 0.2)
    s1, s2 = project(floor_points), project(after)
    rng = np.random.default_rng(5)
    wrong = rng.choice(200, 60, replace=False)  # 30 % of the tracks point elsewhere
    s2 = s2.copy()
    s2[wrong] += rng.uniform(-0.1, 0.1, (60, 2))
    robust = motion.solve_velocity(s1, s2, floor_points[:, 2], 0.2, after[:, 2])
    plain = motion.solve_velocity(s1, s2, floor_points[:, 2], 0.2, after[:, 2], robust=False)
    assert robust.valid and np.abs(robust.twist - twist).max() < 5e-3
    assert not robust.inliers[wrong].any() and robust.n_inliers >= 130
    assert np.abs(plain.twist - twist).max() > 10 * np.abs(robust.twist - twist).max()


@pytest.mark.parametrize("n_points, pixel_noise", [(15, 0.5), (200, 0.3)])
def test_speed_std_is_the_spread_of_the_solved_speed_under_image_noise(floor_points, n_points,
                                                                       pixel_noise):
    # Monte Carlo truth: the same exact motion, fresh pixel noise per trial; the spread of the
    # solved (u, v, w) about the true ones against the standard error each solve reports
    twist = np.array([0.0, -0.2, 0.01, 0.02, 0.0, 0.03])
    points = floor_points[:n_points]
    after = move(points, twist, 0.2)
    s1, s2 = project(points), project(after)
    rng = np.random.default_rng(7)
    errors, reported = [], []
    for _ in range(300):
        noisy = s2 + rng.normal(0, pixel_noise / 864, s2.shape)  # px at f = 864 px
        estimate = motion.solve_velocity(s1, noisy, points[:, 2], 0.2, after[:, 2], robust=False)
        errors.append(estimate.twist[:3] - twist[:3])
        reported.append(estimate.speed_std)
    spread = np.sqrt(np.mean(np.sum((np.array(errors) - np.mean(errors, axis=0)) ** 2, axis=1)))
    assert np.median(reported) == pytest.approx(spread, rel=0.15)
    # without noise only the linearisation over the finite interval is left
    assert motion.solve_velocity(s1, s2, points[:, 2], 0.2, after[:, 2]).speed_std < 0.05 * spread


@pytest.mark.slow
def test_a_condition_of_exactly_the_limit_is_not_above_it():
    # MAX_CONDITION (1e4) refuses points whose column-scaled condition is above it. Points near a
    # line, pulled off it by t, cross 1e4 as t grows; bisecting on t finds, for some draws, a t
    # where numpy's own cond of the column-scaled eq. (13) matrix is 1e4 to the last bit.
    def draw(seed):
        rng = np.random.default_rng(seed)
        base, Z = rng.uniform(-0.3, 0.3, (12, 2)), rng.uniform(0.8, 1.2, 12)

        def points(t):
            s = np.column_stack([base[:, 0], 0.5 * base[:, 0] + t * base[:, 1]])
            return s, 1.0 + t * (Z - 1.0)
        return points

    def condition(points, t):
        s, Z = points(t)
        L = motion.interaction_matrix(s[:, 0], s[:, 1], Z)
        return np.linalg.cond(L / np.linalg.norm(L, axis=0))

    for seed in range(2000):  # here the 458th draw (seed 457)
        points, lo, hi = draw(seed), 1e-6, 1.0
        while (mid := 0.5 * (lo + hi)) not in (lo, hi) and (c := condition(points, mid)) != 1e4:
            lo, hi = (mid, hi) if c > 1e4 else (lo, mid)
        if mid not in (lo, hi):
            break
    else:
        pytest.skip("no draw has a condition of exactly 1e4 on this platform's LAPACK")
    s, Z = points(mid)
    at = motion.solve_velocity(s, s + 0.001, Z, 0.2, jacobian="current", robust=False)
    assert at.condition == 1e4 and at.valid, at.reason
    s, Z = points(lo)  # just above the limit
    above = motion.solve_velocity(s, s + 0.001, Z, 0.2, jacobian="current", robust=False)
    assert above.condition > 1e4 and above.reason.startswith("ill-conditioned points")


def test_degenerate_input_is_flagged_never_nan():
    s = np.array([[0.0, 0.0], [0.1, 0.1], [0.2, 0.2], [0.3, 0.3]])  # collinear
    estimate = motion.solve_velocity(s, s + 0.01, np.full(4, 0.4), 0.2, np.full(4, 0.4))
    assert not estimate.valid and "conditioned" in estimate.reason
    two = motion.solve_velocity(s[:2], s[:2], [0.4, 0.4], 0.2, [0.4, 0.4])
    assert not two.valid and "2 usable points" in two.reason
    bad = np.array([[np.nan, 0], [0, np.inf], [0.1, 0.2]])
    nan = motion.solve_velocity(bad, bad, [0.4, -1.0, 0.0], 0.2, [0.4, 0.4, 0.4])
    for e in (estimate, two, nan):
        assert np.all(np.isfinite(e.twist)) and np.all(e.twist == 0)
    # nearly collinear: finite but huge condition number (above MAX_CONDITION), still refused
    near = s + np.array([[0, 0], [0, 1e-7], [0, -1e-7], [0, 0]])
    almost = motion.solve_velocity(near, near + 0.01, np.full(4, 0.4), 0.2, np.full(4, 0.4))
    # refused before RANSAC, naming the points (not a consensus set) as the cause
    assert not almost.valid and almost.reason.startswith("ill-conditioned points"), almost.reason
    assert motion.MAX_CONDITION < almost.condition < np.inf
    with pytest.raises(RovlibError, match="dt"):
        motion.solve_velocity(s, s, np.ones(4), 0.0, np.ones(4))
    for first, second, depths in ((5, 4, 4), (4, 5, 4), (4, 4, 5)):
        with pytest.raises(RovlibError, match="point counts differ"):
            motion.solve_velocity(np.zeros((first, 2)), np.zeros((second, 2)), np.ones(depths), 0.2)
    with pytest.raises(RovlibError, match="Z_second"):
        motion.solve_velocity(s, s, np.ones(4), 0.2)


def test_ransac_sets_are_the_smallest_keys_in_order_and_solvable_is_conds_answer():
    """The RANSAC's shortcuts give NumPy's own answers: each set is the row's smallest keys in
    ascending order (argsort's first ones), and ``_solvable`` is ``np.linalg.cond(A) < 1e8`` on
    well-posed, nearly degenerate (two columns alike to 1e-3..1e-16), zero and singular systems."""
    rng = np.random.default_rng(11)
    for n in (4, 9, 150, 300):
        keys = rng.random((64, n))
        for size in (2, 3):
            assert np.array_equal(motion._smallest(keys, size),
                                  np.argsort(keys, axis=1, kind="stable")[:, :size])
    for trial in range(200):
        size = 3 if trial % 4 == 0 else 6
        A = rng.normal(size=(64, size, size)) * rng.uniform(0.01, 100, (64, 1, size))
        alike = rng.integers(0, 64, 12)
        A[alike, :, -1] = A[alike, :, -2] * (1 + 10.0 ** -rng.uniform(3, 16, (12, 1)))
        if trial % 25 == 0:
            A[0] = 0.0  # singular: np.linalg.inv refuses the stack
            A[1, 1] = A[1, 0]
        assert np.array_equal(motion._solvable(A), np.linalg.cond(A) < 1e8), trial


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0])
def test_body_twist_defaults_to_a_camera_at_the_body_origin(tilt_deg):
    mount = Mount(tilt_rad=np.radians(tilt_deg), left_position_m=(0.0, 0.0, 0.0))
    nu = np.array([0.15, 0.02, -0.03, 0.05, -0.04, 0.2])
    c = camera_twist(nu, mount)
    assert np.allclose(motion.body_twist(np.concatenate([c.v, c.omega]), mount.tilt_rad), nu, atol=1e-12)


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0])
def test_body_twist_inverts_the_simulators_camera_twist(tilt_deg):
    mount = Mount(tilt_rad=np.radians(tilt_deg), left_position_m=(0.12, -0.05, 0.08))
    nu = np.array([0.15, 0.02, -0.03, 0.05, -0.04, 0.2])
    c = camera_twist(nu, mount)
    back = motion.body_twist(np.concatenate([c.v, c.omega]), mount.tilt_rad, mount.left_position_m)
    assert np.allclose(back, nu, atol=1e-12)


def test_forward_surge_is_camera_minus_y_for_the_downward_camera():
    assert np.allclose(motion.body_twist([0, -0.2, 0, 0, 0, 0])[:3], [0.2, 0, 0])


def test_inertial_rates_match_fossens_J():
    nu = np.array([0.15, 0.02, -0.03, 0.05, -0.04, 0.2])
    roll, pitch, heading = 0.1, -0.2, 2.5
    eta = np.array([1, 2, 3, roll, pitch, heading])
    assert np.allclose(motion.inertial_rates(nu, roll, pitch, heading), kinematics_J(eta) @ nu)


def flat_floor(rng, n, distance, twist, dt=0.2):
    """(points, depths, points after ``dt`` of ``twist``): ``n`` points of a flat floor at
    ``distance`` filling the paper's narrow view (±0.44 x ±0.33 in normalised coordinates)."""
    xy = rng.uniform([-0.44, -0.33], [0.44, 0.33], (n, 2))
    Z = np.full(n, float(distance))
    P = np.column_stack([xy * Z[:, None], Z])
    return P, Z, move(P, twist, dt)


def test_a_gyro_prior_pins_the_pitch_rate_that_a_flat_floor_confuses_with_surge():
    # a narrow view of a flat floor: v / Z and p move the points alike (ẏ = -v/Z + (1 + y²) p),
    # so flow noise moves v by Z times what it moves p; the gyro's rate fixes p, and the surge
    # error then follows the gyro's error times Z, not the flow's noise (exact rigid motion)
    rng = np.random.default_rng(5)
    twist = np.array([0.01, -0.3, 0.005, 0.03, -0.02, 0.1])
    P, Z, after = flat_floor(rng, 120, 1.5, twist)
    errors = {"vision": [], "gyro": [], "biased gyro": []}
    for trial in range(40):
        s2 = project(after) + rng.normal(0, 0.15 / 864, (120, 2))  # 0.15 px of flow noise
        for name, prior in (("vision", None), ("gyro", (twist[3:], 0.0005)),
                            ("biased gyro", (twist[3:] + [0.004, 0, 0], 0.0005))):
            e = motion.solve_velocity(project(P), s2, Z, 0.2, after[:, 2], rotation_prior=prior,
                                      rng=np.random.default_rng(trial))
            assert e.valid
            errors[name].append(e.twist[1] - twist[1])
    vision, gyro, biased = (np.abs(errors[k]) for k in ("vision", "gyro", "biased gyro"))
    assert np.median(gyro) < 0.3 * np.median(vision), (np.median(gyro), np.median(vision))
    # a trusted pitch-rate bias b moves the surge by about Z b: ẏ = -v/Z + (1 + y²) p
    assert 0.7 * 1.5 * 0.004 < np.mean(errors["biased gyro"]) < 1.2 * 1.5 * 0.004
    with pytest.raises(RovlibError, match="rotation prior"):
        motion.solve_velocity(project(P), project(after), Z, 0.2, after[:, 2],
                              rotation_prior=([0, np.nan, 0], 0.01))


def test_rotation_alone_information_is_the_inverse_spread_of_the_flows_own_rotation():
    # the rotation the flow gives without the prior, and its information: over repeated image
    # noise the rates' sample covariance is the inverse of the stated information (within the
    # sampling error of 300 draws), and the rates are unbiased
    rng = np.random.default_rng(11)
    twist = np.array([0.02, -0.2, 0.01, 0.02, -0.01, 0.05])
    P, Z, after = flat_floor(rng, 80, 1.0, twist)
    found, informations = [], []
    for trial in range(300):
        s2 = project(after) + rng.normal(0, 0.2 / 864, (80, 2))
        e = motion.solve_velocity(project(P), s2, Z, 0.2, after[:, 2], robust=False,
                                  rotation_prior=(twist[3:], 0.05))
        found.append(e.rotation_alone)
        informations.append(e.rotation_information)
    found = np.array(found)
    stated = np.linalg.inv(np.mean(informations, axis=0))
    sample = np.cov(found.T)
    assert np.allclose(np.diag(sample), np.diag(stated), rtol=0.25), (np.diag(sample),
                                                                      np.diag(stated))
    assert np.all(np.abs(found.mean(axis=0) - twist[3:]) < 4 * np.sqrt(np.diag(stated) / 300))
    # without a prior nothing is computed for it
    plain = motion.solve_velocity(project(P), project(after), Z, 0.2, after[:, 2])
    assert plain.rotation_alone is None and plain.rotation_information is None
