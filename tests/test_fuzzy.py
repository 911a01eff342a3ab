"""rovlib.control.fuzzy against scikit-fuzzy (the reference), Table 1 read cell by cell, and closed loops on
plants written out here (Euler integration, controller sampled every 0.2 s)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rovlib.control import fuzzy
from rovlib.core.errors import RovlibError

TERMS = ["UD", "US", "Z", "DS", "DD"]
PEAK = {"UD": -1.0, "US": -0.5, "Z": 0.0, "DS": 0.5, "DD": 1.0}
# Table 1 of the paper, typed in again here: rows de/dt, columns e (UD, US, Z, DS, DD).
PRINTED = """UD UD US US Z
             UD UD US Z DS
             US US Z DS DS
             US Z DS DD DD
             Z DS DS DD DD"""
TABLE = [row.split() for row in PRINTED.splitlines()]
TOLERANCE = 0.01 * 2 * fuzzy.OUTPUT_CEILING  # 1 % of the output's reachable range [-5/6, 5/6]


@pytest.fixture(scope="module")
def surface():
    return fuzzy.lookup_surface()


@pytest.fixture(scope="module")
def sim():
    return fuzzy.reference_controller()


def test_module_table_is_the_printed_table():
    assert [list(row) for row in fuzzy.TABLE_1] == TABLE
    assert [[fuzzy.TERMS[i] for i in row] for row in fuzzy.RULE_INDEX] == TABLE
    with pytest.raises(ValueError):  # the rule base the controllers share cannot be edited in place
        fuzzy.RULE_INDEX[0, 0] = 4
    assert list(fuzzy.TERMS) == TERMS
    assert fuzzy.PEAKS == tuple(PEAK[t] for t in TERMS)


def test_lookup_nodes_are_the_exact_inference(surface):
    e, de = np.meshgrid(surface.axis, surface.axis)
    assert surface.values.shape == (401, 401)
    np.testing.assert_allclose(surface.values, fuzzy.mamdani(e, de), atol=1e-12)


@pytest.mark.slow
def test_lookup_agrees_with_skfuzzy_on_the_grid(surface, sim):
    stride = 8  # every 8th node of 401 (51 x 51, edges included); skfuzzy takes ~0.3 ms a point
    nodes = surface.axis[::stride]
    e, de = np.meshgrid(nodes, nodes)
    reference = fuzzy.reference_output(e, de, sim)
    lookup = np.array([[surface(a, b) for a, b in zip(ra, rb)] for ra, rb in zip(e, de)])
    assert np.abs(lookup - reference).max() <= TOLERANCE
    assert np.abs(surface.values[::stride, ::stride] - reference).max() < 1e-6


def test_lookup_agrees_with_skfuzzy_at_random_off_grid_points(surface, sim):
    rng = np.random.default_rng(20211213)
    points = rng.uniform(-1.15, 1.15, size=(1000, 2))  # beyond the edges too: both saturate
    reference = fuzzy.reference_output(points[:, 0], points[:, 1], sim)
    lookup = np.array([surface(a, b) for a, b in points])
    assert np.abs(lookup - reference).max() <= TOLERANCE
    assert np.abs(lookup - reference).max() < 2e-3  # measured 5e-4 at 401 x 401
    np.testing.assert_allclose(surface.evaluate(points[:, 0], points[:, 1]), lookup, atol=1e-15)


def test_skfuzzy_array_mode_matches_its_scalar_compute(sim):
    rng = np.random.default_rng(5)
    points = rng.uniform(-1, 1, size=(6, 2))
    array = fuzzy.reference_output(points[:, 0], points[:, 1], sim)
    scalar = [fuzzy.reference_output(a, b, sim) for a, b in points]
    np.testing.assert_allclose(array, scalar, atol=1e-12)
    assert isinstance(scalar[0], float)


@pytest.mark.parametrize("i_de", range(5))
@pytest.mark.parametrize("i_e", range(5))
def test_rule_centres_give_table_1_term(i_e, i_de, sim):
    expected = TABLE[i_de][i_e]
    u = fuzzy.reference_output(PEAK[TERMS[i_e]], PEAK[TERMS[i_de]], sim)
    nearest = min(TERMS, key=lambda t: abs(PEAK[t] - u))
    assert nearest == expected
    assert u * PEAK[expected] > 0 if expected != "Z" else abs(u) < 1e-12
    # one rule fires alone: inner terms give their peak, outer ones the centroid of a half triangle
    assert u == pytest.approx(PEAK[expected] if abs(PEAK[expected]) < 1
                              else math.copysign(5 / 6, PEAK[expected]), abs=1e-9)


def test_output_ceiling_is_five_sixths(sim):
    assert fuzzy.OUTPUT_CEILING == pytest.approx(5 / 6)
    assert fuzzy.reference_output(1.0, 1.0, sim) == pytest.approx(5 / 6)
    assert fuzzy.reference_output(-3.0, -3.0, sim) == pytest.approx(-5 / 6)


def test_table_1_is_odd_and_symmetric_in_e_and_de():
    for i in range(5):
        for j in range(5):
            assert TERMS.index(TABLE[4 - i][4 - j]) == 4 - TERMS.index(TABLE[i][j])
            assert TABLE[i][j] == TABLE[j][i]


def test_surface_is_odd_and_symmetric(surface):
    v = surface.values
    np.testing.assert_allclose(v, -v[::-1, ::-1], atol=1e-12)
    np.testing.assert_allclose(v, v.T, atol=1e-12)
    assert abs(v[200, 200]) < 1e-15


def test_first_and_third_quadrant_signs(surface):
    a = surface.axis
    v = surface.values
    assert (v[np.ix_(a > 0, a > 0)] > 0).all() and (v[np.ix_(a < 0, a < 0)] < 0).all()
    assert (v[np.ix_(a >= 0, a >= 0)] >= -1e-15).all()  # 0 on the axes, up to rounding


def test_documented_cells_where_table_1_is_not_the_diagonal_table(sim):
    # the diagonal (e + de) table gives DD/UD here; Table 1 gives DS/US
    for e, de, term in [(1.0, 0.0, "DS"), (0.0, 1.0, "DS"), (-1.0, 0.0, "US"), (0.0, -1.0, "US")]:
        assert TABLE[TERMS.index(min(TERMS, key=lambda t: abs(PEAK[t] - de)))][
            TERMS.index(min(TERMS, key=lambda t: abs(PEAK[t] - e)))] == term
        assert fuzzy.reference_output(e, de, sim) == pytest.approx(PEAK[term])
    assert fuzzy.reference_output(0.5, 0.5, sim) == pytest.approx(5 / 6)  # same e + de, DD
    # so a large error alone asks for half thrust: flat from e = DS to e = DD at de = Z
    for e in np.linspace(0.5, 1.5, 11):
        assert fuzzy.mamdani(e, 0.0) == pytest.approx(0.5)


def test_mamdani_exact_centroid_against_a_fine_numerical_integral():
    rng = np.random.default_rng(2)
    y = np.linspace(-1, 1, 200001)
    for e, de in rng.uniform(-1, 1, size=(20, 2)):
        strength = fuzzy.activations(e, de)
        mu = np.max(np.minimum(strength[:, None], fuzzy.membership(y).T), axis=0)
        w = np.full_like(y, y[1] - y[0])
        w[[0, -1]] /= 2  # trapezoid rule
        assert fuzzy.mamdani(e, de) == pytest.approx(np.sum(w * y * mu) / np.sum(w * mu),
                                                     abs=1e-8)


def test_membership_is_a_partition_of_unity_and_saturates():
    x = np.linspace(-3, 3, 601)
    mu = fuzzy.membership(x)
    np.testing.assert_allclose(mu.sum(axis=-1), 1.0)
    assert (mu[x <= -1, 0] == 1).all() and (mu[x >= 1, 4] == 1).all()


# --- the controller --------------------------------------------------------------------------

def test_positive_error_gives_positive_command_for_every_preset():
    for preset in fuzzy.PRESETS.values():
        c = preset.controller()
        assert c.command(0.01) > 0
        c.reset()
        assert c.command(-0.01) < 0


def test_command_from_setpoint_and_measurement_equals_command_from_error():
    a, b = fuzzy.SURGE.controller(), fuzzy.SURGE.controller()
    for sp, y in [(0.2, 0.0), (0.2, 0.05), (0.2, 0.12), (-0.1, 0.3)]:
        assert a.command(sp, y) == b.command(sp - y)


def test_output_is_scaled_lookup_and_saturates_beyond_the_universe():
    c = fuzzy.DISTANCE.controller(output_limit=10.0)  # lift the clip to see k_u
    assert c.command(1.0) == pytest.approx(1.25 * 0.5)  # e = DD, de = 0 -> DS
    big = fuzzy.SURGE.controller()
    big.command(0.5)
    assert big.command(10.0) == pytest.approx(5 / 6)  # e and de far beyond the edges
    assert big.command(-100.0) == pytest.approx(-5 / 6)
    clipped = fuzzy.DISTANCE.controller()
    clipped.command(0.0)
    assert clipped.command(5.0) == 1.0  # 1.25 * 5/6 clipped to the default limit 1


def test_derivative_from_the_second_call():
    c = fuzzy.SURGE.controller(dt=0.2)
    first = c.command(0.1)
    assert c.last_derivative == 0.0
    assert first == pytest.approx(fuzzy.mamdani(2 * 0.1, 0.0), abs=1e-3)
    second = c.command(0.12)
    assert c.last_derivative == pytest.approx(0.1)
    assert second == pytest.approx(fuzzy.mamdani(2 * 0.12, 3 * 0.1), abs=1e-3)
    c.reset()
    c.command(0.12)
    assert c.last_derivative == 0.0


def test_heading_wraps_error_and_its_increment():
    c = fuzzy.HEADING.controller()
    c.command(170.0, -170.0)  # 340 deg the long way, 20 deg short: turn negative
    assert c.last_error == pytest.approx(-20.0) and c.last_command < 0
    c.command(-179.0, 179.0)  # error 2 deg; increment from -20 is +22, not -338
    assert c.last_error == pytest.approx(2.0)
    assert c.last_derivative == pytest.approx(22.0 / 0.2)
    assert fuzzy.wrap_degrees(180.0) == 180.0 and fuzzy.wrap_degrees(-180.0) == 180.0
    assert fuzzy.wrap_degrees(540.0 + 10.0) == pytest.approx(-170.0)
    assert fuzzy.HEADING.controller().command(1e4, 0.0) != 0  # any setpoint angle is accepted


def run_loop(controller, derivative, state, setpoint, seconds, h=0.01, wrap=False):
    """Controller every controller.dt, plant x' = derivative(x, u) by Euler steps of h."""
    x = np.array(state, float)
    steps = int(round(controller.dt / h))
    out = []
    for _ in range(int(round(seconds / controller.dt))):
        u = controller.command(setpoint, float(x[0]))
        assert math.isfinite(u) and abs(u) <= controller.output_limit
        for _ in range(steps):
            x = x + h * np.asarray(derivative(x, u))
        if wrap:
            x[0] = (x[0] + 180.0) % 360.0 - 180.0
        out.append(float(x[0]))
    return np.array(out)


