"""rovlib.control.allocation against independent truth: the k n|n| law written out, the published BlueROV2
configuration matrix, and mixing as the inverse of allocation."""

import numpy as np
import pytest

from rovlib.control.allocation import (BLUEROV2_HEAVY_THRUSTERS, LAYOUTS, VIDEORAY_PRO3_THRUSTERS,
                               ThrusterSpec)
from rovlib.core.errors import RovlibError
from rovlib.sim.vehicle import PARAMETER_SETS

VR = VIDEORAY_PRO3_THRUSTERS
LEVER = VR.thrusters[1].position[1]  # starboard thruster's y


def settled_tau(layout, commands):
    return layout.allocation_matrix @ layout.thrust(np.asarray(commands) * layout.n_max)


def test_thrust_is_k_n_abs_n_with_different_forward_and_reverse_k():
    n = 100.0
    F = VR.thrust([n, -n, -n])
    port, _, vertical = VR.thrusters
    assert F[0] == pytest.approx(port.k_forward * n * n)
    assert F[1] == pytest.approx(-port.k_reverse * n * n)
    assert F[2] == pytest.approx(-vertical.k_reverse * n * n)
    assert abs(F[1]) < F[0]  # weaker astern


def test_thrust_saturates_at_n_max():
    F = VR.thrust([1e4, -1e4, 1e4])
    lo, hi = VR.thrust_limits
    np.testing.assert_allclose(F, [hi[0], lo[1], hi[2]])
    np.testing.assert_allclose(VR.check_commands([5.0, -3.0, 0.5]), [1.0, -1.0, 0.5])


def test_the_layouts_are_the_simulated_vehicles_own():
    for name, layout in LAYOUTS.items():
        assert PARAMETER_SETS[name].thrusters is layout
    assert set(LAYOUTS) == set(PARAMETER_SETS)


def test_videoray_allocation_gives_surge_yaw_and_heave():
    B = VR.allocation_matrix
    F = np.array([2.0, 1.0, 0.5])  # port, starboard, vertical thrusts (N)
    tau = B @ F
    np.testing.assert_allclose(tau, [3.0, 0.0, 0.5, 0.0, 0.0, LEVER * (2.0 - 1.0)], atol=1e-15)


def test_bluerov2_allocation_is_the_published_configuration_matrix():
    # OsloMet-OceanLab/BlueROV2, BlueRov_m_script.m, tau_k
    published = np.array([
        [0.707, 0.707, -0.707, -0.707, 0, 0, 0, 0],
        [-0.707, 0.707, -0.707, 0.707, 0, 0, 0, 0],
        [0, 0, 0, 0, -1, 1, 1, -1],
        [0.06, -0.06, 0.06, -0.06, -0.218, -0.218, 0.218, 0.218],
        [0.06, 0.06, -0.06, -0.06, 0.120, -0.120, 0.120, -0.120],
        [-0.1888, 0.1888, 0.1888, -0.1888, 0, 0, 0, 0],
    ])
    np.testing.assert_allclose(BLUEROV2_HEAVY_THRUSTERS.allocation_matrix, published, atol=6e-4)


def test_mixing_inverts_allocation_on_unsaturated_demands():
    rng = np.random.default_rng(11)
    for surge, yaw, heave in rng.uniform(-1, 1, size=(50, 3)) * [3.0, 0.15, 1.2]:
        commands = VR.mix(surge=surge, yaw=yaw, heave=heave)
        assert np.all(np.abs(commands) <= 1.0)
        np.testing.assert_allclose(settled_tau(VR, commands), [surge, 0, heave, 0, 0, yaw],
                                   atol=1e-12)
    layout = BLUEROV2_HEAVY_THRUSTERS
    for tau in rng.uniform(-1, 1, size=(50, 6)) * [40, 40, 40, 3, 3, 5]:
        commands = layout.commands_for_thrust(layout.allocate(tau))
        np.testing.assert_allclose(settled_tau(layout, commands), tau, atol=1e-9)


def test_saturation_keeps_the_yaw_demand_and_cuts_surge():
    lo, hi = VR.thrust_limits
    yaw = 0.2
    commands = VR.mix(surge=100.0, yaw=yaw)
    tau = settled_tau(VR, commands)
    assert tau[5] == pytest.approx(yaw, rel=1e-12)  # yaw met exactly
    differential = yaw / (2 * LEVER)
    assert tau[0] == pytest.approx(2 * (hi[0] - differential), rel=1e-12)  # surge gets the rest
    assert np.max(commands) == pytest.approx(1.0)


def test_a_yaw_demand_out_of_reach_is_reduced_not_redirected():
    lo, hi = VR.thrust_limits
    tau = settled_tau(VR, VR.mix(yaw=10.0))
    assert tau[0] == pytest.approx(0.0, abs=1e-12)  # no surge appears
    assert tau[5] == pytest.approx(2 * LEVER * min(hi[0], -lo[0]), rel=1e-12)
    tau = settled_tau(VR, VR.mix(yaw=-10.0, heave=-10.0))
    assert tau[5] == pytest.approx(-2 * LEVER * min(hi[0], -lo[0]), rel=1e-12)
    assert tau[2] == pytest.approx(lo[2], rel=1e-12)  # heave saturates on its own thruster


def test_mixing_never_produces_nan():
    for demand in ({"surge": 1e300}, {"yaw": -1e300, "heave": 1e300}, {"surge": 0.0}):
        assert np.all(np.isfinite(VR.mix(**demand)))
    for name in ("surge", "yaw", "heave"):
        with pytest.raises(RovlibError, match=name):
            VR.mix(**{name: float("nan")})
    with pytest.raises(RovlibError, match="propeller speeds"):
        VR.thrust([0.0, float("nan"), 0.0])
    with pytest.raises(RovlibError, match="thruster commands"):
        VR.check_commands([0.0, 0.0, float("inf")])
    with pytest.raises(RovlibError, match="force demand"):
        VR.allocate([0, 0, 0, 0, 0, float("nan")])


@pytest.mark.parametrize("change, name", [
    ({"k_forward": 0.0}, "k_forward"),
    ({"k_reverse": -1.0}, "k_reverse"),
    ({"n_max": float("nan")}, "n_max"),
    ({"time_constant": -0.1}, "time_constant"),
    ({"direction": (0.0, 0.0, 0.0)}, "direction"),
    ({"position": (0.0, 1.0)}, "position"),
])
def test_bad_thruster_specs_are_refused_by_name(change, name):
    spec = {"name": "t", "position": (0, 0, 0), "direction": (1, 0, 0), "k_forward": 1.0,
            "k_reverse": 1.0, "n_max": 1.0, "time_constant": 0.1}
    spec.update(change)
    with pytest.raises(RovlibError, match=name):
        ThrusterSpec(**spec)
