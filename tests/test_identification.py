"""Identifying a hull from a logged flight (``rovlib.control.identification``, ``rovlib identify``) and
the mission that makes the flight (``missions.scenario("identification")``).

The truths are independent of the fit: a known model integrated by scipy's ``solve_ivp``
(``identification_logs``), and the simulator's own hull (``plant_model``), which the fit never
sees — it reads only what a real vehicle logs."""

import math

import numpy as np
import pytest

import identification_logs
from rovlib.control import fuzzy, identification, missions, vehicle_model
from rovlib.live import loop, loop_settings
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.recordings.runlog import RunLog
from rovlib.sim.vehicle import PARAMETER_SETS, plant_model



@pytest.fixture(scope="module")
def known_log(tmp_path_factory):
    return identification_logs.write(tmp_path_factory.mktemp("known") / "known.csv")


@pytest.fixture(scope="module")
def known_fit(known_log):
    return identification.identify([known_log])


@pytest.mark.slow
@pytest.mark.parametrize("axis", identification.AXES)
def test_a_known_plant_is_found_again(known_fit, axis):
    fitted, known = known_fit.model.axis(axis), identification_logs.KNOWN.axis(axis)
    for term in ("inertia", "linear", "quadratic"):
        value, truth, sigma = getattr(fitted, term), getattr(known, term), \
            fitted.uncertainty[term]
        assert value == pytest.approx(truth, rel=0.05), term
        assert abs(value - truth) < 4 * sigma, term  # σ covers the scatter of this noise
        assert sigma < 0.1 * truth, term
    assert fitted.bias == pytest.approx(known.bias, abs=0.2 * abs(known.bias))
    # the residual is the sensors' noise: 5 mm/s, 1°, 6.7 mm
    noise = {"surge": 0.005, "yaw": math.radians(1.0), "heave": 0.020 / 3}[axis]
    assert fitted.residual_rms == pytest.approx(noise, rel=0.25)
    assert known_fit.model.thrust_known is False and fitted.forward == fitted.reverse == 1.0


@pytest.mark.slow
def test_the_model_predicts_another_flight_of_the_plant(known_fit, tmp_path):
    other = identification_logs.write(tmp_path / "other.csv", seed=7, seconds=80.0)
    for axis in identification.AXES:
        residual = identification.prediction_residual(known_fit.model, [other], axis)
        assert residual < 1.3 * known_fit.model.axis(axis).residual_rms, axis


@pytest.fixture(scope="module")
def bluerov2_flight(tmp_path_factory):
    """The identification mission flown by the BlueROV2 hull with perfect surge and distance
    (``measurement="truth"``: the compass and the depth sensor are still the simulator's noisy
    ones), its run log written as ``rovlib live`` writes it. The flight notebook 05 flies and
    identifies at full size with stereo vision; its reduced run (make test) flies only the
    mission's surge part and leaves the whole flight's fit to this module."""
    path = tmp_path_factory.mktemp("bluerov2") / "identification.csv"
    loop.run(missions.scenario("identification"), log_path=path,
             settings=loop_settings.LoopSettings(vehicle="bluerov2", measurement="truth",
                                        factors=missions.IDENTIFICATION_FACTORS["bluerov2"]))
    return path


@pytest.mark.slow
def test_a_simulated_bluerov2_flight_gives_its_hull(bluerov2_flight):
    result = identification.identify([bluerov2_flight], "bluerov2")
    truth = plant_model(PARAMETER_SETS["bluerov2"])
    # notebook 05's bounds at any size (inertia and quadratic within 15 %, the drag at the rates
    # flown within 10 %, the heave's bias within 0.3 N), asked here of every axis: its reduced run
    # fits surge alone. Measured: inertia within 1.6 %, quadratic 10.9 % (heave), drag 6.4 %.
    for axis in identification.AXES:
        fitted, true = result.model.axis(axis), truth.axis(axis)
        assert fitted.inertia == pytest.approx(true.inertia, rel=0.15), axis
        # the linear yaw term is a few per cent of the yaw drag where the tether's moment is not
        # larger: only the drag at the rates flown is asked of it
        rate = result.fits[axis].top_speed
        drag, true_drag = (m.linear * rate + m.quadratic * rate ** 2 for m in (fitted, true))
        assert drag == pytest.approx(true_drag, rel=0.10), axis
        assert fitted.quadratic == pytest.approx(true.quadratic, rel=0.15), axis
        if axis != "yaw":
            assert fitted.linear == pytest.approx(true.linear, rel=0.20), axis
        assert (fitted.forward, fitted.reverse) == (true.forward, true.reverse)  # datasheet
    assert result.model.heave.bias == pytest.approx(-2.0, abs=0.3)  # W - B: it rises
    assert result.model.thrust_known


@pytest.mark.slow
def test_a_constant_heading_flight_is_refused_for_yaw():
    log = loop.run(missions.scenario("constant-heading", 0.2), 40.0,
                   loop_settings.LoopSettings(measurement="truth"))
    with pytest.raises(RovlibError, match=r"^yaw: .*fly heading steps"):
        identification.identify([log], "videoray", axes=("yaw",))
    with pytest.raises(RovlibError, match=r"^heave: .*fly distance steps"):
        identification.identify([log], "videoray", axes=("heave",))