@pytest.mark.slow
def test_surge_loop_on_first_order_plant_settles_at_the_pd_fixed_point(sim):
    T, g, r = 5.0, 0.2, 0.2  # full command holds 1 m/s against drag
    x = run_loop(fuzzy.SURGE.controller(), lambda s, u: -s / T + g * u, [0.0], r, 40.0)
    assert np.ptp(x[-25:]) < 1e-4  # settled, no limit cycle
    # no integral action: the speed stops where drag balances the command, x = gT·F(k_e(r - x), 0)
    xs = [0.0, r]
    for _ in range(60):  # bisection on skfuzzy's static map
        mid = 0.5 * (xs[0] + xs[1])
        excess = mid - g * T * fuzzy.reference_output(2.0 * (r - mid), 0.0, sim)
        xs[excess > 0] = mid
    assert x[-1] == pytest.approx(xs[0], abs=2e-3)
    assert 0.12 < x[-1] < r  # about 0.14: a 30 % shortfall, documented


def test_surge_loop_on_high_gain_first_order_plant_settles_near_the_setpoint():
    T, g, r = 20.0, 0.25, 0.2  # gT = 5 (little drag at these speeds)
    x = run_loop(fuzzy.SURGE.controller(), lambda s, u: -s / T + g * u, [0.0], r, 150.0)
    assert np.ptp(x[-25:]) < 1e-4
    assert x[-1] == pytest.approx(r, rel=0.1)


