"""rovlib.sim.sensors: noise statistics and bias over many seeded samples, sampling rates on a
simulation clock, compass wrapping, repeatability, refusals."""

import math

import numpy as np
import pytest

from rovlib.core.errors import RovlibError
from rovlib.sim.sensors import Compass, DepthSensor, Imu, wrap_2pi

N = 20000


def samples(sensor, eta, nu=np.zeros(6), count=N):
    """``count`` fresh samples: reads exactly one period apart."""
    return [sensor.read(k * sensor.period, eta, nu) for k in range(count)]


def check_statistics(values, mean, std):
    values = np.asarray(values)
    assert values.mean() == pytest.approx(mean, abs=5 * std / math.sqrt(N))
    assert values.std() == pytest.approx(std, rel=0.03)


def test_compass_noise_and_bias():
    compass = Compass(noise_std=0.05, bias=0.1, seed=1)
    check_statistics([s.heading for s in samples(compass, [0, 0, 0, 0, 0, 1.0])], 1.1, 0.05)


def test_imu_noise_and_rate_bias():
    imu = Imu(angle_noise_std=0.01, rate_noise_std=0.02, rate_bias=-0.05, seed=2)
    readings = samples(imu, [0, 0, 0, 0.2, -0.1, 0], [0, 0, 0, 0, 0, 0.3])
    check_statistics([s.roll for s in readings], 0.2, 0.01)
    check_statistics([s.pitch for s in readings], -0.1, 0.01)
    check_statistics([s.yaw_rate for s in readings], 0.25, 0.02)


def test_depth_noise_is_within_the_papers_20_mm():
    depth = DepthSensor(seed=3)
    values = np.array([s.depth for s in samples(depth, [0, 0, 2.5, 0, 0, 0])])
    check_statistics(values, 2.5, 0.020 / 3)
    assert np.mean(np.abs(values - 2.5) < 0.020) > 0.995
    biased = DepthSensor(noise_std=0.0, bias=0.03, seed=3)
    assert biased.read(0.0, [0, 0, 2.5, 0, 0, 0], np.zeros(6)).depth == pytest.approx(2.53)


@pytest.mark.parametrize("rate", [10.0, 3.0, 50.0])
def test_samples_are_taken_only_every_one_over_rate(rate):
    dt = 0.01
    sensor = DepthSensor(rate_hz=rate, seed=4)
    taken = []
    for k in range(301):
        t = k * dt
        sample = sensor.read(t, [0, 0, t, 0, 0, 0], np.zeros(6))
        assert sample.time <= t + 1e-12
        if not taken or sample is not taken[-1]:
            taken.append(sample)
    times = np.array([s.time for s in taken])
    # the first simulation step at or after each k / rate
    expected = np.ceil(np.arange(0.0, 3.0 + 1e-9, 1.0 / rate) / dt - 1e-6) * dt
    np.testing.assert_allclose(times, expected[expected <= 3.0 + 1e-9], atol=1e-9)
    # a sample reports the state at its own time, not the latest state
    assert taken[-1].depth == pytest.approx(taken[-1].time, abs=0.05)


def test_between_samples_the_latest_is_returned():
    imu = Imu(rate_hz=5.0, seed=5)
    first = imu.read(0.0, np.zeros(6), np.zeros(6))
    assert imu.read(0.19, np.ones(6), np.ones(6)) is first
    second = imu.read(0.2, np.ones(6), np.ones(6))
    assert second is not first and second.time == 0.2
    assert imu.latest is second


@pytest.mark.parametrize("psi, expected", [
    (-0.1, 2 * math.pi - 0.1), (7.0, 7.0 - 2 * math.pi), (2 * math.pi, 0.0),
    (-2 * math.pi, 0.0), (-1e-18, 0.0), (-13.0, -13.0 + 6 * math.pi), (0.0, 0.0),
])
def test_compass_wraps_into_0_2pi(psi, expected):
    compass = Compass(noise_std=0.0)
    heading = compass.read(0.0, [0, 0, 0, 0, 0, psi], np.zeros(6)).heading
    assert 0.0 <= heading < 2 * math.pi
    assert heading == pytest.approx(expected, abs=1e-12)
    assert 0.0 <= wrap_2pi(psi) < 2 * math.pi


def test_noisy_compass_stays_in_range_near_north():
    compass = Compass(noise_std=0.1, seed=6)
    headings = np.array([s.heading for s in samples(compass, np.zeros(6))])
    assert np.all((headings >= 0.0) & (headings < 2 * math.pi))
    assert np.mean(headings > math.pi) == pytest.approx(0.5, abs=0.02)


def test_sensors_are_repeatable_by_seed_and_accept_a_generator():
    def headings(seed):
        return [s.heading for s in samples(Compass(seed=seed), np.zeros(6), count=50)]

    a, b, c = headings(9), headings(9), headings(10)
    assert a == b and a != c
    d = headings(np.random.default_rng(9))
    assert d == a


def test_bad_inputs_are_refused_by_name():
    with pytest.raises(RovlibError, match="rate_hz"):
        Compass(rate_hz=0.0)
    with pytest.raises(RovlibError, match="noise_std"):
        DepthSensor(noise_std=-0.01)
    with pytest.raises(RovlibError, match="bias"):
        Compass(bias=float("nan"))
    sensor = DepthSensor()
    with pytest.raises(RovlibError, match="eta"):
        sensor.read(0.0, [0, 0, float("nan"), 0, 0, 0], np.zeros(6))
    sensor.read(1.0, np.zeros(6), np.zeros(6))
    with pytest.raises(RovlibError, match="before the last sample"):
        sensor.read(0.5, np.zeros(6), np.zeros(6))
    with pytest.raises(RovlibError, match="t "):
        sensor.read(float("nan"), np.zeros(6), np.zeros(6))
