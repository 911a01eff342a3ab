"""A crowded MAVLink link (``rovlib.live.mavlink``, "Which vehicle"): beside the submarine (system 1,
MAV_TYPE_SUBMARINE on ArduPilot) a quadcopter heartbeats on the same link (system 2,
MAV_TYPE_QUADROTOR, in STABILIZE). The submarine is found by its type and autopilot, or by
``?system=N``; the quadcopter is never commanded; two submarines without an id are refused,
named. Readings out of range are counted and never passed on. Loopback only; every stub,
vehicle and thread ends in the test's teardown."""

import math
import os
import threading
import time

import pytest

from rovlib.core.errors import RovlibError
from rovlib.live.mavlink import parse_vehicle, split_connection
from test_mavlink import FAST_HEARTBEAT, free_port, link, wait_for  # noqa: F401 (the fixture)


def quadcopter(link, system=2):
    stub = link.stub(system=system, vehicle_type="QUADROTOR", heading_deg=10.0, depth_m=0.0)
    stub.press_mode_button("STABILIZE")
    return stub


def aimed_at(stub, system):
    """What ``stub`` received that names ``system`` as its target."""
    return [r for r in stub.received
            if system in (r.fields.get("target"), r.fields.get("target_system"))]


def test_the_submarine_is_chosen_and_the_quadcopter_never_commanded(link):
    quad = quadcopter(link)
    sub = link.stub(heading_deg=250.0)
    vehicle = link.vehicle(arm=True)
    assert vehicle._target[0] == 1
    vehicle.start()
    assert vehicle.mode == "MANUAL" and sub.armed  # the submarine's mode, not STABILIZE
    for _ in range(4):
        vehicle.demand(0.3, 0.1, 0.0, False)
        time.sleep(0.05)
    assert wait_for(lambda: len(sub.manual_controls()) == 4, 1.0)
    assert math.degrees(vehicle.readings().heading_rad) == pytest.approx(250.0, abs=2.0)
    vehicle.close()
    assert not sub.armed  # stop() disarmed it
    assert not quad.armed and quad.mode == "STABILIZE"
    assert [text for _, text in quad.events] == ["mode STABILIZE"]  # its pilot's, no other
    assert aimed_at(quad, 2) == [] and quad.manual_controls() == []
    assert not [r for r in quad.received if r.type in ("COMMAND_LONG", "SET_MODE") and r.taken]
    assert len(aimed_at(quad, 1)) >= 5  # it heard the link: what it heard was for system 1


def test_a_system_id_in_the_connection_string_chooses(link):
    assert split_connection("udpin:0.0.0.0:14550?system=3") == ("udpin:0.0.0.0:14550", 3)
    assert parse_vehicle("mavlink:udpin:0.0.0.0:14550?system=3") == "udpin:0.0.0.0:14550?system=3"
    for bad in ("mavlink:udpin:0.0.0.0:14550?system=0", "mavlink:udpin:0.0.0.0:14550?system=x",
                "mavlink:udpin:0.0.0.0:14550?system=256", "mavlink:udpin:0.0.0.0:14550?sys=1"):
        with pytest.raises(RovlibError, match="system id|connection must"):
            parse_vehicle(bad)
    quadcopter(link)
    link.stub(system=1)
    link.stub(system=3)
    with pytest.raises(RovlibError, match=r"2 submarines on udpin:.*\(systems 1, 3\).*"
                                          r"\?system=1"):
        link.vehicle()
    assert link.vehicle(suffix="?system=3")._target[0] == 3
    with pytest.raises(RovlibError, match="QUADROTOR, not a submarine"):
        link.vehicle(suffix="?system=2")
    started = time.monotonic()
    with pytest.raises(RovlibError, match="no heartbeat from system 9.*heard system 1 "
                                          "component 1: MAV_TYPE_SUBMARINE"):
        link.vehicle(suffix="?system=9", heartbeat_timeout_s=0.5)
    assert time.monotonic() - started < 2.0