def test_distance_loop_on_integrating_plant_settles_on_the_setpoint():
    x = run_loop(fuzzy.DISTANCE.controller(), lambda s, u: [0.15 * u], [1.0], 0.5, 60.0)
    assert x[-1] == pytest.approx(0.5, abs=1e-3) and np.ptp(x[-25:]) < 1e-3
    # with inertia (1 s velocity lag) and a stronger thruster it still settles
    x = run_loop(fuzzy.DISTANCE.controller(), lambda s, u: [s[1], -s[1] + 0.4 * u],
                 [1.0, 0.0], 0.5, 60.0)
    assert x[-1] == pytest.approx(0.5, abs=1e-3) and np.ptp(x[-25:]) < 1e-3


def test_distance_derivative_path_oscillates_above_its_gain_bound():
    # documented: k_u k_d g > 1 on an integrating plant gives a period-2 cycle of about ±k_u/2
    c = fuzzy.DISTANCE.controller()
    x = run_loop(c, lambda s, u: [0.4 * u], [1.0], 0.5, 40.0)  # k_u k_d g = 1.5
    commands = []
    for _ in range(6):
        commands.append(c.command(0.5, x[-1]))
        x = np.append(x, x[-1] + 0.2 * 0.4 * commands[-1])
    assert np.ptp(x[-20:]) > 0.01
    assert all(a * b < 0 for a, b in zip(commands, commands[1:]))  # sign flips every period
    assert np.abs(commands).min() == pytest.approx(1.25 / 2, abs=0.05)


