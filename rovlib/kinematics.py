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
(``rovlib.motion``); the simulator (``rovlib.sim.vehicle``) integrates η̇ = J(η) ν with them.
"""

from __future__ import annotations

import math

import numpy as np

from rovlib.errors import RovlibError, finite_array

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


__all__ = ["COS_THETA_MIN", "attitude_transform", "kinematics_J", "rotation_matrix", "skew"]
