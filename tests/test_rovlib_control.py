"""The rovlib controller preset (``rovlib.control.preset``; docs/design.md, § Methods) against
independent truth: hand-computed fuzzy outputs, finite differences, exact integrals, and the
simulated vehicle's true state."""

import math

import numpy as np
import pytest

from rovlib.control import preset as rovlib_control
from rovlib.live import loop, loop_settings, piloting
from rovlib.studies import tuning
from rovlib.core.errors import RovlibError
from rovlib.core.measurements import ImuSample
from rovlib.control import missions
from rovlib.control.vehicles import Readings


def test_fuzzy_pd_plus_i_by_hand():
    c = rovlib_control.FuzzyPDI("surge", (2.0, 3.0, 1.0), ki=0.5, integral_limit=0.3, dt=0.2)
    # e = 0.25 m/s -> k_e e = 0.5 (DS, degree 1), rate 0 (Z): only rule (Z, DS) -> DS fires at
    # full strength, centroid 0.5; the integral after one loop is 0.25 * 0.2 = 0.05 -> 0.025
    assert c.command(0.3, 0.25, 0.0, feedforward=0.1) == pytest.approx(0.1 + 0.5 + 0.025)
    # anti-windup: clamped at integral_limit / ki, i.e. a share of 0.3 of the command
    for _ in range(200):
        c.command(0.3, 0.05, 0.0)
    assert 0.5 * c.integral == pytest.approx(0.3)
    # saturated in the error's direction: the integral does not grow
    c.reset()
    for _ in range(10):
        assert c.command(0.3, 1.0, 0.0, feedforward=0.9) == 1.0
    assert c.integral == 0.0


def test_missing_measurement_holds_then_zero_and_rate_is_a_difference_of_measurements():
    c = rovlib_control.FuzzyPDI("distance", (1.0, 3.0, 1.25), 0.0, 0.3, dt=0.2,
                                setpoint_range=(0.1, 2.0))
    held = c.command(0.4, 0.5, 0.0)  # e = 0.5 m: F(0.5, 0) = 0.5 -> 0.625
    assert held == pytest.approx(0.625)
    assert [c.command(0.4, None, None) for _ in range(6)] == [held] * 5 + [0.0]
    assert c.command(0.4, math.nan, 0.0) == 0.0
    with pytest.raises(RovlibError, match="distance setpoint 3 is outside"):
        c.command(3.0, 0.1, 0.0)
    # ė = −dy/dt from the measurements, whatever the setpoint does (no kick on a step)
    assert c.measured_rate(0.40) is None
    assert c.measured_rate(0.43) == pytest.approx(-(0.43 - 0.40) / 0.2)
    assert c.measured_rate(None) is None
    assert c.measured_rate(0.47) == pytest.approx(-(0.47 - 0.43) / 0.4)  # over two periods


def test_heading_estimate_integrates_the_gyro_and_follows_the_compass():
    est = rovlib_control.HeadingEstimate(dt=0.2, compass_gain=0.05)
    est.update(10.0, 5.0)
    for k in range(1, 11):  # 5 deg/s for 2 s, compass exact: the estimate is exact
        value = est.update(10.0 + 5.0 * 0.2 * k, 5.0)
    assert value == pytest.approx(20.0)
    for _ in range(200):  # at rest, a compass 3 deg away (wrapped through 360) pulls it over
        value = est.update(23.0 - 360.0, 0.0)
    assert value == pytest.approx(23.0, abs=1e-3)
    assert est.update(math.nan, math.nan) == pytest.approx(value)  # nothing new: holds


def test_bad_settings_are_one_line_errors():
    with pytest.raises(RovlibError, match="unknown controller preset 'pid'; known: paper, rovlib"):
        loop_settings.LoopSettings(controller="pid").check()
    with pytest.raises(RovlibError, match="unknown gain 'kp'"):
        loop_settings.LoopSettings(controller="rovlib", gains={"kp": 1.0}).check()
    with pytest.raises(RovlibError, match="heading_scaling must be three positive"):
        rovlib_control.gains({"heading_scaling": (0.03, -1.0, 1.0)})
    with pytest.raises(RovlibError, match="yaw_share must be in"):
        rovlib_control.gains({"yaw_share": 2.0})


