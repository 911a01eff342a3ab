"""rovlib.sim.vehicle against independent truth: η̇ = J(η) ν, steady speeds as roots of the damping
equation (brentq), energy bookkeeping, hydrostatics; and its refusal of bad parameters."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from rovlib.core.errors import RovlibError
from rovlib.core.kinematics import kinematics_J
from rovlib.sim.disturbances import TetherDrag, TetherParams, WaterCurrent
from rovlib.sim.vehicle import (BLUEROV2, VIDEORAY_PRO3, Vehicle, VehicleParams, characterise,
                                coriolis_from_mass)

NEUTRAL = replace(VIDEORAY_PRO3, buoyancy=VIDEORAY_PRO3.weight)  # W = B, CG below CB
# W = B, CG = CB: g(eta) = 0, and a force at CO excites no pitch (with CG below CB the lightly
# damped pitch oscillation an acceleration starts takes tens of seconds to die out)
NO_RESTORING = replace(NEUTRAL, r_g=(0.0, 0.0, 0.0))


def damping_root(force, lin, quad):
    """Steady speed s of force + lin s + quad s|s| = 0, bracketed by hand."""
    f = lambda s: force + lin * s + quad * s * abs(s)  # noqa: E731
    return brentq(f, *sorted((0.0, math.copysign(50.0, force))), xtol=1e-12)


# --- kinematics through the vehicle (the kinematics themselves: tests/test_kinematics.py) -------

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_vehicle_moves_by_J_nu(seed):
    rng = np.random.default_rng(seed)
    eta = np.concatenate([rng.normal(size=3), rng.uniform(-1.2, 1.2, 3) * [1, 0.8, 2.5]])
    nu = rng.normal(size=6)
    eta_dot, _ = Vehicle(NEUTRAL).dynamics(eta, nu, np.zeros(6))
    np.testing.assert_allclose(eta_dot, kinematics_J(eta) @ nu, atol=1e-14)


def test_singular_start_is_refused():
    with pytest.raises(RovlibError, match="theta"):
        Vehicle(eta0=[0, 0, 0, 0, math.pi / 2, 0])


# --- steady states against the damping equation --------------------------------------------

@pytest.mark.parametrize("params", [NO_RESTORING, replace(BLUEROV2, buoyancy=BLUEROV2.weight,
                                                              r_g=(0.0, 0.0, 0.0))],
                         ids=["videoray", "bluerov2"])
def test_steady_surge_speed_is_the_root_of_the_damping_equation(params):
    X = 4.0
    run = Vehicle(params, dt=0.02).run([X, 0, 0, 0, 0, 0], 15.0)
    expected = damping_root(X, params.linear_damping[0], params.quadratic_damping[0])
    assert run.nu[-1, 0] == pytest.approx(expected, rel=1e-6)
    assert np.abs(run.nu[-1, 1:]).max() < 1e-9


def test_steady_yaw_rate_is_the_root_of_the_damping_equation():
    N = 0.2
    run = Vehicle(NO_RESTORING, dt=0.02).run([0, 0, 0, 0, 0, N], 10.0)
    expected = damping_root(N, NEUTRAL.linear_damping[5], NEUTRAL.quadratic_damping[5])
    assert run.nu[-1, 5] == pytest.approx(expected, rel=1e-6)


def test_speed_over_ground_is_speed_through_water_plus_current():
    X, current = 3.0, 0.15
    vehicle = Vehicle(NO_RESTORING, dt=0.02, current=WaterCurrent((current, 0.0, 0.0)))
    run = vehicle.run([X, 0, 0, 0, 0, 0], 15.0)
    through_water = damping_root(X, NO_RESTORING.linear_damping[0],
                                 NO_RESTORING.quadratic_damping[0])
    assert run.nu[-1, 0] == pytest.approx(through_water + current, rel=1e-6)


def test_a_vehicle_at_rest_drifts_with_a_current():
    current = np.array([0.1, -0.2, 0.0])
    vehicle = Vehicle(NO_RESTORING, dt=0.05, current=current, eta0=[0, 0, 5, 0, 0, 0.7])
    vehicle.run(np.zeros(6), 90.0)  # near rest only linear damping acts: surge e-folds in ~6 s
    eta_dot, _ = vehicle.dynamics(vehicle.eta, vehicle.nu, np.zeros(6), current)
    np.testing.assert_allclose(eta_dot[:3], current, atol=1e-6)


def test_characterise_agrees_with_its_damping_prediction():
    c = characterise(VIDEORAY_PRO3, dt=0.02, duration=8.0)
    for response in (c.surge, c.surge_reverse, c.heave_down, c.heave_up, c.yaw):
        assert response.steady == pytest.approx(response.predicted, rel=1e-3)
        assert 0.05 < response.rise_time_63 < 3.0
    assert c.surge.steady > 0 > c.surge_reverse.steady
    assert c.heave_down.steady > 0 > c.heave_up.steady


# --- energy -----------------------------------------------------------------------------------

@pytest.mark.parametrize("params", [VIDEORAY_PRO3, replace(VIDEORAY_PRO3, munk_scale=1.0),
                                    BLUEROV2], ids=["videoray", "videoray-munk", "bluerov2"])
def test_coriolis_matrices_are_skew_symmetric_and_do_no_work(params):
    rng = np.random.default_rng(5)
    for _ in range(10):
        nu = rng.normal(size=6)
        for M, scale in ((params.M_RB, 1.0), (params.M_A, params.munk_scale)):
            C = coriolis_from_mass(M, nu, scale)
            np.testing.assert_allclose(C + C.T, 0.0, atol=1e-15)
            assert abs(nu @ C @ nu) < 1e-13
        vehicle = Vehicle(params)
        assert abs(nu @ vehicle.coriolis(nu)) < 1e-13


@pytest.mark.parametrize("munk", [0.0, 1.0])
def test_kinetic_energy_never_increases_without_forcing(munk):
    params = replace(NO_RESTORING, munk_scale=munk)
    nu0 = np.array([0.6, -0.3, 0.2, 0.8, -0.5, 1.0])
    vehicle = Vehicle(params, dt=0.01, nu0=nu0)
    energies = [vehicle.kinetic_energy()]
    for _ in range(500):
        vehicle.step(np.zeros(6))
        energies.append(vehicle.kinetic_energy())
    energies = np.array(energies)
    assert np.all(np.diff(energies) <= 1e-12 * energies[0])
    assert energies[-1] < 0.05 * energies[0]


def potential_energy(params, eta):
    """U(eta) of weight at r_g and buoyancy at r_b, NED z down (written out here, not taken from
    the module): U = -(W - B) z - e_z . R (W r_g - B r_b)."""
    R = Rotation.from_euler("ZYX", eta[5:2:-1]).as_matrix()
    moment_arm = params.weight * np.array(params.r_g) - params.buoyancy * np.array(params.r_b)
    return -(params.weight - params.buoyancy) * eta[2] - (R @ moment_arm)[2]


def test_mechanical_energy_never_increases_with_restoring_forces():
    eta0 = np.array([0.0, 0.0, 2.0, 0.5, -0.4, 0.3])
    vehicle = Vehicle(NEUTRAL, dt=0.01, eta0=eta0, nu0=[0.2, 0.1, -0.1, 0.5, 0.3, -0.4])
    energies = []
    for _ in range(600):
        energies.append(vehicle.kinetic_energy() + potential_energy(NEUTRAL, vehicle.eta))
        vehicle.step(np.zeros(6))
    assert np.all(np.diff(energies) <= 1e-10)


# --- hydrostatics ---------------------------------------------------------------------------

def test_a_rolled_and_pitched_vehicle_rights_itself():
    vehicle = Vehicle(NEUTRAL, dt=0.02, eta0=[0, 0, 3, 0.5, -0.35, 0.0])
    run = vehicle.run(np.zeros(6), 40.0)
    assert abs(run.eta[-1, 3]) < 5e-3 and abs(run.eta[-1, 4]) < 5e-3
    assert np.abs(run.nu[-1]).max() < 1e-2
    assert np.abs(run.eta[:, 2] - 3.0).max() < 0.05  # W = B: no vertical drift to speak of


@pytest.mark.parametrize("params", [replace(VIDEORAY_PRO3, buoyancy=VIDEORAY_PRO3.weight + 0.2),
                                    BLUEROV2], ids=["videoray+0.2N", "bluerov2"])
def test_net_buoyancy_gives_the_right_vertical_drift_speed(params):
    run = Vehicle(params, dt=0.05, eta0=[0, 0, 10, 0, 0, 0]).run(np.zeros(6), 30.0)
    expected = damping_root(params.weight - params.buoyancy, params.linear_damping[2],
                            params.quadratic_damping[2])
    assert expected < 0  # both slightly positively buoyant here: they rise
    assert run.nu[-1, 2] == pytest.approx(expected, rel=1e-6)


# --- thrusters, tether and inputs through the vehicle ---------------------------------------

def test_thruster_lag_inside_the_integrator_reaches_63_percent_at_one_time_constant():
    layout = VIDEORAY_PRO3.thrusters
    T = layout.thrusters[0].time_constant
    vehicle = Vehicle(NEUTRAL, dt=0.001)
    vehicle.run([1.0, 1.0, -1.0], T)
    expected = layout.n_max * (1 - math.exp(-1)) * np.array([1, 1, -1])
    np.testing.assert_allclose(vehicle.n, expected, rtol=1e-9)


def test_commands_and_tau_are_told_apart():
    vehicle = Vehicle(BLUEROV2)
    vehicle.step(np.zeros(8))  # 8 thrusters
    vehicle.step(np.zeros(6))  # tau
    with pytest.raises(RovlibError, match="tau"):
        vehicle.step(np.zeros(5))
    with pytest.raises(RovlibError, match="kind"):
        vehicle.step(np.zeros(6), kind="force")


def test_tether_drag_opposes_motion_and_grows_with_length():
    quiet = TetherParams(random_std_per_m=0.0, slack=0.0)
    tether = TetherDrag((0, 0, 0), quiet)
    near = tether.force_ned([5, 0, 0, 0, 0, 0], [0.2, 0, 0])
    far = tether.force_ned([20, 0, 0, 0, 0, 0], [0.2, 0, 0])
    assert near[0] < 0 and far[0] < 0 and abs(far[0]) == pytest.approx(4 * abs(near[0]))
    free = Vehicle(NEUTRAL, dt=0.02).run([1.0, 0, 0, 0, 0, 0], 10.0)
    tethered = Vehicle(NEUTRAL, dt=0.02, tether=TetherDrag((-20, 0, 0), quiet))
    tethered = tethered.run([1.0, 0, 0, 0, 0, 0], 10.0)
    assert tethered.nu[-1, 0] < 0.9 * free.nu[-1, 0]


def test_tether_randomness_is_seeded():
    def final(seed):
        vehicle = Vehicle(NEUTRAL, dt=0.05, tether=TetherDrag((-10, 0, 0), seed=seed))
        return vehicle.run([1.0, 0, 0, 0, 0, 0], 5.0).eta[-1]

    np.testing.assert_array_equal(final(7), final(7))
    assert not np.allclose(final(7), final(8), atol=1e-9)


# --- refusals -------------------------------------------------------------------------------

@pytest.mark.parametrize("change, name", [
    ({"mass": 0.0}, "mass"),
    ({"mass": -3.0}, "mass"),
    ({"mass": float("nan")}, "mass"),
    ({"weight": 0.0}, "weight"),
    ({"buoyancy": float("inf")}, "buoyancy"),
    ({"inertia": (0.03, -0.04, 0.04)}, "Iyy"),
    ({"inertia": ((0.03, 0.05, 0.0), (0.05, 0.03, 0.0), (0.0, 0.0, 0.04))}, "positive definite"),
    ({"inertia": ((0.03, 0.01, 0.0), (0.0, 0.03, 0.0), (0.0, 0.0, 0.04))}, "symmetric"),
    ({"added_mass": (1.94, -6.05, -3.95, -0.01, -0.01, -0.01)}, "X_udot"),
    ({"linear_damping": (-0.95, -5.87, -3.7, -0.02, 0.02, -0.02)}, "M_q"),
    ({"quadratic_damping": (-6.0, -30.0, -26.0, -0.4, -0.4)}, "quadratic_damping"),
    ({"r_g": (0.0, float("nan"), 0.0)}, "r_g"),
    ({"munk_scale": 2.0}, "munk_scale"),
])
def test_bad_parameters_are_refused_by_name(change, name):
    with pytest.raises(RovlibError, match=name):
        replace(VIDEORAY_PRO3, **change)


def test_bad_inputs_are_refused_by_name():
    with pytest.raises(RovlibError, match="dt"):
        Vehicle(dt=0.0)
    with pytest.raises(RovlibError, match="dt"):
        Vehicle(dt=-0.01)
    vehicle = Vehicle()
    with pytest.raises(RovlibError, match="dt"):
        vehicle.step(np.zeros(6), dt=0.0)
    with pytest.raises(RovlibError, match="step input u"):
        vehicle.step([0, 0, float("nan"), 0, 0, 0])
    with pytest.raises(RovlibError, match="step input u"):
        vehicle.step([0, float("nan"), 0])
    with pytest.raises(RovlibError, match="tau must have 6 values"):
        vehicle.step(np.zeros(7), kind="tau")
    with pytest.raises(RovlibError, match="thruster commands"):
        vehicle.step(np.zeros(5), kind="commands")
    with pytest.raises(RovlibError, match="eta0"):
        Vehicle(eta0=[0, 0, float("nan"), 0, 0, 0])
    with pytest.raises(RovlibError, match="tau"):
        vehicle.dynamics(np.zeros(6), np.zeros(6), [0, 0, 0, float("inf"), 0, 0])
    with pytest.raises(RovlibError, match="current"):
        Vehicle(current=[0.1, float("nan"), 0])
    with pytest.raises(RovlibError, match="params"):
        Vehicle(params="videoray")
    assert isinstance(VIDEORAY_PRO3, VehicleParams)


def test_slowly_varying_current_wanders_about_its_mean_with_the_set_spread():
    mean, std = np.array([0.2, 0.0, 0.0]), 0.05
    current = WaterCurrent(mean, variation_std=std, time_constant=1.0, seed=12)
    series = []
    for _ in range(20000):
        current.advance(0.1)
        series.append(current.velocity())
    series = np.array(series)
    np.testing.assert_allclose(series.mean(axis=0), mean, atol=0.01)
    np.testing.assert_allclose(series.std(axis=0), std, rtol=0.1)
    lag1 = np.corrcoef(series[:-1, 0], series[1:, 0])[0, 1]
    assert lag1 == pytest.approx(math.exp(-0.1 / 1.0), abs=0.01)
    steady = WaterCurrent(mean)
    steady.advance(1.0)
    np.testing.assert_array_equal(steady.velocity(), mean)
