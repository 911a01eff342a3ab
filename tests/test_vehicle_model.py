"""The plant model file and what the rovlib preset makes of it, against independent
truth: the simulator's own dynamics (``rovlib.sim.vehicle.Vehicle``), the hand-tuned defaults,
and closed-loop flights on a hull the controller was not tuned on."""

import dataclasses
import math

import numpy as np
import pytest

from rovlib.control import mixing as control, missions, preset as rovlib_control, vehicle_model
from rovlib.live import loop, loop_settings
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.sim.vehicle import BLUEROV2, PARAMETER_SETS, VIDEORAY_PRO3, Vehicle, plant_model


def test_a_model_file_round_trips_and_bad_ones_are_one_line_errors(tmp_path):
    model = plant_model(BLUEROV2)
    path = vehicle_model.save(model, tmp_path / "rov.yaml")
    assert vehicle_model.load(path) == model
    text = path.read_text()
    cases = {
        "lacks the key": "name: x\n",
        "lacks the yaw axis": text.replace("yaw:", "yawn:"),
        "heave: missing 'quadratic'": text.replace("  quadratic: 36.99\n", ""),
        "unknown key 'mass'": text.replace("  inertia: 17.0\n", "  mass: 17.0\n"),
        "surge inertia must be positive": text.replace("inertia: 17.0", "inertia: -1"),
        "surge linear damping must not be negative": text.replace("linear: 4.03", "linear: -4"),
        "is not YAML": "surge: [\n",
        "thruster lag 430 s is beyond 5 s": text.replace("lag: 0.43", "lag: 430", 1),
    }
    for message, body in cases.items():
        bad = tmp_path / "bad.yaml"
        bad.write_text(body)
        with pytest.raises(RovlibError, match=message):
            vehicle_model.load(bad)
    with pytest.raises(RovlibError, match="cannot read vehicle model"):
        vehicle_model.load(tmp_path / "none.yaml")
    with pytest.raises(RovlibError, match="must end in .yaml"):
        vehicle_model.save(model, tmp_path / "rov.txt")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "rov.yaml"]  # no partial


@pytest.mark.slow
@pytest.mark.parametrize("params", [VIDEORAY_PRO3, BLUEROV2], ids=["videoray", "bluerov2"])
def test_the_holding_demand_holds_the_speed_in_the_simulator(params):
    # the truth: the simulator's coupled 6-DOF dynamics under the mixer's thruster commands
    model = plant_model(params)
    demand = model.surge.holding_demand(0.2)
    up = -model.heave.holding_demand(0.0)  # the net buoyancy held, + away from the bottom
    commands = control.normalised_mix(params.thrusters, demand, 0.0, -up)
    vehicle = Vehicle(params, eta0=[0, 0, 1.0, 0, 0, 0])
    track = vehicle.run(commands, 60.0)
    assert track.nu[-1, 0] == pytest.approx(0.2, rel=0.02)
    assert abs(track.nu[-1, 2]) < 2e-3  # neither sinking nor rising


def test_derived_gains_on_the_videoray_are_its_hand_tuned_defaults():
    derived = rovlib_control.derived_gains(plant_model(VIDEORAY_PRO3), 0.2)
    defaults = rovlib_control.Gains()
    for name in ("heading_scaling", "surge_scaling", "distance_scaling"):
        assert getattr(derived, name) == pytest.approx(getattr(defaults, name), rel=0.01)
    for name in ("heading_ki", "surge_ki", "distance_ki", "heading_ramp_deg_s"):
        assert getattr(derived, name) == pytest.approx(getattr(defaults, name), rel=0.01)
    # the yaw authority per inertia of the BlueROV2 Heavy is ~14 times the VideoRay's, and
    # its T200s lag 0.43 s: much smaller heading gains, and a slower heading loop
    blue = rovlib_control.derived_gains(plant_model(BLUEROV2), 0.2)
    assert blue.heading_scaling[0] < defaults.heading_scaling[0] / 5
    assert rovlib_control.derived_gains(plant_model(BLUEROV2), 0.2, {"surge_ki": 0.3}) \
        .surge_ki == 0.3