def test_nan_gyro_and_compass_never_reach_a_thruster():
    ctl = rovlib_control.RovlibController(0.2)  # no layout: no feedforward
    assert math.isfinite(ctl.yaw(0.0, math.nan, math.nan))
    assert math.isfinite(ctl.yaw(0.5, 0.1, math.nan))
    from rovlib.control.allocation import VIDEORAY_PRO3_THRUSTERS
    assert np.all(np.isfinite(rovlib_control.mix(VIDEORAY_PRO3_THRUSTERS, math.nan, math.nan,
                                                 math.inf)))
    readings = Readings(0.0, math.nan, 0.0, 0.0, 0.4, (ImuSample(0.0, 0.0, 0.0, math.nan),))
    assert piloting._yaw_rate(readings) is None


@pytest.mark.slow
def test_rovlib_preset_holds_surge_and_heading_on_the_true_state():
    log = loop.run(missions.scenario("constant-surge", 0.2), 24.0,
                   loop_settings.LoopSettings(measurement="truth", controller="rovlib"))
    late = log["t"] > 12
    surge_error = log["surge_m_s"][late] - 0.2
    heading_error = (log["heading_deg"][late] + 180) % 360 - 180  # setpoint 0
    # the paper's PD leaves ~ -17 mm/s here (drag offset) and swings the heading by ~1.7 deg RMS
    assert abs(surge_error.mean()) < 0.005 and surge_error.std() < 0.005
    assert np.sqrt(np.mean(heading_error ** 2)) < 0.5  # the preset's aim: <= 0.5 deg after settling
    assert np.all(np.isfinite(log["yaw_command"])) and np.all(np.isfinite(log["surge_command"]))


def test_heading_estimate_learns_a_constant_gyro_bias():
    # a gyro reading 0.2 deg/s high at rest, the compass exact at 30 deg: a first-order filter
    # (predict x + b dt, then correct by gain (c - x)) settles where the correction undoes the
    # drift, x - c = b dt (1 - gain) / gain = 0.04 * 19 = 0.76 deg off; the bias state takes it to 0
    first = rovlib_control.HeadingEstimate(dt=0.2, compass_gain=0.05)
    second = rovlib_control.HeadingEstimate(dt=0.2, compass_gain=0.05, bias_gain=0.015)
    for _ in range(3000):  # 600 s
        a = first.update(30.0, 0.2, delta_deg=0.2 * 0.2)
        b = second.update(30.0, 0.2, delta_deg=0.2 * 0.2)
    assert a - 30.0 == pytest.approx(0.2 * 0.2 * 0.95 / 0.05, rel=1e-6)
    assert b == pytest.approx(30.0, abs=1e-6)
    assert second.bias == pytest.approx(0.2, abs=1e-6)
    assert second.rate == pytest.approx(0.0, abs=1e-6)  # the derivative, bias removed


def test_gyro_heading_change_is_the_euler_rate_integral():
    from rovlib.core.measurements import InertialSample

    roll, pitch, q, r = 0.3, -0.2, 0.05, 0.4  # rad, rad/s
    samples = tuple(InertialSample(0.01 * (k + 1), np.zeros(3), np.array([0.0, q, r]), roll,
                                   pitch) for k in range(20))
    readings = Readings(0.2, 0.0, roll, pitch, 0.4, samples)
    expected = 0.2 * (q * math.sin(roll) + r * math.cos(roll)) / math.cos(pitch)  # Fossen eq. 2.29
    assert piloting.gyro_heading_change(readings, 0.0) == pytest.approx(expected, rel=1e-12)
    assert piloting.gyro_heading_change(readings, None) is None  # no previous sample: no interval
    assert piloting._yaw_rate(readings) == pytest.approx(expected / 0.2, rel=1e-12)
    nan = samples[:-1] + (InertialSample(0.2, np.zeros(3), np.array([0.0, q, math.nan]), roll,
                                         pitch),)
    assert piloting.gyro_heading_change(Readings(0.2, 0.0, roll, pitch, 0.4, nan), 0.0) is None


