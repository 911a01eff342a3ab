"""Rigid-body kinematics in Fossen's form: body frame to NED and body rates to Euler-angle rates.

Conventions (T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, Wiley 2011
and 2nd ed. 2021, Ch. 2; SNAME 1950), as everywhere in rovlib (docs/design.md, § Frames):
η = [x, y, z, φ, θ, ψ] is the position in NED (north, east, down) and the zyx Euler angles roll φ,
pitch θ, yaw ψ; ν = [u, v, w, p, q, r] the body-frame linear and angular velocity, body axes x
forward, y starboard, z down. Then

    η̇ = J(η) ν,   J = diag(R_zyx(Θ), T_zyx(Θ)),

    R_zyx = R_z(ψ) R_y(θ) R_x(φ)                                  (the paper's J_1, eq. 18),
    T_zyx = [[1, sφ tθ, cφ tθ], [0, cφ, -sφ], [0, sφ/cθ, cφ/cθ]]  (the paper's J_2, eq. 20).

The (3,3) element of T is cφ/cθ; the paper's eq. (20) prints cθ/cφ (docs/design.md, § Errata).
T is singular at θ = ±90°, where :func:`attitude_transform` raises RovlibError instead of returning
inf. The paper's eqs. (17)–(20) use these to carry the camera's velocity, through the body, to NED
(``rovlib.vision.motion``); the simulator (``rovlib.sim.vehicle``) integrates η̇ = J(η) ν with them.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from rovlib.core.errors import RovlibError, finite_array

COS_THETA_MIN = 1e-6  # |cos θ| below this: the Euler-angle kinematics are singular


def skew(a) -> np.ndarray:
    """S(a) with S(a) b = a × b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def rotation_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """R_zyx(Θ): body to NED (Fossen Ch. 2; the paper's J_1, eq. 18)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
        [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
        [-st, ct * sf, ct * cf],
    ])


def attitude_transform(phi: float, theta: float) -> np.ndarray:
    """T_zyx(Θ): body rates to Euler-angle rates (Fossen Ch. 2; the paper's eq. 20, corrected:
    element (3,3) is cφ/cθ). Raises RovlibError near θ = ±90°."""
    ct = math.cos(theta)
    if abs(ct) < COS_THETA_MIN:
        raise RovlibError(f"pitch theta = {theta!r} rad is at +-90 deg, where the Euler-angle "
                          "kinematics T(theta) are singular")
    cf, sf, tt = math.cos(phi), math.sin(phi), math.tan(theta)
    return np.array([
        [1.0, sf * tt, cf * tt],
        [0.0, cf, -sf],
        [0.0, sf / ct, cf / ct],
    ])


def kinematics_J(eta) -> np.ndarray:
    """J(η) = diag(R_zyx, T_zyx) (6 x 6), η̇ = J(η) ν."""
    eta = finite_array("eta", eta, (6,))
    J = np.zeros((6, 6))
    J[:3, :3] = rotation_matrix(*eta[3:])
    J[3:, 3:] = attitude_transform(eta[3], eta[4])
    return J


__all__ = ["COS_THETA_MIN", "advance", "attitude_transform", "euler_angles", "kinematics_J",
           "rotation_matrix", "skew"]


def interval_twist(R_first, p_first, R_second, p_second, dt: float) -> np.ndarray:
    """The mean twist (u, v, w, p, q, r) that carries a frame from pose 1 to pose 2 in ``dt``, in
    its own axes at pose 1: the SE(3) logarithm of the relative pose over Δt,
    ω = log(R₁ᵀ R₂) / Δt and v = V(ω Δt)⁻¹ R₁ᵀ (p₂ − p₁) / Δt. ``R`` turns the frame's axes into
    the world's and ``p`` is its origin in the world. The convention of ``truth.csv``
    (``rovlib.sim.recording``) and of every twist scored against it."""
    R_first = np.asarray(R_first, float)
    theta = cv2.Rodrigues(R_first.T @ np.asarray(R_second, float))[0].ravel()
    displacement = R_first.T @ (np.asarray(p_second, float) - np.asarray(p_first, float))
    return np.concatenate([np.linalg.solve(left_jacobian(theta), displacement), theta]) / dt


def left_jacobian(theta) -> np.ndarray:
    """V(θ) of SO(3): the exponential of the twist (v, ω) Δt moves the origin by V(ω Δt) v Δt."""
    angle = float(np.linalg.norm(theta))
    W = skew(theta)
    if angle < 1e-6:  # series: I + W/2 + W²/6
        return np.eye(3) + W / 2 + W @ W / 6
    return (np.eye(3) + (1 - np.cos(angle)) / angle ** 2 * W
            + (angle - np.sin(angle)) / angle ** 3 * W @ W)


def euler_angles(R) -> np.ndarray:
    """(φ, θ, ψ) of a rotation R = R_zyx(φ, θ, ψ), θ within ±90°."""
    R = np.asarray(R, float)
    return np.array([math.atan2(R[2, 1], R[2, 2]), -math.asin(max(-1.0, min(1.0, R[2, 0]))),
                     math.atan2(R[1, 0], R[0, 0])])


def advance(eta, nu, dt: float) -> np.ndarray:
    """The pose η after ``dt`` seconds (negative: before) under the body twist ν held constant:
    a screw motion, R(t) = R₀ Exp(ω t), p(t) = p₀ + R₀ V(ω t) v t (``left_jacobian``).

    Exact for a constant twist; for a vehicle that accelerates by a (m/s², rad/s²) it is off by
    about a t²/2: over 20 ms in the simulated VideoRay's hardest heading step (about 2 rad/s²),
    0.02° of yaw and well under 0.1 mm (``tests/test_sim_conditions.py``). The
    simulator's camera uses it for the instants within a frame: the exposure interval (motion
    blur) and a late right trigger. ψ stays continuous with η's (no wrap to ±180°).
    """
    eta = finite_array("eta", eta, (6,))
    nu = finite_array("nu", nu, (6,))
    R0 = rotation_matrix(*eta[3:])
    theta = nu[3:] * dt
    R = R0 @ cv2.Rodrigues(theta.reshape(3, 1))[0]
    angles = euler_angles(R)
    angles[2] = eta[5] + (angles[2] - eta[5] + math.pi) % (2 * math.pi) - math.pi
    angles[0] = eta[3] + (angles[0] - eta[3] + math.pi) % (2 * math.pi) - math.pi
    return np.concatenate([eta[:3] + R0 @ left_jacobian(theta) @ (nu[:3] * dt), angles])
