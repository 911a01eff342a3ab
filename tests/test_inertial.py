"""rovlib.sim.sensors.InertialUnit and rovlib.methods.inertial.ScaleFilter.

Truth is independent of the code under test: the specific force from second differences of the
simulated NED position, f = Rᵀ (p̈ − g_n); the axis distance from the flat floor's geometry; the
unit-distance velocity from ``camera_twist`` of the true body twist.
"""

import math

import numpy as np
import pytest
from scipy import stats

from rovlib.methods.inertial import ScaleFilter
from rovlib.core.errors import RovlibError
from rovlib.core import kinematics
from rovlib.core.kinematics import rotation_matrix
from rovlib.core.measurements import InertialSample
from rovlib.calibration.rig import Mount
from rovlib.sim.camera import camera_twist
from rovlib.sim.sensors import (ACCEL_BIAS_WALK, ACCEL_NOISE_DENSITY, ACCEL_TURN_ON_BIAS_STD,
                                ATTITUDE_NOISE_STD, GRAVITY, InertialUnit)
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
    3 % of the speed plus 1 mm/s; the filter is told the same (isotropic, at every speed: this
    world's front end does not fail as the rendered one does beyond 1 /s).
    """
    rng = np.random.default_rng(seed)
    vehicle = Vehicle(VIDEORAY_PRO3, eta0=[0, 0, 1.0, 0, 0, 0])
    floor = (0.5 - _distance(vehicle.eta, 0.0)) / (_distance(vehicle.eta, 1.0)
                                                   - _distance(vehicle.eta, 0.0))
    unit = InertialUnit(seed=rng)
    scale = ScaleFilter(MOUNT, distance0=distance0, distance_std0=0.3,
                        relative_velocity_std=0.03 / math.sqrt(3),
                        cross_velocity_std=0.03 / math.sqrt(3), unit_velocity_std=0.0015,
                        velocity_range=100.0)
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
    # m/s, at speeds up to 0.63 m/s (measured 0.021 and 0.023: the most, 44 mm/s, in the heave
    # legs, where D was 7 % low, within its 1.2 sigma)
    assert np.sqrt(np.mean(run["v_err"][moving] ** 2)) < 0.025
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
    assert estimate.distance == pytest.approx(0.05, rel=1e-12) and not estimate.ok
    assert "clamped" in estimate.reason
    assert np.all(np.isfinite(estimate.velocity)) and math.isfinite(estimate.distance_std)
    with pytest.raises(RovlibError, match="distance_range"):
        ScaleFilter(distance_range=(1.0, 0.5))
    with pytest.raises(RovlibError, match="distance0"):
        ScaleFilter(distance0=0.0)


# ---------------------------------------------------------------------------------------------
# Consistency: Monte Carlo NEES and NIS against the truth, bounds from the chi-square law
# ---------------------------------------------------------------------------------------------
# Seeded flights whose truth is in closed form: level flight (roll = pitch = 0) over a flat floor,
# the body velocity ν(t) = (u, 0, w, 0, 0, r) a smooth function of time, η integrated from it by
# the midpoint rule at 10 ms, the inertial unit sampled at 100 Hz from (η, ν, ν̇) with ν̇ exact,
# and at 5 Hz a visual
# measurement: the left camera's true mean twist over the interval (``interval_twist`` of its
# poses) over the true D at the frame, plus noise. The filter never sees the truth.

FRAME_S = 0.2
# the monocular front end's noise as measured on rendered pool flights (rovlib.methods.inertial,
# VISUAL_NOISE): per camera axis (sideways x, along-track y, optical axis z), relative to |v_unit|
# and a floor, combined in quadrature
MEASURED_VISION = ((0.012, 0.004), (0.026, 0.004), (0.0035, 0.001))
TOLD_THE_UNIT = dict(accel_noise_density=ACCEL_NOISE_DENSITY, gravity=GRAVITY,
                     attitude_noise_std=ATTITUDE_NOISE_STD, accel_bias_walk=ACCEL_BIAS_WALK,
                     accel_bias_std0=ACCEL_TURN_ON_BIAS_STD, distance_walk=1e-4)


def _ramp(t, t0=1.0, rise=2.0, speed=0.2):
    """(u, u̇): 0 until t0, then a cosine ramp to ``speed`` over ``rise`` s (a smooth start)."""
    if t <= t0:
        return 0.0, 0.0
    if t >= t0 + rise:
        return speed, 0.0
    phase = math.pi * (t - t0) / rise
    return speed * 0.5 * (1 - math.cos(phase)), speed * 0.5 * math.pi / rise * math.sin(phase)


def _swing(t, amplitude=0.08, period=2.0, t0=3.0):
    """(Δu, Δu̇): the loop's Excitation, the speed swung about its cruise after t0."""
    if t <= t0:
        return 0.0, 0.0
    phase = 2 * math.pi * (t - t0) / period
    return amplitude * math.sin(phase), amplitude * 2 * math.pi / period * math.cos(phase)


def _sine(t, amplitude, period):
    phase = 2 * math.pi * t / period
    return amplitude * math.sin(phase), amplitude * 2 * math.pi / period * math.cos(phase)


PROFILES = {  # t -> (u, u̇, w, ẇ, r, ṙ)
    "constant surge": lambda t: (*_ramp(t), 0.0, 0.0, 0.0, 0.0),
    "swinging surge": lambda t: (*np.add(_ramp(t), _swing(t)), 0.0, 0.0, 0.0, 0.0),
    "turning and heaving": lambda t: (*_ramp(t), *_sine(t, 0.05, 10.0), *_sine(t, 0.3, 15.0)),
}


def _left_pose(eta):
    R = rotation_matrix(*eta[3:]) @ MOUNT.rotation
    return R, eta[:3] + rotation_matrix(*eta[3:]) @ MOUNT.position


def monte_carlo(profile, seeds, duration=30.0, vision_noise="measured", **options):
    """Per run and frame: the error of ℓ = ln D and its σ, the NIS of the update, and the
    scaled twist's error with its covariance. ``vision_noise`` "measured" (MEASURED_VISION) or
    "told" (drawn from the filter's own model)."""
    floor = 2.0
    nu_of = PROFILES[profile]
    out = {"l_err": [], "l_std": [], "nis": [], "twist_nees": [], "twist_err": [],
           "twist_bound": [], "speed": [], "t": None}
    for seed in seeds:
        rng = np.random.default_rng(seed)
        unit = InertialUnit(seed=rng)
        eta = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        eta[2] = floor - 0.4 * MOUNT.rotation[2, 2] - MOUNT.position[2]  # D = 0.4 m at the start
        scale = ScaleFilter(MOUNT, distance0=0.5, distance_std0=0.2, **options)
        pose = _left_pose(eta)
        rows = {k: [] for k in out if k != "t"}
        times = []
        for k in range(int(round(duration / 0.01)) + 1):
            t = k * 0.01
            u, du, w, dw, r, dr = (float(x) for x in nu_of(t))
            nu = np.array([u, 0.0, w, 0.0, 0.0, r])
            unit.read(t, eta, nu, np.array([du, 0.0, dw, 0.0, 0.0, dr]))
            if k and k % 20 == 0:  # a frame
                new = _left_pose(eta)
                twist = kinematics.interval_twist(*pose, *new, FRAME_S)[:3]
                pose = new
                D = (floor - new[1][2]) / new[0][2, 2]
                m = twist / D
                if vision_noise == "measured":
                    n = np.linalg.norm(m)
                    noise = np.array([math.hypot(a * n, b) for a, b in MEASURED_VISION])
                    seen = m + noise * rng.standard_normal(3)
                else:
                    seen = rng.multivariate_normal(m, scale.visual_noise(m))  # any axes
                estimate = scale.step(unit.drain(), seen)
                times.append(t)
                rows["l_err"].append(math.log(estimate.distance / D))
                rows["l_std"].append(scale.relative_distance_std)
                nis = math.nan
                if scale.innovation is not None and not scale.rejected:
                    residual, S = scale.innovation
                    nis = float(residual @ np.linalg.solve(S, residual))
                rows["nis"].append(nis)
                error = estimate.distance * seen - twist
                C = scale.scaled_velocity_covariance(seen)
                rows["twist_nees"].append(float(error @ np.linalg.solve(C, error)))
                rows["twist_err"].append(float(np.linalg.norm(error)))
                rows["twist_bound"].append(2.0 * math.sqrt(np.trace(C)))
                rows["speed"].append(float(np.linalg.norm(twist)))
            # η̇ = J(η) ν over the next 10 ms, by the midpoint rule (level: R = R_z(ψ))
            u, _, w, _, r, _ = nu_of(t + 0.005)
            psi = eta[5] + 0.005 * r
            eta += 0.01 * np.array([u * math.cos(psi), u * math.sin(psi), w, 0.0, 0.0, r])
        for key, values in rows.items():
            out[key].append(values)
        out["t"] = np.array(times)
    return {k: (np.array(v) if k != "t" else v) for k, v in out.items()}


MC_SEEDS = range(10)
MC_DURATION_S = 20.0
MC_CASES = {  # name: (profile, vision noise, filter options)
    "told, constant": ("constant surge", "told", TOLD_THE_UNIT),
    "told, swinging": ("swinging surge", "told", TOLD_THE_UNIT),
    "told, turning": ("turning and heaving", "told", TOLD_THE_UNIT),
    "told, ungated": ("constant surge", "told", {**TOLD_THE_UNIT, "min_accel_snr": 0.0}),
    "datasheet, swinging": ("swinging surge", "measured", {}),
}


@pytest.fixture(scope="module")
def consistency():
    return {name: monte_carlo(profile, MC_SEEDS, MC_DURATION_S, vision, **options)
            for name, (profile, vision, options) in MC_CASES.items()}


def _anees(run):
    """The average NEES of ℓ over the runs at each frame from 2 s on, and its 95 % chi-square
    bounds (n runs: n ANEES ~ χ²(n) for a consistent filter)."""
    late = run["t"] >= 2.0
    anees = ((run["l_err"] / run["l_std"]) ** 2).mean(axis=0)[late]
    n = run["l_err"].shape[0]
    low, high = stats.chi2.ppf([0.025, 0.975], n) / n
    return anees, low, high


@pytest.mark.slow
@pytest.mark.parametrize("case", ["told, constant", "told, swinging", "told, turning"])
def test_told_the_units_noise_the_distance_is_consistent(consistency, case):
    # the filter told the simulated unit's own noise (and the visual noise it assumes): the
    # average NEES of ln D within its chi-square bounds at nearly every frame, about 1 on average
    run = consistency[case]
    anees, low, high = _anees(run)
    inside = np.mean((anees >= low) & (anees <= high))
    print(f"{case}: ANEES of ln D {anees.mean():.2f}, inside [{low:.2f}, {high:.2f}] at "
          f"{inside:.0%} of the frames; sigma_D/D median {np.median(run['l_std']):.3f}")
    assert inside >= 0.90
    assert 0.6 < anees.mean() < 1.5
    # the update's NIS and the scaled twist's NEES (3 dof each), averaged over the runs at each
    # frame: not overconfident, below the upper bound nearly always (the NIS is under 3 because
    # the interval's mean velocity varies less than its end, which the update takes instead)
    n = run["l_err"].shape[0]
    bound = stats.chi2.ppf(0.975, 3 * n) / n
    nis, twist = np.nanmean(run["nis"], axis=0), run["twist_nees"].mean(axis=0)
    print(f"  NIS {np.nanmean(nis):.2f}, scaled twist NEES {twist.mean():.2f} (3 if exact)")
    assert np.mean(nis <= bound) >= 0.95 and np.mean(twist <= bound) >= 0.95


@pytest.mark.slow
def test_without_the_gate_noise_drives_the_distance_up(consistency):
    # errors in variables (rovlib.methods.inertial): with every interval's noisy velocity change
    # in the scale's Jacobian, D drifts upwards at constant speed while its sigma shrinks
    gated, ungated = consistency["told, constant"], consistency["told, ungated"]
    anees, _, high = _anees(ungated)
    end = ungated["t"][ungated["t"] >= 2.0] >= MC_DURATION_S - 5.0
    print(f"ungated: ANEES of ln D {anees[end].mean():.1f} over the last 5 s (upper bound "
          f"{high:.2f}), ln D {ungated['l_err'][:, -1].mean():+.3f} on average at {MC_DURATION_S:g} s")
    assert anees[end].mean() > 2 * high
    assert ungated["l_err"][:, -1].mean() > 0.05  # D more than 5 % high, on average
    assert abs(gated["l_err"][:, -1].mean()) < 2 * gated["l_std"][:, -1].mean() / math.sqrt(
        len(MC_SEEDS))  # the gated filter: no bias beyond its own spread


@pytest.mark.slow
def test_told_the_datasheet_the_filter_is_conservative_and_its_valid_twists_right(consistency):
    # the default noise model (the datasheet's, larger than the simulated unit's) and the front
    # end's measured visual noise: never overconfident; while the speed swings (the loop's
    # Excitation) the scaled twist turns valid, and within max(20 mm/s, 10 %) when it is
    run = consistency["datasheet, swinging"]
    anees, _, high = _anees(run)
    assert np.mean(anees <= high) >= 0.95
    late = run["t"] >= 10.0
    tolerance = np.maximum(0.020, 0.10 * run["speed"])
    valid = (run["twist_bound"] <= tolerance)[:, late]
    wrong = (run["twist_err"] > tolerance)[:, late]
    print(f"datasheet, swinging: ANEES of ln D {anees.mean():.2f}; valid {valid.mean():.0%}, wrong "
          f"of valid {wrong[valid].mean():.1%}; sigma_D/D median {np.median(run['l_std'][:, late]):.3f}")
    assert valid.mean() > 0.4
    assert wrong[valid].sum() <= 0.05 * valid.sum()
