"""rovlib.sim.sensors.InertialUnit and rovlib.methods.inertial.ScaleFilter.

Truth is independent of the code under test: the specific force from second differences of the
simulated NED position, f = Rᵀ (p̈ − g_n); the axis distance from the flat floor's geometry; the
unit-distance velocity from ``camera_twist`` of the true body twist.
"""

import math

import numpy as np
import pytest

from rovlib.methods.inertial import ScaleFilter
from rovlib.core.errors import RovlibError
from rovlib.core.kinematics import rotation_matrix
from rovlib.core.measurements import InertialSample
from rovlib.calibration.rig import Mount
from rovlib.sim.camera import camera_twist
from rovlib.sim.sensors import GRAVITY, InertialUnit
from rovlib.sim.vehicle import VIDEORAY_PRO3, Vehicle

DT = 0.01  # physics step, s
FRAME_STEPS = 20  # 5 Hz frames, the paper's rate
MOUNT = Mount(tilt_rad=0.2, left_position_m=(0.1, -0.05, 0.05))  # tilt and lever arm exercised
REST = np.zeros(6)
QUIET = dict(accel_noise_density=0.0, gyro_noise_density=0.0, accel_bias_std=0.0,
             gyro_bias_std=0.0, accel_bias_walk=0.0, gyro_bias_walk=0.0, attitude_noise_std=0.0)


def rest_samples(unit, count):
    """``count`` samples one period apart, vehicle at rest and level."""
    return [unit.read(k * unit.period, REST, REST, REST) for k in range(count)]


# ---------------------------------------------------------------------------------------------
# The sensor
# ---------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_at_rest_the_accelerometer_reads_minus_g():
    unit = InertialUnit(seed=1)
    forces = np.array([s.specific_force for s in rest_samples(unit, 4000)])
    rates = np.array([s.angular_rate for s in rest_samples(InertialUnit(seed=1), 4000)])
    standard_error = unit.accel_noise_std / math.sqrt(len(forces))
    # mean = -g on z plus the turn-on bias (which walks by ~1e-3 * sqrt(40 s) meanwhile)
    np.testing.assert_allclose(forces.mean(0), [0.0, 0.0, -GRAVITY] + unit.accel_bias,
                               atol=5 * standard_error + 0.02)
    assert np.abs(forces.mean(0) - [0.0, 0.0, -GRAVITY]).max() < 0.15  # 5 sigma of turn-on bias
    np.testing.assert_allclose(rates.mean(0), InertialUnit(seed=1).gyro_bias, atol=1e-3)
    quiet = InertialUnit(**QUIET).read(0.0, REST, REST, REST)
    np.testing.assert_allclose(quiet.specific_force, [0.0, 0.0, -GRAVITY], atol=1e-12)


def _manoeuvre(commands, seconds, nu0=None):
    vehicle = Vehicle(VIDEORAY_PRO3, eta0=[0, 0, 2.0, 0, 0, 0.3], nu0=nu0)
    t, eta, nu = [vehicle.t], [vehicle.eta], [vehicle.nu]
    for _ in range(int(round(seconds / DT))):
        vehicle.step(commands)
        t.append(vehicle.t)
        eta.append(vehicle.eta)
        nu.append(vehicle.nu)
    return np.array(t), np.array(eta), np.array(nu)


@pytest.mark.parametrize("name, commands, nu0", [
    ("steady turn", VIDEORAY_PRO3.thrusters.mix(surge=3.0, yaw=0.15), [0.45, 0, 0, 0, 0, 0.4]),
    ("surge acceleration", VIDEORAY_PRO3.thrusters.mix(surge=5.0, heave=0.5), None),
])
def test_specific_force_matches_the_second_difference_of_position(name, commands, nu0):
    t, eta, nu = _manoeuvre(commands, 4.0, nu0)
    unit = InertialUnit(**QUIET)
    worst, signal = 0.0, 0.0
    for k in range(1, len(t) - 1):
        p_ddot = (eta[k + 1, :3] - 2 * eta[k, :3] + eta[k - 1, :3]) / DT**2
        R = rotation_matrix(*eta[k, 3:])
        truth = R.T @ (p_ddot - [0.0, 0.0, GRAVITY])
        nu_dot = (nu[k + 1] - nu[k - 1]) / (2 * DT)
        sample = unit.read(t[k], eta[k], nu[k], nu_dot)
        if sample.time == t[k]:
            worst = max(worst, float(np.abs(sample.specific_force - truth).max()))
            signal = max(signal, float(np.abs(truth[:2]).max()))
            np.testing.assert_allclose(sample.angular_rate, nu[k, 3:], atol=1e-12)
    assert signal > 0.05, f"{name}: the manoeuvre should have a horizontal acceleration"
    assert worst < 2e-3, f"{name}: specific force off by {worst:.2e} m/s^2"


