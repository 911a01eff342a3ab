"""rovlib.sim.thrusters against independent truth: the analytic first-order step response of the
propellers, their saturation, and the lag's rate that the vehicle's integrator uses (the thrust law
and the mixing are tests/test_allocation.py; the lag through the vehicle, tests/test_sim_vehicle.py)."""

import math

import numpy as np
import pytest

from rovlib.control.allocation import VIDEORAY_PRO3_THRUSTERS, ThrusterLayout, ThrusterSpec
from rovlib.core.errors import RovlibError
from rovlib.sim.thrusters import PropellerLag, Thrusters

VR = VIDEORAY_PRO3_THRUSTERS


def test_propeller_speed_and_commands_saturate():
    thrusters = Thrusters(VR)
    for _ in range(200):
        thrusters.step([5.0, -3.0, 1.5], 0.01)
    np.testing.assert_allclose(thrusters.n, VR.n_max * np.array([1, -1, 1]), rtol=1e-6)


def test_lag_reaches_63_percent_at_one_time_constant():
    T = VR.thrusters[0].time_constant
    dt = T / 1000
    thrusters = Thrusters(VR)
    times, speeds = [0.0], [0.0]
    for k in range(1, 3001):
        thrusters.step([0.8, 0.8, 0.8], dt)
        times.append(k * dt)
        speeds.append(thrusters.n[0])
    target = 0.8 * VR.n_max[0]
    analytic = target * (1 - np.exp(-np.array(times) / T))
    np.testing.assert_allclose(speeds, analytic, rtol=1e-9, atol=1e-9)
    crossing = times[int(np.argmax(np.array(speeds) >= (1 - math.exp(-1)) * target))]
    assert crossing == pytest.approx(T, abs=2 * dt)  # first sample at or past 63 %


def test_a_thruster_without_lag_follows_its_command_at_once():
    spec = ThrusterSpec("quick", (0, 0, 0), (1, 0, 0), 1.0, 1.0, 1.0, 0.0)
    thrusters = Thrusters(ThrusterLayout("one", (spec,)))
    thrusters.step([0.5], 0.01)
    assert thrusters.n[0] == 0.5


def test_lag_rate_is_the_first_order_law_and_zero_without_lag():
    spec = ThrusterSpec("quick", (0, 0, 0), (1, 0, 0), 1.0, 1.0, 2.0, 0.0)
    layout = ThrusterLayout("mixed", (VR.thrusters[0], spec))
    n, commands = np.array([30.0, 0.5]), np.array([0.5, 1.0])
    rate = PropellerLag(layout).n_dot(n, commands)
    T = VR.thrusters[0].time_constant
    assert rate[0] == pytest.approx((0.5 * VR.n_max[0] - 30.0) / T, rel=1e-15)
    assert rate[1] == 0.0


def test_bad_step_is_refused():
    with pytest.raises(RovlibError, match="dt"):
        Thrusters(VR).step([0, 0, 0], 0.0)
    with pytest.raises(RovlibError, match="thruster commands"):
        Thrusters(VR).step([0, 0], 0.01)
    with pytest.raises(RovlibError, match="thruster commands"):
        Thrusters(VR).step([0.0, 0.0, float("inf")], 0.01)
