"""rovlib.core.kinematics against independent truth: rotations from scipy, exact rotation under constant
body rates (matrix exponential) differentiated numerically, and the paper's eq. (20) misprint."""

import math

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from rovlib.core.errors import RovlibError
from rovlib.core.kinematics import attitude_transform, kinematics_J, rotation_matrix, skew


def test_T_zyx_33_is_cos_phi_over_cos_theta():
    phi, theta = 0.5, 0.3
    T = attitude_transform(phi, theta)
    assert T[2, 2] == pytest.approx(math.cos(phi) / math.cos(theta), rel=1e-15)
    assert T[2, 2] != pytest.approx(math.cos(theta) / math.cos(phi))  # the paper's misprint


def test_R_zyx_is_scipy_intrinsic_zyx():
    rng = np.random.default_rng(3)
    for phi, theta, psi in rng.uniform(-3, 3, size=(5, 3)) * [1, 0.45, 1]:
        expected = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
        np.testing.assert_allclose(rotation_matrix(phi, theta, psi), expected, atol=1e-14)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_J_matches_finite_differences_under_constant_body_rates(seed):
    rng = np.random.default_rng(seed)
    eta = np.concatenate([rng.normal(size=3), rng.uniform(-1.2, 1.2, 3) * [1, 0.8, 2.5]])
    nu = rng.normal(size=6)
    v, w = nu[:3], nu[3:]
    R0 = rotation_matrix(*eta[3:])
    R = lambda t: R0 @ expm(skew(w) * t)  # noqa: E731 - exact attitude under constant body rates

    def euler(t):
        psi, theta, phi = Rotation.from_matrix(R(t)).as_euler("ZYX")
        return np.unwrap(np.array([phi, theta, psi]) - eta[3:]) + eta[3:]

    h = 1e-5
    position_rate = quad_vec(lambda t: R(t) @ v, -h, h, epsabs=1e-14)[0] / (2 * h)
    attitude_rate = (euler(h) - euler(-h)) / (2 * h)
    J = kinematics_J(eta)
    np.testing.assert_allclose(J[:3, :3] @ v, position_rate, atol=1e-8)
    np.testing.assert_allclose(J[3:, 3:] @ w, attitude_rate, atol=1e-6)


def test_singular_pitch_is_refused():
    with pytest.raises(RovlibError, match="theta"):
        attitude_transform(0.1, math.pi / 2)
    with pytest.raises(RovlibError, match="eta"):
        kinematics_J([0, 0, 0, 0, float("nan"), 0])


def test_skew_is_the_cross_product():
    a, b = np.array([0.3, -1.2, 2.0]), np.array([-0.7, 0.4, 1.1])
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-15)