@pytest.mark.slow
def test_white_noise_matches_the_configured_densities():
    unit = InertialUnit(rate_hz=100.0, accel_noise_density=3e-3, gyro_noise_density=5e-4,
                        accel_bias_std=0.0, gyro_bias_std=0.0, accel_bias_walk=0.0,
                        gyro_bias_walk=0.0, attitude_noise_std=0.01, seed=2)
    samples = rest_samples(unit, 30000)
    forces = np.array([s.specific_force for s in samples]) - [0.0, 0.0, -GRAVITY]
    rates = np.array([s.angular_rate for s in samples])
    # per-sample sigma = N sqrt(rate)
    np.testing.assert_allclose(forces.std(0), 3e-3 * 10.0, rtol=0.03)
    np.testing.assert_allclose(rates.std(0), 5e-4 * 10.0, rtol=0.03)
    assert np.std([s.roll for s in samples]) == pytest.approx(0.01, rel=0.03)
    # Allan deviation at tau = 0.5 s is N / sqrt(tau) for white noise
    tau_samples = 50
    for values, density in ((forces, 3e-3), (rates, 5e-4)):
        whole = len(values) // tau_samples * tau_samples
        means = values[:whole].reshape(-1, tau_samples, 3).mean(1)
        allan = np.sqrt(0.5 * np.mean(np.diff(means, axis=0) ** 2, axis=0))
        np.testing.assert_allclose(allan, density / math.sqrt(0.5), rtol=0.10)


@pytest.mark.slow
def test_bias_random_walk_statistics():
    walk_a, walk_g = 0.01, 1e-3
    unit = InertialUnit(rate_hz=100.0, accel_noise_density=0.0, gyro_noise_density=0.0,
                        accel_bias_std=0.0, gyro_bias_std=0.0, accel_bias_walk=walk_a,
                        gyro_bias_walk=walk_g, attitude_noise_std=0.0, seed=3)
    samples = rest_samples(unit, 20000)
    forces = np.array([s.specific_force for s in samples])
    rates = np.array([s.angular_rate for s in samples])
    # increments of a random walk over one period are N(0, K^2 dt)
    np.testing.assert_allclose(np.diff(forces, axis=0).std(0), walk_a * math.sqrt(0.01), rtol=0.03)
    np.testing.assert_allclose(np.diff(rates, axis=0).std(0), walk_g * math.sqrt(0.01), rtol=0.03)
    # and over 10 s they spread as K sqrt(10 s)
    spread = (forces[1000::1000] - forces[:-1000:1000]).ravel()
    assert spread.std() == pytest.approx(walk_a * math.sqrt(10.0), rel=0.15)


def test_turn_on_bias_is_drawn_per_run_with_the_configured_spread():
    biases = np.array([InertialUnit(seed=seed, accel_bias_std=0.05, gyro_bias_std=0.01)
                       .accel_bias for seed in range(400)])
    assert biases.std() == pytest.approx(0.05, rel=0.10)
    assert abs(biases.mean()) < 4 * 0.05 / math.sqrt(biases.size)
    gyro = np.array([InertialUnit(seed=seed, gyro_bias_std=0.01).gyro_bias for seed in range(400)])
    assert gyro.std() == pytest.approx(0.01, rel=0.10)


def test_inertial_unit_is_repeatable_by_seed():
    def forces(seed):
        return np.array([s.specific_force for s in rest_samples(InertialUnit(seed=seed), 50)])

    np.testing.assert_array_equal(forces(7), forces(7))
    np.testing.assert_array_equal(forces(np.random.default_rng(7)), forces(7))
    assert not np.array_equal(forces(7), forces(8))


def test_drain_returns_every_sample_once():
    unit = InertialUnit(rate_hz=50.0, seed=4)
    for k in range(21):  # physics steps of 10 ms over 0.2 s
        unit.read(k * DT, REST, REST, REST)
    drained = unit.drain()
    assert [s.time for s in drained] == pytest.approx([0.02 * i for i in range(11)])
    assert unit.drain() == []
    assert unit.read(0.21, REST, REST, REST) is drained[-1]  # not due: nothing new
    assert unit.drain() == []