@pytest.mark.slow
def test_the_truth_columns_are_never_read(known_log, tmp_path):
    """A log whose truth columns hold garbage gives the same model: only the demands, vision,
    the compass and the depth are read."""
    from rovlib.recordings.runlog import read_log

    record = read_log(known_log)
    for column in ("heading_deg", "surge_m_s", "distance_m"):
        record.columns[column] = np.random.default_rng(1).normal(size=len(record))
    a = identification.identify([known_log], axes=("surge",)).model.surge
    b = identification.identify([record], axes=("surge",)).model.surge
    assert a == b


def test_the_identification_mission_is_safe_and_excites_every_axis():
    s = missions.scenario("identification")
    assert "identification" not in missions.NAMES  # not one of the paper's experiments
    assert 180 <= s.duration_s <= 360  # a few minutes in a pool
    t = np.arange(0.0, s.duration_s + 1e-9, 0.2)
    heading, surge, distance = missions.setpoint_series(s, t).T
    low, high = fuzzy.SURGE.setpoint_range
    assert low <= surge.min() < 0 < surge.max() <= high  # ahead and astern
    low, high = fuzzy.DISTANCE.setpoint_range
    assert low <= distance.min() and distance.max() <= high
    # several speeds (the damping's two terms part only across a range), several turn rates and
    # heading step sizes, several heave rates
    assert len(set(np.round(surge, 3))) >= 10
    sweep = np.degrees(np.diff(heading)) / 0.2
    assert {5.0, 15.0, 30.0} <= set(np.round(np.abs(sweep[np.abs(sweep) < 45]), 6))
    steps = np.abs(np.degrees(np.diff(heading)))
    assert len(set(np.round(steps[steps > 9], 3))) >= 5 and steps.max() <= 150
    rates = np.round(np.abs(np.diff(distance)) / 0.2, 4)
    assert {0.03, 0.06, 0.1} <= set(rates)
    with pytest.raises(RovlibError, match="choose a speed up to 0.2"):
        missions.scenario("identification", 0.3)
    assert missions.scenario("identification", 0.1).describe().startswith("identification")


# ---------------------------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_identify_writes_a_model_the_controller_can_load(tmp_path_factory, tmp_path, capsys):
    # a 120 s log, not known_log's 240 s (known_fit fits that one): the surge inertia comes out
    # 0.24 % off (-0.01 % at 240 s), the command's fit 2.3 s of CPU instead of 8.7
    log = identification_logs.write(tmp_path_factory.mktemp("short") / "short.csv", seconds=120.0)
    out = tmp_path / "mine.yaml"
    assert main(["identify", "--log", str(log), "--out", str(out), "--name", "mine"]) == 0
    printed = capsys.readouterr().out
    assert "thrust unknown" in printed and f"wrote {out}" in printed
    for axis in identification.AXES:
        assert f"{axis}: " in printed
    model = vehicle_model.load(out)
    assert model.name == "mine" and not model.thrust_known
    assert model.surge.inertia == pytest.approx(identification_logs.KNOWN.surge.inertia, rel=0.05)
    assert set(model.yaw.uncertainty) == set(vehicle_model.FITTED)
    assert model.heave.residual_rms > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.yaml"]


@pytest.mark.slow
def test_a_killed_runs_torn_last_row_is_left_out_and_said(tmp_path, capsys):
    # 120 s (200 before), as long a log as tests/test_cli_pipe.py identifies: the torn row is what
    # is tested here, not the fit
    log = identification_logs.write(tmp_path / "killed.csv", seconds=120.0, truncate=True)
    out = tmp_path / "m.yaml"
    assert main(["identify", "--log", str(log), "--out", str(out)]) == 0
    assert "its last row was torn" in capsys.readouterr().out and out.is_file()


@pytest.mark.slow
def test_bad_input_is_one_line_and_no_file(known_log, tmp_path, refused):
    out = tmp_path / "out" / "m.yaml"
    (tmp_path / "out").mkdir()
    few = tmp_path / "few.csv"
    with RunLog(few, ("t", "surge_command"), {}) as log:
        for k in range(5):
            log.write({"t": 0.2 * k, "surge_command": 0.0})
    torn = tmp_path / "torn.csv"
    lines = known_log.read_text().splitlines(keepends=True)
    torn.write_text("".join(lines[:50] + [lines[50][:30] + "\n"] + lines[51:]))
    quiet = identification_logs.write(tmp_path / "quiet.csv", seconds=100.0, quiet=("yaw",))
    cases = [
        (["--log", str(tmp_path / "missing.csv")], "cannot read run log"),
        (["--log", str(few)], "lacks the column 'yaw_command'"),
        (["--log", str(torn)], "line 51: "),
        (["--log", str(quiet)], "yaw: the demand hardly varies"),
        (["--log", str(known_log), "--thrusters", "dolphin"], "unknown thrusters 'dolphin'"),
    ]
    for args, message in cases:
        assert message in refused(["identify", *args, "--out", str(out)]), args
    assert list((tmp_path / "out").iterdir()) == []
    for target, message in ((tmp_path / "nowhere" / "m.yaml", "does not exist"),
                            (tmp_path / "m.txt", "must end in .yaml")):
        assert message in refused(["identify", "--log", str(known_log), "--out", str(target)])
        assert not target.exists()
