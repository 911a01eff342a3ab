"""The paper's Kalman filters: the filterpy wrapper against the textbook equations written out, and
their behaviour when frames give no measurement."""

import numpy as np
import pytest

from rovlib.estimation import filters
from rovlib.core.errors import RovlibError


# The paper's matrices as printed (§2.5, eqs. 21-25), read in mm (docs/design.md, § Methods), so
# that the filters are checked against the paper and not against the module's own constants.
PAPER = {"surge": dict(H=[0, 1, 0], Q=0.1, R=25.0), "distance": dict(H=[1, 0, 0], Q=1.0, R=125.0)}


def paper_transition(dt):
    """Eq. (21): constant acceleration."""
    return np.array([[1, dt, dt ** 2 / 2], [0, 1, dt], [0, 0, 1]], float)


def textbook(quantity, dt, measurements):
    """x⁻ = A x, P⁻ = A P Aᵀ + Q; K = P⁻Hᵀ(H P⁻ Hᵀ + R)⁻¹; x = x⁻ + K(z − H x⁻); P = (I − K H) P⁻."""
    A = paper_transition(dt)
    H = np.array([PAPER[quantity]["H"]], float)
    measured = int(np.argmax(H))
    Q, R = PAPER[quantity]["Q"] * 1e-6 * np.eye(3), PAPER[quantity]["R"] * 1e-6
    x = P = None
    out = []
    for z in measurements:
        if x is None:
            if z is None:
                out.append(0.0)
                continue
            x = np.zeros(3)
            x[measured] = z
            P = np.eye(3) * 1e-2
            P[measured, measured] = R
            out.append(x[measured])
            continue
        x, P = A @ x, A @ P @ A.T + Q
        if z is not None:
            K = P @ H.T / (H @ P @ H.T + R)
            x = x + (K * (z - H @ x)).ravel()
            P = (np.eye(3) - K @ H) @ P
        out.append(x[measured])
    return np.array(out)


def test_transition_moves_a_constant_acceleration_state_exactly():
    # x(t + dt) = x + v dt + a dt^2 / 2, v(t + dt) = v + a dt: eq. (21) against kinematics
    for dt in (0.05, 0.2, 1.3):
        x, v, a = 0.41, -0.12, 0.03
        assert np.allclose(filters.transition(dt) @ [x, v, a], [x + v * dt + a * dt * dt / 2, v + a * dt, a],
                           rtol=0, atol=1e-15)


@pytest.mark.parametrize("quantity, spec", [("surge", filters.SURGE), ("distance", filters.DISTANCE)])
def test_matches_the_textbook_filter_with_gaps(quantity, spec):
    rng = np.random.default_rng(1)
    z = list(0.3 + 0.02 * rng.standard_normal(60))
    for k in (0, 1, 17, 18, 19, 40):
        z[k] = None  # no valid frame: predict only
    f = filters.PaperFilter(spec, 0.2)
    ours = np.array([f.step(v) for v in z])
    assert np.allclose(ours, textbook(quantity, 0.2, z), atol=1e-12)


def test_surge_filter_reduces_noise_and_tracks_a_constant_speed():
    rng = np.random.default_rng(2)
    raw = 0.15 + 0.02 * rng.standard_normal(300)
    f = filters.PaperFilter(filters.SURGE, 0.2)
    out = np.array([f.step(v) for v in raw])
    assert out[100:].std() < 0.5 * raw[100:].std()
    assert abs(out[100:].mean() - 0.15) < 0.005


def test_non_finite_measurements_coast_and_never_leak():
    f = filters.PaperFilter(filters.DISTANCE, 0.2)
    values = [f.step(v) for v in (np.nan, None, 0.4, np.inf, 0.41, np.nan, -np.inf)]
    assert values[:2] == [0.0, 0.0] and all(np.isfinite(values))
    with pytest.raises(RovlibError, match="dt"):
        filters.PaperFilter(filters.SURGE, 0.0)
