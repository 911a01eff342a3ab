"""An ArduSub-like MAVLink endpoint on the loopback interface, for testing ``rovlib.live.mavlink``
without a vehicle (the tests, notebook 06, and ``python -m rovlib.sim.ardusub``).

Written with pymavlink (MAVLink 2, ardupilotmega dialect), it behaves as ArduSub does towards a
ground station, as far as rovlib uses it, and records everything it receives:

- sends, as the vehicle's system 1, HEARTBEAT at 1 Hz (MAV_TYPE_SUBMARINE, the flight mode in
  custom_mode, MAV_MODE_FLAG_SAFETY_ARMED when armed), ATTITUDE at 10 Hz, SCALED_PRESSURE2 and
  RAW_IMU at 5 Hz and VFR_HUD at 4 Hz (``RATES_HZ``: HEARTBEAT's is MAVLink's; the others are
  typical of the stream rates a BlueROV2's companion computer requests, an assumption); it
  sends to ``127.0.0.1:PORT`` as a companion computer sends to the ground station;
- honours COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM and MAV_CMD_DO_SET_MODE and the SET_MODE
  message aimed at its system (answering with COMMAND_ACK; ``refuse_arming`` makes it refuse,
  with a STATUSTEXT); ``vehicle_type`` (a MAV_TYPE name, default SUBMARINE) makes it another
  vehicle, e.g. a QUADROTOR beside the submarine on a crowded link;
- takes MANUAL_CONTROL from system 255 aimed at it only (ArduSub's SYSID_MYGCS rule); every one
  received is recorded (``received``, with the state at its arrival and whether it was taken);
- has ArduSub's two failsafes on a silent ground station, with its defaults: no GCS heartbeat
  (nor MANUAL_CONTROL) for ``gcs_timeout_s`` (FS_GCS_TIMEOUT, 5 s) disarms; armed with no
  MANUAL_CONTROL for ``pilot_timeout_s`` (FS_PILOT_TIMEOUT, 3 s) disarms (FS_PILOT_INPUT); the
  timers start at arming;
- moves a kinematic point, enough to check signs, not a vehicle model: armed, the heading turns at
  0.5 rad/s × r/1000 and the depth changes at 0.25 m/s × (500 − z)/500 (z > 500 rises) in MANUAL
  and ALT_HOLD alike (ALT_HOLD's neutral z holds the depth, as ArduSub's does); the pressure is
  the surface's 1013.25 hPa plus ρ g depth with ρ = 997 kg/m³.

``cut()`` / ``restore()`` silence it (a cut tether: it neither sends nor hears, or with
``hear=True`` it still hears); ``press_mode_button`` and ``press_disarm_button`` are the pilot's. Only a loopback
address is accepted; the thread and socket end with ``stop()`` (or ``with``).
"""

from __future__ import annotations

import argparse
import csv
import ipaddress
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field

from rovlib.core.errors import RovlibError

MAVLINK_GCS_SYSTEM = 255
RATES_HZ = {"HEARTBEAT": 1.0, "ATTITUDE": 10.0, "SCALED_PRESSURE2": 5.0, "RAW_IMU": 5.0,
            "VFR_HUD": 4.0}
MODES = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "CIRCLE": 7,
         "SURFACE": 9, "POSHOLD": 16, "MANUAL": 19}
MODE_NAMES = {number: name for name, number in MODES.items()}
YAW_RATE_RAD_S = 0.5  # at full r
HEAVE_RATE_M_S = 0.25  # at z = 0 or 1000
SURFACE_HPA = 1013.25
WATER_DENSITY = 997.0
GRAVITY = 9.80665
TICK_S = 0.005


@dataclass(frozen=True)
class Received:
    """One message the stub received: when (s since start), its type and fields, and the stub's
    state as it arrived; ``taken`` is False for a MANUAL_CONTROL ArduSub would ignore."""

    t: float
    type: str
    fields: dict
    armed: bool
    mode: str
    taken: bool = True


@dataclass
class _State:
    armed: bool = False
    mode: str = "MANUAL"
    heading_rad: float = math.radians(90.0)
    depth_m: float = 1.0
    control: tuple = (0, 0, 500, 0)
    last_gcs_s: float = -math.inf
    last_pilot_s: float = -math.inf
    failsafe: str = ""
    events: list = field(default_factory=list)