def test_heading_loop_turns_the_short_way_across_180():
    x = run_loop(fuzzy.HEADING.controller(), lambda s, u: [30.0 * u], [-170.0], 170.0, 30.0,
                 wrap=True)
    assert np.abs(x).min() > 160.0  # never passes through 0
    assert (x[-1] - 170.0 + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=0.05)


# --- safety ----------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [None, math.nan, math.inf, -math.inf, np.float64("nan")])
def test_invalid_measurement_holds_last_command_then_gives_zero(bad):
    c = fuzzy.SURGE.controller(dt=0.2, hold_limit=1.0)
    u = c.command(0.2, 0.05)
    assert u > 0
    held = [c.command(0.2, bad) for _ in range(5)]  # 0.2 .. 1.0 s without a measurement
    assert held == [u] * 5 and c.holding
    assert c.command(0.2, bad) == 0.0  # 1.2 s > hold_limit: safe command
    assert c.command(0.2, bad) == 0.0
    fresh = c.command(0.2, 0.05)
    assert not c.holding and c.last_derivative == 0.0  # derivative restarts after a timeout
    assert fresh == pytest.approx(u)


def test_invalid_measurement_before_any_valid_one_gives_zero():
    c = fuzzy.HEADING.controller()
    assert c.command(10.0, None) == 0.0
    assert c.command(math.nan) == 0.0


def test_short_gap_keeps_derivative_over_the_elapsed_time():
    c = fuzzy.SURGE.controller(dt=0.2)
    c.command(0.10)
    c.command(None)
    c.command(None)
    c.command(0.13)
    assert c.last_derivative == pytest.approx(0.03 / 0.6)


def test_zero_hold_limit_gives_zero_at_once():
    c = fuzzy.SURGE.controller(hold_limit=0.0)
    c.command(0.2, 0.0)
    assert c.command(0.2, None) == 0.0


@pytest.mark.parametrize("preset, setpoint", [(fuzzy.SURGE, 0.6), (fuzzy.SURGE, -0.51),
                                              (fuzzy.DISTANCE, 0.05), (fuzzy.DISTANCE, 2.5)])
def test_setpoint_outside_range_raises_naming_it(preset, setpoint):
    with pytest.raises(RovlibError, match=rf"{preset.name} setpoint .* outside \["):
        preset.controller().command(setpoint, 0.3)


def test_setpoint_must_be_finite_and_ranges_are_parameters():
    with pytest.raises(RovlibError, match="heading setpoint must be finite"):
        fuzzy.HEADING.controller().command(math.nan, 0.0)
    with pytest.raises(RovlibError, match="setpoint must be a number"):
        fuzzy.HEADING.controller().command(None, 0.0)
    wide = fuzzy.SURGE.controller(setpoint_range=(-1.0, 1.0))
    assert wide.command(0.9, 0.0) > 0
    assert fuzzy.FuzzyPD((1, 1, 1)).command(1e6, 0.0) > 0  # no range: any finite setpoint
    with pytest.raises(RovlibError, match="setpoint_range"):
        fuzzy.FuzzyPD((1, 1, 1), setpoint_range=(1.0, 0.0))


def test_measurement_that_is_not_a_number_raises():
    with pytest.raises(RovlibError, match="surge measurement must be a number"):
        fuzzy.SURGE.controller().command(0.2, "fast")