def test_inertial_unit_refuses_bad_inputs_by_name():
    unit = InertialUnit(seed=5)
    with pytest.raises(RovlibError, match="nu_dot"):
        unit.read(0.0, REST, REST, [0, 0, math.nan, 0, 0, 0])
    with pytest.raises(RovlibError, match="nu_dot"):
        unit.read(0.0, REST, REST, np.zeros(3))
    with pytest.raises(RovlibError, match="eta"):
        unit.read(0.0, [0, 0, math.inf, 0, 0, 0], REST, REST)
    with pytest.raises(RovlibError, match="accel_noise_density"):
        InertialUnit(accel_noise_density=-1.0)
    with pytest.raises(RovlibError, match="gyro_bias_walk"):
        InertialUnit(gyro_bias_walk=math.nan)


# ---------------------------------------------------------------------------------------------
# The filter on a simulated flight
# ---------------------------------------------------------------------------------------------

def _distance(eta, floor):
    """Distance from the left optical centre to the floor z = floor along the optical axis."""
    R = rotation_matrix(*eta[3:])
    camera_z = eta[2] + (R @ MOUNT.position)[2]
    return (floor - camera_z) / (R @ MOUNT.rotation[:, 2])[2]


def _plan(t):
    """Hover, accelerate, slow down, dive and climb, turn, reverse."""
    mix = VIDEORAY_PRO3.thrusters.mix
    if t < 3.0:
        return mix()
    if t < 8.0:
        return mix(surge=3.0)
    if t < 12.0:
        return mix(surge=1.0)
    if t < 16.0:
        return mix(surge=3.0, heave=0.3)
    if t < 20.0:
        return mix(surge=3.0, heave=-0.3)
    if t < 30.0:
        return mix(surge=2.0, yaw=0.15)
    return mix(surge=-2.0)


def fly(distance0, seed=0, duration=40.0, vision=lambda t: True, plan=_plan):
    """Fly ``plan`` from rest 0.5 m above a flat floor; per frame: truth and the filter's output.

    Visual noise per component: (3 % of |v| + 1 mm/s) / sqrt(3), so that its norm is about
    3 % of the speed plus 1 mm/s; the filter is told the same.
    """
    rng = np.random.default_rng(seed)
    vehicle = Vehicle(VIDEORAY_PRO3, eta0=[0, 0, 1.0, 0, 0, 0])
    floor = (0.5 - _distance(vehicle.eta, 0.0)) / (_distance(vehicle.eta, 1.0)
                                                   - _distance(vehicle.eta, 0.0))
    unit = InertialUnit(seed=rng)
    scale = ScaleFilter(MOUNT, distance0=distance0, distance_std0=0.3,
                        relative_velocity_std=0.03 / math.sqrt(3), unit_velocity_std=0.0015)
    eta, nu = vehicle.eta, vehicle.nu
    unit.read(0.0, eta, nu, np.zeros(6))
    twists = [camera_twist(nu, MOUNT).v]
    rows = []
    for k in range(1, int(round(duration / DT)) + 1):
        previous = nu
        eta, nu = vehicle.step(plan(vehicle.t))
        unit.read(vehicle.t, eta, nu, (nu - previous) / DT)  # as a caller would: backward diff.
        twists.append(camera_twist(nu, MOUNT).v)
        if k % FRAME_STEPS:
            continue
        c = np.array(twists)
        mean = (0.5 * c[0] + c[1:-1].sum(0) + 0.5 * c[-1]) / (len(c) - 1)  # over the interval
        twists = [twists[-1]]
        distance = _distance(eta, floor)
        noisy = mean + (0.03 * np.linalg.norm(mean) + 0.001) / math.sqrt(3) * rng.standard_normal(3)
        estimate = scale.step(unit.drain(), noisy / distance if vision(vehicle.t) else None)
        rows.append((vehicle.t, distance, estimate.distance, estimate.distance_std,
                     float(np.linalg.norm(estimate.velocity - nu[:3])), estimate.ok))
    return {name: np.array(column) for name, column in
            zip(("t", "D", "D_hat", "sigma_D", "v_err", "ok"), zip(*rows))}