class ArduSubStub:
    """The endpoint (the module docstring), sending to ``host:port``; ``start()`` it."""

    def __init__(self, port: int, host: str = "127.0.0.1", *, system: int = 1,
                 vehicle_type: str = "SUBMARINE", gcs_timeout_s: float = 5.0, pilot_timeout_s: float = 3.0,
                 refuse_arming: str | None = None, rates_hz: dict | None = None,
                 heading_deg: float = 90.0, depth_m: float = 1.0):
        try:
            loopback = ipaddress.ip_address(host).is_loopback
        except ValueError:
            loopback = False
        if not loopback:
            raise RovlibError(f"the ArduSub stub talks on the loopback interface only, not "
                              f"{host!r}")
        self.address = (host, int(port))
        self.system = system
        self.vehicle_type = vehicle_type  # MAV_TYPE_...: another vehicle on a crowded link
        self.gcs_timeout_s = gcs_timeout_s
        self.pilot_timeout_s = pilot_timeout_s
        self.refuse_arming = refuse_arming
        self.rates_hz = {**RATES_HZ, **(rates_hz or {})}
        self.received: list[Received] = []
        self.gcs_heartbeats: list[float] = []
        self._state = _State(heading_rad=math.radians(heading_deg), depth_m=depth_m)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._silent = threading.Event()
        self._deaf = False
        self._thread: threading.Thread | None = None
        self._link = None
        self._t0 = time.monotonic()

    # -- what a test reads -------------------------------------------------------------------

    def manual_controls(self) -> list[Received]:
        """The MANUAL_CONTROL messages received and taken, in order."""
        with self._lock:
            return [r for r in self.received if r.type == "MANUAL_CONTROL" and r.taken]

    @property
    def armed(self) -> bool:
        return self._state.armed

    @property
    def mode(self) -> str:
        return self._state.mode

    @property
    def events(self) -> list[tuple[float, str]]:
        with self._lock:
            return list(self._state.events)

    @property
    def heading_rad(self) -> float:
        return self._state.heading_rad

    @property
    def depth_m(self) -> float:
        return self._state.depth_m

    def cut(self, hear: bool = False) -> None:
        """Stop sending, as with a cut tether; with ``hear=True`` it still hears (and records)
        what the ground station sends: the vehicle's side of the link alone is lost. The
        failsafes go on running."""
        self._deaf = not hear
        self._silent.set()

    def restore(self) -> None:
        self._silent.clear()

    def press_mode_button(self, mode: str) -> None:
        """The pilot's joystick button for ``mode`` (a mode change nobody on MAVLink asked for)."""
        with self._lock:
            self._set_mode(MODES[mode])

    def press_disarm_button(self) -> None:
        """The pilot's disarm button (a disarm nobody on MAVLink asked for)."""
        with self._lock:
            self._disarm("the pilot's disarm button")

    # -- running ------------------------------------------------------------------------------

    def start(self) -> "ArduSubStub":
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        self._link = mavutil.mavlink_connection(f"udpout:{self.address[0]}:{self.address[1]}",
                                                source_system=self.system, source_component=1,
                                                dialect="ardupilotmega")
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="ardusub-stub", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._link is not None:
            self._link.close()
            self._link = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _now(self) -> float:
        return time.monotonic() - self._t0

    def _event(self, text: str) -> None:
        self._state.events.append((self._now(), text))

    def _run(self) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as m

        due = {kind: 0.0 for kind in self.rates_hz}
        last = self._now()
        while not self._stop.is_set():
            now = self._now()
            with self._lock:
                self._move(now - last)
                self._failsafes(now)
            last = now
            while True:
                message = self._link.recv_msg()
                if message is None:
                    break
                if not (self._silent.is_set() and self._deaf):
                    with self._lock:
                        self._handle(message, now, m)
            if not self._silent.is_set():
                for kind, rate in self.rates_hz.items():
                    if now >= due[kind]:
                        due[kind] = now + 1.0 / rate
                        self._send(kind, now, m)
            self._stop.wait(TICK_S)

    def _move(self, dt: float) -> None:
        s = self._state
        if not s.armed:
            return
        _, _, z, r = s.control
        s.heading_rad = (s.heading_rad + YAW_RATE_RAD_S * r / 1000.0 * dt) % (2 * math.pi)
        s.depth_m = max(0.0, s.depth_m + HEAVE_RATE_M_S * (500 - z) / 500.0 * dt)

    def _failsafes(self, now: float) -> None:
        s = self._state
        if not s.armed:
            return
        if now - s.last_gcs_s > self.gcs_timeout_s:
            self._disarm(f"GCS failsafe: no ground-station heartbeat for {self.gcs_timeout_s:g} s")
        elif now - s.last_pilot_s > self.pilot_timeout_s:
            self._disarm(f"pilot input failsafe: no MANUAL_CONTROL for "
                         f"{self.pilot_timeout_s:g} s")

    def _disarm(self, reason: str) -> None:
        self._state.armed = False
        self._state.control = (0, 0, 500, 0)
        self._state.failsafe = reason
        self._event(f"{reason}: disarmed")

    def _handle(self, message, now: float, m) -> None:
        kind = message.get_type()
        if kind == "BAD_DATA":
            return
        s = self._state
        fields = {k: v for k, v in message.to_dict().items() if k != "mavpackettype"}
        source = message.get_srcSystem()
        taken = True
        if kind == "HEARTBEAT":
            if source == MAVLINK_GCS_SYSTEM:
                s.last_gcs_s = now
                self.gcs_heartbeats.append(now)
        elif kind == "MANUAL_CONTROL":
            taken = source == MAVLINK_GCS_SYSTEM and message.target == self.system
            if taken:
                s.control = (message.x, message.y, message.z, message.r)
                s.last_pilot_s = s.last_gcs_s = now  # ArduSub counts it as a GCS heartbeat too
        elif kind == "COMMAND_LONG":
            taken = message.target_system in (0, self.system)  # 0: every system (broadcast)
            if taken:
                result = self._command(message, now, m)
                if not self._silent.is_set():
                    self._link.mav.command_ack_send(message.command, result)
        elif kind == "SET_MODE":
            taken = message.target_system == self.system
            if taken:
                self._set_mode(int(message.custom_mode))
        self.received.append(Received(now, kind, fields, s.armed, s.mode, taken))

    def _command(self, message, now: float, m) -> int:
        s = self._state
        if message.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
            if message.param1 == 1.0:
                if self.refuse_arming:
                    self._link.mav.statustext_send(m.MAV_SEVERITY_CRITICAL,
                                                   self.refuse_arming.encode()[:50])
                    self._event(f"refused to arm: {self.refuse_arming}")
                    return m.MAV_RESULT_FAILED
                if not s.armed:
                    s.armed, s.failsafe = True, ""
                    s.last_pilot_s = s.last_gcs_s = now  # the failsafe timers start now
                    s.control = (0, 0, 500, 0)
                    self._event("armed")
                return m.MAV_RESULT_ACCEPTED
            if message.param1 == 0.0:
                if s.armed:
                    s.armed = False
                    s.control = (0, 0, 500, 0)
                    self._event("disarmed")
                return m.MAV_RESULT_ACCEPTED
            return m.MAV_RESULT_UNSUPPORTED
        if message.command == m.MAV_CMD_DO_SET_MODE:
            return m.MAV_RESULT_ACCEPTED if self._set_mode(int(message.param2)) else \
                m.MAV_RESULT_FAILED
        return m.MAV_RESULT_UNSUPPORTED

    def _set_mode(self, number: int) -> bool:
        if number not in MODE_NAMES:
            return False
        if MODE_NAMES[number] != self._state.mode:
            self._state.mode = MODE_NAMES[number]
            self._event(f"mode {self._state.mode}")
        return True

    def _send(self, kind: str, now: float, m) -> None:
        s = self._state
        mav = self._link.mav
        boot_ms = int(now * 1e3)
        if kind == "HEARTBEAT":
            base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | \
                m.MAV_MODE_FLAG_STABILIZE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if s.armed else 0)
            status = m.MAV_STATE_CRITICAL if s.failsafe else \
                m.MAV_STATE_ACTIVE if s.armed else m.MAV_STATE_STANDBY
            mav.heartbeat_send(getattr(m, f"MAV_TYPE_{self.vehicle_type}"),
                               m.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                               MODES[s.mode], status)
        elif kind == "ATTITUDE":
            yaw = (s.heading_rad + math.pi) % (2 * math.pi) - math.pi  # ArduPilot's ±π
            rate = YAW_RATE_RAD_S * s.control[3] / 1000.0 if s.armed else 0.0
            mav.attitude_send(boot_ms, 0.0, 0.0, yaw, 0.0, 0.0, rate)
        elif kind == "SCALED_PRESSURE2":
            pressure = SURFACE_HPA + WATER_DENSITY * GRAVITY * s.depth_m / 100.0
            mav.scaled_pressure2_send(boot_ms, pressure, 0.0, 1500)
        elif kind == "RAW_IMU":
            rate = YAW_RATE_RAD_S * s.control[3] / 1000.0 if s.armed else 0.0
            # at rest, level: the accelerometer reads −1 g on body z (FRD), in mG as ArduPilot
            mav.raw_imu_send(int(now * 1e6), 0, 0, -1000, 0, 0, round(rate * 1e3), 0, 0, 0)
        elif kind == "VFR_HUD":
            mav.vfr_hud_send(0.0, 0.0, round(math.degrees(s.heading_rad)) % 360, 0,
                             -s.depth_m, 0.0)