@pytest.mark.parametrize("scaling, match", [((0, 1, 1), "error scaling"),
                                            ((1, -3, 1), "derivative scaling"),
                                            ((1, 1, math.nan), "output scaling"),
                                            ((1, 1), "three factors"),
                                            (None, "three factors")])
def test_bad_scaling_factors_raise(scaling, match):
    with pytest.raises(RovlibError, match=match):
        fuzzy.FuzzyPD(scaling)


def test_bad_dt_limits_and_grid_sizes_raise():
    for kwargs, match in [(dict(dt=0), "dt"), (dict(output_limit=-1), "output_limit"),
                          (dict(hold_limit=-0.1), "hold_limit"), (dict(evaluate=3), "evaluate")]:
        with pytest.raises(RovlibError, match=match):
            fuzzy.FuzzyPD((1, 1, 1), **kwargs)
    with pytest.raises(RovlibError, match="n must be 4k"):
        fuzzy.lookup_surface(100)
    with pytest.raises(RovlibError, match="must not be NaN"):
        fuzzy.lookup_surface()(math.nan, 0.0)


def test_outputs_never_nan_under_extreme_and_invalid_inputs():
    rng = np.random.default_rng(7)
    values = [None, math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, 1e-300]
    for preset in fuzzy.PRESETS.values():
        c = preset.controller(setpoint_range=None)
        for _ in range(300):
            v = values[rng.integers(len(values))] if rng.random() < 0.5 else rng.normal(0, 100)
            u = c.command(0.3, v)
            assert math.isfinite(u) and abs(u) <= c.output_limit


def test_nan_from_a_custom_evaluator_is_not_passed_on():
    c = fuzzy.FuzzyPD((1, 1, 1), evaluate=lambda e, de: math.nan)
    assert c.command(0.5) == 0.0


def test_reference_evaluator_plugs_into_the_controller(sim):
    fast = fuzzy.SURGE.controller()
    slow = fuzzy.SURGE.controller(evaluate=lambda e, de: fuzzy.reference_output(e, de, sim))
    for error in (0.05, 0.1, 0.3, -0.2):
        assert fast.command(error) == pytest.approx(slow.command(error), abs=TOLERANCE)


def test_surface_helper_shapes_units_and_clip():
    c = fuzzy.DISTANCE.controller()
    s = c.surface(n=21, span=1.5)
    assert s.output.shape == (21, 21) and s.error_unit == "m" and s.derivative_unit == "m/s"
    assert s.error[-1] == pytest.approx(1.5) and s.derivative[-1] == pytest.approx(0.5)
    assert s.output.max() == 1.0 and s.output.min() == -1.0  # 1.25 * 5/6 clipped
    mid = fuzzy.SURGE.controller().surface(n=11)
    assert abs(mid.output[5, 5]) < 1e-15
    assert mid.output[5, 10] == pytest.approx(0.5)  # e at the universe edge, de = 0
    with pytest.raises(RovlibError, match="surface n"):
        c.surface(n=1)


def test_presets_carry_the_paper_factors():
    assert fuzzy.HEADING.scaling == (0.02, 0.01, 1.0) and fuzzy.HEADING.wrap
    assert fuzzy.SURGE.scaling == (2.0, 3.0, 1.0) and fuzzy.SURGE.setpoint_range == (-0.5, 0.5)
    assert fuzzy.DISTANCE.scaling == (1.0, 3.0, 1.25)
    assert fuzzy.DISTANCE.setpoint_range == (0.1, 2.0)
    a, b = fuzzy.HEADING.controller(), fuzzy.HEADING.controller()
    a.command(30.0)
    assert b.last_error is None  # presets build independent controllers


@pytest.mark.slow
def test_benchmark_script_reports_times_ratio_and_agreement(tmp_path):
    top = Path(__file__).resolve().parents[1]
    path = [str(top)] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}  # this checkout's rovlib
    out = tmp_path / "fuzzy.json"
    subprocess.run([sys.executable, str(top / "benchmarks" / "fuzzy.py"), "--repeats", "3",
                    "--points", "20", "--stride", "50", "--n", "101", "--json", str(out)],
                   check=True, capture_output=True, cwd=top, env=env)
    result = json.loads(out.read_text())
    assert {"skfuzzy compute()", "lookup surface", "FuzzyPD.command (lookup)"} <= set(
        result["per_evaluation_us"])
    assert result["speed_ratio_median"] > 0 and result["grid_n"] == 101
    assert result["agreement"]["worst_percent_of_range"] < 1.0
