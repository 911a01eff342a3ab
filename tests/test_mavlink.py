"""The MAVLink vehicle (``rovlib.live.mavlink``) against an ArduSub-like endpoint on the loopback
interface (``rovlib.sim.ardusub``): what the stub received and did is the truth, and the expected
MANUAL_CONTROL values are written out here by hand from ArduSub's conventions, not taken from
rovlib. Every wait is bounded; every stub, vehicle and process ends in the test's teardown."""

import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rovlib.recordings import runlog
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.live.mavlink import MavlinkVehicle, manual_control, parse_vehicle
from rovlib.control import missions
from rovlib.sim import recording
from rovlib.sim.ardusub import ArduSubStub

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(condition, timeout_s: float, step_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(step_s)
    return bool(condition())


def expected_control(surge, yaw, heave, safe):
    """ArduSub's MANUAL_CONTROL for the loop's demands, written out independently of rovlib:
    x forward ±1000, z 0 (down) … 500 (neutral) … 1000 (up) against rovlib's heave + = down,
    r + = yaw to starboard; clipped; NaN as 0; neutral (0, 0, 500, 0) in the safe state."""
    if safe:
        return (0, 0, 500, 0)
    clean = [0.0 if not np.isfinite(v) else float(np.clip(v, -1, 1)) for v in (surge, yaw, heave)]
    surge, yaw, heave = clean
    return (int(round(surge * 1000)), 0, int(round(500 - heave * 500)), int(round(yaw * 1000)))


FAST_HEARTBEAT = {"HEARTBEAT": 5.0}  # ArduSub's is 1 Hz: 5 Hz confirms arming and modes sooner


@pytest.fixture
def link():
    """Start stubs and vehicles through this; all are stopped and closed at the end. The stub's
    heartbeat is 5 Hz unless a test asks for ArduSub's 1 Hz (``rates_hz={}``), to keep the tests
    short; link timeouts are scaled alike (three missed beats)."""
    made = []

    class Link:
        port = free_port()

        def stub(self, rates_hz=FAST_HEARTBEAT, **options):
            stub = ArduSubStub(self.port, rates_hz=rates_hz, **options).start()
            made.append(stub)
            return stub

        def vehicle(self, suffix="", **options):
            options.setdefault("discovery_s", 0.3)  # one and a half of the stub's 5 Hz beats
            vehicle = MavlinkVehicle(f"udpin:127.0.0.1:{self.port}{suffix}", **options)
            made.append(vehicle)
            return vehicle

    yield Link()
    for thing in reversed(made):
        (thing.close if hasattr(thing, "close") else thing.stop)()


def test_demands_map_to_manual_control_by_hand():
    # surge, yaw, heave -> x, y, z, r
    assert manual_control(0.5, 0.2, -0.4).as_tuple() == (500, 0, 700, 200)  # up: z > 500
    assert manual_control(0.0, 0.0, 1.0).as_tuple() == (0, 0, 0, 0)  # full down
    assert manual_control(-1.0, -1.0, -1.0).as_tuple() == (-1000, 0, 1000, -1000)
    assert manual_control(3.0, -7.0, 2.0).as_tuple() == (1000, 0, 0, -1000)  # clipped
    assert manual_control(math.nan, math.inf, None).as_tuple() == (0, 0, 500, 0)
    assert manual_control(0.1234, 0.0006, 0.001).as_tuple() == (123, 0, 500, 1)
    assert parse_vehicle("mavlink:udpin:0.0.0.0:14550") == "udpin:0.0.0.0:14550"
    for bad in ("udpin:0.0.0.0:14550", "mavlink:/dev/ttyACM0", "mavlink:udpin:14550"):
        with pytest.raises(RovlibError, match="mavlink|connection"):
            parse_vehicle(bad)
    with pytest.raises(RovlibError, match="loopback"):
        ArduSubStub(14550, host="10.0.0.2")


def test_no_heartbeat_no_start(link):
    started = time.monotonic()
    with pytest.raises(RovlibError, match="no heartbeat from a vehicle"):
        link.vehicle(heartbeat_timeout_s=0.4)
    assert time.monotonic() - started < 2.0


def test_a_dry_run_reads_the_sensors_and_sends_only_heartbeats(link):
    stub = link.stub(heading_deg=250.0, depth_m=1.5)
    vehicle = link.vehicle()  # arm=False: the dry run
    assert wait_for(lambda: "SCALED_PRESSURE2" in vehicle.telemetry(), 2.0)
    vehicle.start()
    for _ in range(5):
        assert vehicle.demand(0.5, 0.5, 0.5, False) is None
        time.sleep(0.05)
    readings = vehicle.readings()
    assert math.degrees(readings.heading_rad) == pytest.approx(250.0, abs=1e-4)
    assert readings.depth_m == pytest.approx(1.5, abs=1e-3)  # p = 1013.25 hPa + 997 g 1.5 m
    assert readings.samples and readings.roll_rad == 0.0
    ages = {k: v["age_s"] for k, v in vehicle.telemetry().items()}
    assert set(ages) >= {"HEARTBEAT", "ATTITUDE", "SCALED_PRESSURE2", "RAW_IMU", "VFR_HUD"}
    assert max(ages.values()) < 1.5
    assert wait_for(lambda: stub.gcs_heartbeats, 1.0)
    vehicle.close()
    assert {r.type for r in stub.received} == {"HEARTBEAT"}  # nothing that moves it
    assert not stub.armed and stub.events == [] and len(vehicle.not_sent) == 5


def test_armed_commands_one_for_one_safe_state_and_back(link):
    stub = link.stub()
    vehicle = link.vehicle(arm=True)
    assert vehicle.demand(0.3, 0.0, 0.0, False) is None  # not started, not armed: not sent
    vehicle.start()
    assert stub.armed and stub.mode == "MANUAL"
    demands = [(0.5, 0.2, -0.4, False), (math.nan, 0.1, 0.2, False), (2.0, -3.0, 1.5, False),
               (-0.25, math.inf, -0.002, False), (0.7, 0.7, 0.7, True), (0.7, 0.7, 0.7, True)]
    for demand in demands:
        vehicle.demand(*demand)
        time.sleep(0.05)
    assert wait_for(lambda: stub.mode == "ALT_HOLD", 2.0)  # the safe state: depth hold
    for _ in range(3):  # ArduSub's heartbeat (1 Hz) confirms ALT_HOLD; vision came back
        vehicle.demand(0.1, -0.1, 0.1, False)
        demands.append((0.1, -0.1, 0.1, False))
        time.sleep(0.05)
    assert wait_for(lambda: stub.mode == "MANUAL", 2.0)
    vehicle.stop()
    assert not stub.armed
    received = stub.manual_controls()
    got = [tuple(r.fields[k] for k in "xyzr") for r in received]
    assert got == [expected_control(*d) for d in demands] + [(0, 0, 500, 0)]  # + stop's neutral
    assert all(r.armed for r in received)  # no command before arming, none after disarming
    assert got[:4] == [(500, 0, 700, 200), (0, 0, 400, 100), (1000, 0, 0, -1000),
                       (-250, 0, 501, 0)]
    assert vehicle.status == "" and vehicle.sent == len(got)


def test_the_vehicles_silence_stops_commanding_and_its_failsafe_takes_over(link):
    stub = link.stub(pilot_timeout_s=0.8)
    vehicle = link.vehicle(arm=True, link_timeout_s=0.6)
    vehicle.start()
    vehicle.demand(0.2, 0.0, 0.0, False)
    stub.cut(hear=True)  # the vehicle's side of the link is lost: rovlib hears nothing
    cut_at = time.monotonic()
    while not vehicle.status and time.monotonic() - cut_at < 4.0:
        vehicle.demand(0.2, 0.0, 0.0, False)
        time.sleep(0.1)
    assert vehicle.status.startswith("not commanding: link lost")
    gave_up = time.monotonic() - cut_at
    assert 0.4 < gave_up < 1.5
    count = len(stub.manual_controls())
    for _ in range(3):
        assert vehicle.demand(0.2, 0.0, 0.0, False) is None
    assert wait_for(lambda: not stub.armed, 2.5)  # no pilot input: ArduSub disarms itself
    assert len(stub.manual_controls()) == count  # nothing more was sent
    assert "pilot input failsafe" in stub.events[-1][1]
    assert any("link lost" in text for _, text in vehicle.events)


@pytest.mark.slow
def test_rovlibs_heartbeat_is_its_own_and_its_silence_trips_ardusubs_failsafe(link):
    stub = link.stub(gcs_timeout_s=1.2, pilot_timeout_s=60.0)
    script = ("import sys, time; from rovlib.live.mavlink import MavlinkVehicle; "
              f"v = MavlinkVehicle('udpin:127.0.0.1:{link.port}', arm=True); v.start(); "
              "print('armed', flush=True); time.sleep(30)")
    process = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                               env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert process.stdout.readline().strip() == "armed"
        time.sleep(1.6)  # no loop runs, no command: the heartbeat thread alone keeps it alive
        assert stub.armed
        beats = np.diff(stub.gcs_heartbeats)
        assert len(beats) >= 1 and beats.max() < 1.15
        process.send_signal(signal.SIGKILL)  # rovlib dies
        assert wait_for(lambda: not stub.armed, 3.0)
        tripped, text = stub.events[-1]
        assert text.startswith("GCS failsafe")  # FS_GCS_TIMEOUT after rovlib's last heartbeat
        assert 1.2 <= tripped - stub.gcs_heartbeats[-1] < 1.4
    finally:
        process.kill()
        process.wait(10)
        process.stdout.close()


def test_a_mode_or_disarm_nobody_asked_for_stops_commanding(link):
    stub = link.stub()
    vehicle = link.vehicle(arm=True, mode_timeout_s=0.5)
    for press, reason in ((lambda: stub.press_mode_button("STABILIZE"), "in STABILIZE, not MANUAL"),
                          (stub.press_disarm_button, "the vehicle disarmed")):
        vehicle.start()
        assert vehicle.status == ""
        press()  # the pilot takes over
        sent = len(stub.manual_controls())
        assert wait_for(lambda: (vehicle.demand(0.3, 0.0, 0.0, False), vehicle.status)[1],
                        2.5, 0.1)
        assert vehicle.status.startswith("not commanding") and reason in vehicle.status
        stopped = len(stub.manual_controls())
        assert vehicle.demand(0.3, 0.0, 0.0, False) is None
        time.sleep(0.1)
        assert stopped >= sent and len(stub.manual_controls()) == stopped
        stub.press_mode_button("MANUAL")


def test_a_refused_arming_is_named(link):
    link.stub(refuse_arming="PreArm: Leak detected")
    vehicle = link.vehicle(arm=True)
    with pytest.raises(RovlibError, match="refused to arm.*FAILED.*Leak detected"):
        vehicle.start()


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    return recording.simulate(missions.scenario("constant-surge", 0.2),
                              tmp_path_factory.mktemp("mavlink") / "rec", 1.0)


@pytest.mark.slow
def test_live_against_the_stub_logs_every_loop_and_its_commands_arrive_one_for_one(
        link, rendered, tmp_path, capsys):
    stub = link.stub(rates_hz={})  # ArduSub's own rates
    vehicle = f"mavlink:udpin:127.0.0.1:{link.port}"
    source = ["--recording", str(rendered / "left"), str(rendered / "right"), "--calib",
              str(rendered / "calib.yaml")]
    path = tmp_path / "live.csv"
    # a heading step of -30 deg at 0.8 s (relative to the 90 deg the stub was armed at)
    assert main(["live", "--scenario", "constant-surge", "--duration", "2", "--log", str(path),
                 *source, "--vehicle", vehicle, "--arm", "--set", "0.8:heading_deg=-30"]) == 0
    out = capsys.readouterr()
    record = runlog.read_log(path)
    # every tick of 2 s at 0.2 s flown or, on a machine too loaded to keep the wall clock, counted
    # as missed (a real-time loop skips a late tick, never queues it)
    loops, missed = len(record), int(re.search(r"missed ticks (\d+)", out.out).group(1))
    assert loops + missed == 11 and loops >= 6, out.out[-2000:]
    ticks = record["t"] / 0.2
    assert np.allclose(ticks, np.round(ticks)) and np.all(np.diff(ticks) > 0.5)  # on the ticks
    assert record.metadata["vehicle"] == vehicle and not record.metadata["dry_run"]
    received = [tuple(r.fields[k] for k in "xyzr") for r in stub.manual_controls()]
    wanted = [expected_control(*row) for row in zip(
        record["surge_command"], record["yaw_command"], record["heave_command"],
        record["safe"] == 1)]
    assert received == wanted + [(0, 0, 500, 0)]  # one for one, then stop()'s neutral
    assert any(r[3] != 0 for r in received)  # the heading controller did turn it (90 -> 60 deg)
    assert f"{loops + 1} MANUAL_CONTROL sent" in out.out
    assert [text for _, text in stub.events] == ["armed", "disarmed"]
    # the compass in the log is the stub's heading, turning towards the setpoint 60 deg
    compass = record["compass_deg"]
    assert np.isfinite(compass[2:]).all() and compass[-1] < compass[4] < 90.5
    # without --arm: a dry run, nothing but heartbeats reaches the vehicle
    before = len(stub.received)
    assert main(["live", "--scenario", "constant-surge", "--duration", "0.6", "--log",
                 str(tmp_path / "dry.csv"), *source, "--vehicle", vehicle]) == 0
    assert {r.type for r in stub.received[before:]} <= {"HEARTBEAT"}
    assert "dry run, 4 commands not sent" in capsys.readouterr().out
    for args, message in ((["--vehicle", vehicle], "needs --cameras"),
                          (["--arm"], "--arm needs a --vehicle"),
                          ([*source, "--vehicle", "mavlink:udpin:nowhere"], "connection must")):
        assert main(["live", "--scenario", "constant-surge", "--log", str(tmp_path / "x.csv"),
                     *args]) == 2
        assert message in capsys.readouterr().err


@pytest.mark.slow
def test_on_a_vehicle_the_headings_are_relative_to_the_heading_at_arming(link, rendered,
                                                                          tmp_path, capsys):
    # the stub is armed at 123 deg; the mission holds 0 deg (north), then a change to -30 deg at
    # 0.8 s: the setpoints must be 123 deg, then 93 deg, not 0 and -30 (a real vehicle would turn
    # to north at half yaw at the start)
    stub = link.stub(heading_deg=123.0)
    path = tmp_path / "arming.csv"
    assert main(["live", "--scenario", "constant-surge", "--duration", "1.6", "--log", str(path),
                 "--recording", str(rendered / "left"), str(rendered / "right"), "--calib",
                 str(rendered / "calib.yaml"), "--vehicle", f"mavlink:udpin:127.0.0.1:{link.port}",
                 "--arm", "--set", "0.8:heading_deg=-30"]) == 0
    out = capsys.readouterr().out
    record = runlog.read_log(path)
    t = record["t"]
    expected = np.where(t < 0.8 - 1e-9, 123.0, 93.0)  # 123 + 0, then 123 - 30 (by hand)
    np.testing.assert_allclose(record["heading_setpoint_deg"], expected, atol=1e-3)
    assert record.metadata["heading_reference"] == "arming"
    assert record.metadata["heading_at_arming_deg"] == pytest.approx(123.0, abs=1e-3)
    assert "heading setpoints: the mission's + 123.0°, the heading at arming" in out
    # held at arming: no yaw demand before the change, then a turn to port towards 93 deg
    yaw = record["yaw_command"]
    assert np.all(np.abs(yaw[t < 0.8 - 1e-9]) < 1e-3) and np.all(yaw[t > 0.8 + 1e-9] < 0)
    assert stub.heading_rad < np.radians(123.0)