@pytest.mark.slow
@pytest.mark.parametrize("distance0", [0.3, 0.7])  # 40 % below and above the true 0.5 m
def test_distance_converges_once_the_vehicle_moves(distance0):
    run = fly(distance0)
    t, error = run["t"], (run["D_hat"] - run["D"]) / run["D"]
    hover = t < 3.0
    assert np.all(np.abs(error[hover]) > 0.3) and not run["ok"][hover].any()
    moving = t >= 5.0  # 2 s after the vehicle starts to move
    assert abs(error[np.argmin(np.abs(t - 5.0))]) < 0.05
    assert np.median(np.abs(error[moving])) < 0.03
    assert np.abs(error[moving]).max() < 0.10
    # consistent: the error is within 3 sigma nearly always
    assert np.mean(np.abs(run["D_hat"] - run["D"])[moving] < 3 * run["sigma_D"][moving]) > 0.95
    assert np.sqrt(np.mean(run["v_err"][moving] ** 2)) < 0.02  # m/s, at speeds up to 0.63 m/s
    # the filter assumes datasheet noise above the simulated unit's, so it claims convergence
    # later than it could: at least half of the moving time, not most of it
    assert np.mean(run["ok"][moving]) > 0.5


@pytest.mark.slow
def test_without_vision_the_velocity_drifts_and_the_distance_gets_uncertain():
    run = fly(0.3, vision=lambda t: t < 8.0)
    at = {s: int(np.argmin(np.abs(run["t"] - s))) for s in (8.0, 40.0)}
    assert run["v_err"][at[8.0]] < 0.04
    assert run["v_err"][at[40.0]] > 0.1 and run["v_err"][at[40.0]] > 5 * run["v_err"][at[8.0]]
    assert run["sigma_D"][at[40.0]] > 10 * run["sigma_D"][at[8.0]]
    assert not run["ok"][-1]
    assert np.all(np.isfinite(run["D_hat"])) and np.all(run["D_hat"] >= 0.05)


@pytest.mark.slow
def test_at_hover_the_distance_is_not_observable():
    run = fly(0.3, duration=30.0, plan=lambda t: VIDEORAY_PRO3.thrusters.mix())
    assert run["sigma_D"][-1] >= 0.97 * 0.3  # the vision corrects velocity, not distance
    assert abs(run["D_hat"][-1] - 0.3) < 0.05  # stays at its prior, the truth being 0.5 m
    assert not run["ok"].any()
    assert run["v_err"].max() < 0.01


# ---------------------------------------------------------------------------------------------
# The filter's guards
# ---------------------------------------------------------------------------------------------

def _sample(t, force=(0.0, 0.0, -GRAVITY), rate=(0.0, 0.0, 0.0), roll=0.0, pitch=0.0):
    return InertialSample(t, np.array(force, float), np.array(rate, float), roll, pitch)


def test_filter_refuses_non_finite_samples_by_field():
    scale = ScaleFilter()
    assert scale.update().reason == "no inertial samples yet"
    for field, bad in (("specific_force", dict(force=(0, math.nan, 0))),
                       ("angular_rate", dict(rate=(math.inf, 0, 0))),
                       ("roll", dict(roll=math.nan)), ("pitch", dict(pitch=math.inf))):
        with pytest.raises(RovlibError, match=field):
            scale.propagate(_sample(0.0, **bad))
    with pytest.raises(RovlibError, match="time"):
        scale.propagate(_sample(math.nan))
    scale.propagate(_sample(1.0))
    with pytest.raises(RovlibError, match="before the previous"):
        scale.propagate(_sample(0.5))
    with pytest.raises(RovlibError, match="v_unit"):
        scale.update([0.0, math.nan, 0.0])


def test_distance_is_clamped_never_nan():
    # descending at 0.5 m/s from 0.1 m: the prediction alone would go through the floor
    scale = ScaleFilter(distance0=0.1, velocity0=(0.0, 0.0, 0.5), distance_range=(0.05, 5.0))
    estimate = scale.step([_sample(0.01 * k) for k in range(101)])
    assert estimate.distance == 0.05 and not estimate.ok
    assert "clamped" in estimate.reason
    assert np.all(np.isfinite(estimate.velocity)) and math.isfinite(estimate.distance_std)
    with pytest.raises(RovlibError, match="distance_range"):
        ScaleFilter(distance_range=(1.0, 0.5))
    with pytest.raises(RovlibError, match="distance0"):
        ScaleFilter(distance0=0.0)