def write_received(stub: ArduSubStub, path) -> int:
    """The MANUAL_CONTROL messages ``stub`` received and took, as CSV (t, x, y, z, r, armed,
    mode); returns how many."""
    rows = stub.manual_controls()
    with open(path, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["t", "x", "y", "z", "r", "armed", "mode"])
        for r in rows:
            f = r.fields
            writer.writerow([f"{r.t:.4f}", f["x"], f["y"], f["z"], f["r"], int(r.armed), r.mode])
    return len(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m rovlib.sim.ardusub",
        description="An ArduSub-like MAVLink endpoint on the loopback interface: sends to "
                    "127.0.0.1:PORT (run rovlib live --vehicle mavlink:udpin:127.0.0.1:PORT) "
                    "and writes the MANUAL_CONTROL it received as CSV when it ends.")
    parser.add_argument("--port", type=int, default=14550)
    parser.add_argument("--duration", type=float, default=90.0, help="seconds to run")
    parser.add_argument("--record", required=True, metavar="CSV",
                        help="the MANUAL_CONTROL messages received")
    args = parser.parse_args(argv)
    with ArduSubStub(args.port) as stub:
        try:
            time.sleep(args.duration)
        except KeyboardInterrupt:
            pass
    count = write_received(stub, args.record)
    for t, text in stub.events:
        print(f"{t:8.2f} s  {text}")
    print(f"{count} MANUAL_CONTROL received and taken; wrote {args.record}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