def test_distance_reference_ramps_and_brakes_without_integrating():
    g = rovlib_control.Gains()
    ctl = rovlib_control.RovlibController(0.2)
    ctl.up_command(0.4, 0.4)
    references = []
    for _ in range(60):  # a 0.4 -> 0.25 m step with the vehicle held still at 0.4 m
        ctl.up_command(0.25, 0.4)
        references.append(ctl._distance_reference)
    moves = -np.diff([0.4, *references])
    assert np.all(moves <= g.distance_ramp_m_s * 0.2 + 1e-12)  # never faster than the ramp
    gaps = np.array(references[:-1]) - 0.25
    # and never faster than stopping at the setpoint with the deceleration allows
    assert np.all(moves[1:] <= np.sqrt(2 * g.distance_decel_m_s2 * (gaps + 1e-12)) * 0.2 + 1e-12)
    assert references[-1] == pytest.approx(0.25)
    ctl2 = rovlib_control.RovlibController(0.2)
    ctl2.up_command(0.4, 0.4)
    for _ in range(5):  # still ramping: the 0.15 m error is never integrated
        ctl2.up_command(0.25, 0.4)
        assert ctl2.distance.integral == 0.0


def test_surge_ramp_integrates_only_once_the_reference_has_arrived():
    # a 0 -> 0.2 m/s step at 0.05 m/s² with the vehicle held at rest: the reference moves
    # 0.05 x 0.2 = 0.01 m/s a loop, so it arrives after 20 loops; meanwhile nothing is integrated
    # (the ramp is chased, not wound up), then the held 0.2 m/s error is, by the rectangle rule
    ctl = rovlib_control.RovlibController(0.2, {"surge_ramp_m_s2": 0.05})
    ctl.surge_command(0.0, 0.0)
    references = []
    for _ in range(20):
        ctl.surge_command(0.2, 0.0)
        references.append(ctl._surge_reference)
        assert ctl.surge.integral == 0.0
    assert references == pytest.approx(0.01 * np.arange(1, 21))
    for k in range(1, 4):
        ctl.surge_command(0.2, 0.0)
        assert ctl.surge.integral == pytest.approx(0.2 * 0.2 * k)


def test_a_missing_yaw_demand_turns_no_thruster_differentially():
    # no yaw demand (None, NaN, inf) is no yaw: the VideoRay's port and starboard thrusters (the
    # first two, at -l and +l on the same forward axis) then push alike, so no torque about z
    from rovlib.control.allocation import VIDEORAY_PRO3_THRUSTERS as layout
    assert [t.name for t in layout.thrusters[:2]] == ["port", "starboard"]
    for yaw in (None, math.nan, math.inf):
        port, starboard, _ = rovlib_control.mix(layout, 0.3, yaw, 0.1)
        assert port == starboard and port > 0
    port, starboard, _ = rovlib_control.mix(layout, 0.3, 0.2, 0.1)  # and a real one does turn
    assert port != starboard


def test_the_least_iae_of_a_step_is_the_triangle_a_rate_limited_chase_leaves():
    from rovlib.control.missions import Scenario

    rates = {"heading": 45.0}
    step = tuning.step_scenario("heading", 40.0)  # 0 -> 90 deg at 2 s
    # |Δ|²/(2v): the error falls from 90° to 0 at 45 °/s, a triangle of 2 s x 90°
    assert tuning.least_iae(step, "heading", rates) == pytest.approx(90.0)
    # held only 1 s: a trapezoid 1 s long from 90° to 45°
    assert tuning.least_iae(step, "heading", rates, duration=3.0) == pytest.approx(67.5)
    # the shortest way round: 350° -> 10° is a 20° step
    wrap = Scenario("wrap", None, ("heading",), 0.1, 10.0, "",
                    lambda t: (350.0 if t < 5 else 10.0, 0.1, 0.4))
    assert tuning.least_iae(wrap, "heading", rates) == pytest.approx(20.0 ** 2 / 90.0)
    rise = Scenario("rise", None, ("distance",), 0.1, 10.0, "",
                    lambda t: (0.0, 0.1, 0.4 if t < 5 else 0.5))
    assert tuning.least_iae(rise, "distance", {"distance_up": 0.2, "distance_down": 1.0}) == \
        pytest.approx(0.1 ** 2 / 0.4)


@pytest.mark.slow
@pytest.mark.parametrize("quantity", ["heading", "surge", "distance"])
def test_no_flown_step_beats_the_vehicles_top_rates(quantity):
    # the truth: closed-loop flights of the simulated vehicle under both presets
    floor = tuning.least_iae(tuning.step_scenario(quantity, 25.0), quantity)
    assert floor > 0
    for preset in ("paper", "rovlib"):
        assert tuning.step_response(quantity, duration=25.0, preset=preset)[1] > floor