def test_only_a_quadcopter_is_refused_naming_it(link):
    quadcopter(link)
    with pytest.raises(RovlibError, match="no ArduSub submarine.*system 2 component 1: "
                                          "MAV_TYPE_QUADROTOR on MAV_AUTOPILOT_ARDUPILOTMEGA"):
        link.vehicle()


@pytest.fixture
def fake_link():
    """A hand-driven vehicle on loopback: a thread heartbeats as an ArduSub submarine and a
    quadcopter, 20 Hz, until the test ends; ``send(kind, *fields)`` sends one message as the
    submarine, ``quad(kind, *fields)`` as the quadcopter."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    port = free_port()
    links = [mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=system,
                                        source_component=1, dialect="ardupilotmega")
             for system in (1, 2)]
    stop = threading.Event()

    def beat():
        from pymavlink.dialects.v20 import ardupilotmega as m

        while not stop.wait(0.05):
            links[0].mav.heartbeat_send(m.MAV_TYPE_SUBMARINE, m.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                        0, 19, 0)
            links[1].mav.heartbeat_send(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                        0, 0, 0)

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()

    class Fake:
        address = f"udpin:127.0.0.1:{port}"

        def send(self, kind, *fields):
            getattr(links[0].mav, f"{kind}_send")(*fields)

        def quad(self, kind, *fields):
            getattr(links[1].mav, f"{kind}_send")(*fields)

    yield Fake()
    stop.set()
    thread.join(2.0)
    for connection in links:
        connection.close()


def test_readings_out_of_range_are_counted_and_never_passed_on(fake_link):
    from rovlib.live.mavlink import MavlinkVehicle

    with MavlinkVehicle(fake_link.address, discovery_s=0.2) as vehicle:
        def settle(kind, *fields):
            fake_link.send(kind, *fields)
            time.sleep(0.15)
            return vehicle.readings()

        good = settle("attitude", 1000, 0.1, 0.05, 1.0, 0.0, 0.0, 0.2)
        assert good.heading_rad == pytest.approx(1.0) and len(good.samples) == 1
        fake_link.quad("attitude", 1100, 0.5, 0.5, 3.0, 0.0, 0.0, 9.0)  # another system's
        assert settle("scaled_pressure2", 1150, 1100.0, 0.0, 1500).heading_rad == \
            pytest.approx(1.0)
        for bad in ((1200, math.nan, 0.0, 1.0, 0.0, 0.0, 0.0),  # a NaN attitude, as today
                    (1300, 0.0, 0.0, 7.0, 0.0, 0.0, 0.0),  # yaw beyond ±π
                    (1400, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0),  # pitch beyond ±π/2
                    (1500, 0.0, 0.0, 1.0, 0.0, 0.0, math.inf),  # an infinite rate
                    (1600, 0.0, 0.0, 1.0, 0.0, 0.0, 100.0)):  # 5700 °/s
            reading = settle("attitude", *bad)
            assert math.isnan(reading.heading_rad) and math.isnan(reading.roll_rad)
            assert reading.samples == ()  # no sample of it either
        assert settle("scaled_pressure2", 1700, -3.0, 0.0, 1500).depth_m != \
            settle("scaled_pressure2", 1800, 1100.0, 0.0, 1500).depth_m
        assert math.isnan(settle("scaled_pressure2", 1900, math.nan, 0.0, 1500).depth_m)
        assert vehicle.rejected == {"ATTITUDE": 5, "SCALED_PRESSURE2": 2}
        back = settle("attitude", 2000, 0.0, 0.0, -1.0, 0.0, 0.0, 0.1)
        assert back.heading_rad == pytest.approx(2 * math.pi - 1.0) and len(back.samples) == 1
        assert vehicle.nan_readings >= 5
        assert "5 ATTITUDE out of range, not passed on" in vehicle.report()["vehicle_events"]