def test_derived_heading_ramp_is_nine_tenths_of_the_top_yaw_rate_at_most_50_deg_s():
    # the vision follows about 10 deg between frames at 5 Hz: 50 deg/s, whatever the hull can do
    # (the BlueROV2 Heavy turns at ~250 deg/s); below that 0.9 of the hull's top rate, the steady
    # yaw rate where full forward thrust meets the damping: forward = linear r + quadratic r^2
    assert rovlib_control.derived_gains(plant_model(BLUEROV2), 0.2).heading_ramp_deg_s == 50.0
    yaw = plant_model(VIDEORAY_PRO3).yaw
    slow = dataclasses.replace(yaw, forward=0.8 * yaw.forward, reverse=0.8 * yaw.reverse)
    model = dataclasses.replace(plant_model(VIDEORAY_PRO3), yaw=slow)
    top = math.radians(rovlib_control.derived_gains(model, 0.2).heading_ramp_deg_s / 0.9)
    assert top < math.radians(50.0 / 0.9)
    assert slow.linear * top + slow.quadratic * top ** 2 == pytest.approx(slow.forward, rel=1e-9)


def _fly(hull, model, seconds=30.0):
    settings = loop_settings.LoopSettings(vehicle=hull, controller="rovlib", model=model,
                                 measurement="truth")
    log = loop.run(missions.scenario("constant-heading", 0.2), seconds, settings)
    late = log["t"] > 10.0
    heading = (log["heading_deg"][late] + 180.0) % 360.0 - 180.0
    surge = log["surge_m_s"][late] - 0.2
    return log, math.sqrt(np.mean(heading ** 2)), surge


@pytest.mark.slow
def test_a_model_lets_the_preset_hold_a_hull_it_was_not_tuned_on():
    # the default gains, tuned on the VideoRay, swing a BlueROV2's heading by degrees
    _, heading_rms, _ = _fly("bluerov2", None)
    assert heading_rms > 2.0
    log, heading_rms, surge = _fly("bluerov2", plant_model(BLUEROV2))
    assert heading_rms < 0.5  # the bar of docs/design.md, as on the VideoRay
    assert abs(surge.mean()) < 0.005 and math.sqrt(np.mean(surge ** 2)) < 0.005
    assert log.summary["bottom_contacts"] == 0
    # a model 50 % off in every term degrades it but it stays stable: the heading holds, surge
    # is at most a few cm/s slow; the distance settles off the setpoint (its integral works
    # only within 5 mm, and the buoyancy feedforward is 1 N off: docs/design.md)
    for factor in (0.5, 1.5):
        log, heading_rms, surge = _fly("bluerov2", plant_model(BLUEROV2).scaled(factor), 40.0)
        assert heading_rms < 1.0 and math.sqrt(np.mean(surge ** 2)) < 0.03
        distance = log["distance_m"][log["t"] > 30]
        assert np.ptp(distance) < 0.02 and np.all((distance > 0.2) & (distance < 0.9))
        assert log.summary["bottom_contacts"] == 0 and log.summary["non_finite_commands"] == 0


def test_live_takes_a_model_only_for_the_rovlib_preset(tmp_path, capsys):
    path = vehicle_model.save(plant_model(PARAMETER_SETS["bluerov2"]), tmp_path / "blue.yaml")
    log = tmp_path / "run.csv"
    assert main(["live", "--scenario", "constant-heading", "--duration", "1", "--log", str(log),
                 "--model", str(path)]) == 2
    assert "--model is for the rovlib preset" in capsys.readouterr().err
    assert not log.exists()
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    assert main(["live", "--scenario", "constant-heading", "--duration", "1", "--log", str(log),
                 "--controller", "rovlib", "--model", str(bad)]) == 2
    assert "lacks the key" in capsys.readouterr().err
