"""A real vehicle on MAVLink: ArduSub (the BlueROV2's autopilot) behind the loop's vehicle
interface (``rovlib.control.vehicles``), spoken to through pymavlink's ardupilotmega dialect (MAVLink 2).

rovlib talks to the autopilot as a ground station does: system 255, ArduSub's default
``SYSID_MYGCS`` (ArduSub takes MANUAL_CONTROL from that system only), component 190
(MAV_COMP_ID_MISSIONPLANNER). ``rovlib live --vehicle mavlink:udpin:0.0.0.0:14550`` listens where a
BlueROV2's companion computer sends (the part after ``mavlink:`` is a pymavlink connection string:
``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``).

What the connection does:

- **Which vehicle.** A link often carries several systems and components (a companion computer,
  cameras, a second ground station, another vehicle). Heartbeats of ground stations and of
  components without an autopilot are never taken for the vehicle. The vehicle is the system
  named in the connection string, ``mavlink:udpin:0.0.0.0:14550?system=1`` (it must be a
  submarine), else the one submarine on ArduPilot (MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA)
  heard within ``discovery_s`` of the first heartbeat (a little over one 1 Hz beat, so that every
  vehicle on the link has been heard once); none, or several, is a refusal naming what was heard.
  From then on every message from another system is ignored, and nothing is ever sent to one.
- **Heartbeats both ways.** It refuses to start until the vehicle's HEARTBEAT arrives; it sends its own HEARTBEAT at 1 Hz from a thread of its own, so that a
  slow loop never looks like a lost ground station to ArduSub's GCS failsafe (FS_GCS_ENABLE,
  FS_GCS_TIMEOUT). No vehicle heartbeat for ``link_timeout_s`` (3 s: three missed 1 Hz beats) is
  a lost link: it stops commanding, for the rest of the run, and says so (``status``, the run
  log's status column, ``events``). ArduSub's own failsafes then take over: no MANUAL_CONTROL for
  FS_PILOT_TIMEOUT (3 s) disarms it, no GCS heartbeat for FS_GCS_TIMEOUT does too (defaults).
- **Readings.** A thread reads every message and keeps the latest ATTITUDE (heading, roll, pitch,
  rates), SCALED_PRESSURE2 (the external depth sensor, Bar30 on a BlueROV2), VFR_HUD (ArduSub's
  own depth: alt = −depth) and RAW_IMU (ArduPilot sends it scaled: mG and mrad/s), each with its
  own vehicle timestamp and the local time it arrived (``telemetry()`` gives both and the age).
  ``readings()`` makes ``rovlib.control.vehicles.Readings`` of them; a value older than ``max_age_s`` is
  NaN, which the loop treats as a missing reading. Depth is (p − p_surface) / (ρ g) from
  SCALED_PRESSURE2 (defaults: 1013.25 hPa, fresh water 997 kg/m³; the loop only holds depth
  *differences*, so the surface pressure's offset does not matter to it), else −VFR_HUD.alt.
  Heading is ATTITUDE.yaw wrapped into [0, 2π) (the compass convention). An ATTITUDE whose
  angles are not finite or beyond ±π (pitch ±π/2), or whose rates are not finite or beyond
  ``MAX_RATE_RAD_S``, a pressure not finite or outside ``PRESSURE_HPA``, a VFR_HUD altitude
  beyond ``MAX_DEPTH_M``, is counted (``rejected``, by message) and never passed on: its
  readings are NaN (a missing reading, which the loop holds over, as for a NaN from the
  vehicle), and it gives no sample. Samples: an
  ``ImuSample`` per ATTITUDE, an ``InertialSample`` per RAW_IMU (specific force = accelerometer ×
  9.80665e-3 m/s² per mG, body FRD axes as rovlib's; gyro mrad/s × 1e-3), timed by the vehicle's
  own clock (time since boot, s), so that their spacing is the vehicle's.
- **Nothing that moves the vehicle without ``arm=True``** (``--arm``). Without it the connection
  is a dry run: it reads, sends heartbeats only, and keeps what it would have sent
  (``not_sent``). With it, ``start()`` (called by ``rovlib.live.loop.fly`` just before the first loop)
  asks for MANUAL and arms, each confirmed by the vehicle's heartbeat (a refusal is a
  RovlibError naming the autopilot's answer); MANUAL_CONTROL is sent only while the vehicle's
  heartbeat says it is armed, one per loop; ``stop()`` sends neutral and disarms.
- **Modes.** MANUAL while the loop's controllers drive; ALT_HOLD, ArduSub's depth (and heading)
  hold, in the loop's safe state, with neutral sticks. A mode the vehicle does not take within
  ``mode_timeout_s``, a mode it changes to by itself, or a disarm it was not asked for (the pilot
  or one of its failsafes) stops rovlib commanding, and says so.
- **As a sensor only** (``rovlib.live.mavlink_sensor.MavlinkSensor``, ``--sensor-only``): the same
  connection that never commands, sending the loop's velocity and distance to ArduSub's EKF as a
  DVL does instead (docs/ardusub.md).

The loop's normalised demands (``rovlib.live.piloting.Decision``; docs/design.md, § Frames, signs of the
controllers) map onto MANUAL_CONTROL (``manual_control``), each demand clipped to [−1, 1] and a
non-finite one taken as 0, so NaN is never sent (the fields are integers):

    x = 1000 · surge      forward positive (ArduSub: forward thrust)
    y = 0                 no sway controller
    z = 500 − 500 · heave rovlib's heave is positive *down* (body z); ArduSub's z runs 0 (full
                          down) … 500 (neutral) … 1000 (full up)
    r = 1000 · yaw        positive = turn to starboard, heading increasing (ArduSub: yaw right)

and in the safe state: x = y = r = 0, z = 500 in ALT_HOLD. ArduSub scales the sticks by its pilot
gain (JS_GAIN, 0.5 by default) into RC overrides of 1100–1900 µs (``Sub::
transform_manual_control_to_rc_override``): the loop's full demand is the pilot's full stick, not
the thrusters' full force; the fuzzy controllers' scaling factors are for the simulated vehicle
and need tuning on a real one.

Reference: MAVLink common and ardupilotmega message sets (mavlink.io); ArduSub's
``GCS_MAVLink_Sub.cpp`` (MANUAL_CONTROL accepted from SYSID_MYGCS only), ``joystick.cpp`` and
``Parameters.cpp`` (FS_GCS_ENABLE = disarm, FS_PILOT_INPUT = disarm after 3 s, by default).
"""

from __future__ import annotations

import collections
import math
import os
import threading
import time
from dataclasses import dataclass

import numpy as np

from rovlib.control.allocation import LAYOUTS
from rovlib.core.errors import RovlibError, require_positive
from rovlib.core.measurements import ImuSample, InertialSample
from rovlib.control.vehicles import Readings

PREFIX = "mavlink:"
SCHEMES = ("udpin:", "udpout:", "tcp:", "tcpin:")
GCS_SYSTEM = 255  # ArduSub's default SYSID_MYGCS: MANUAL_CONTROL from any other system is ignored
GCS_COMPONENT = 190  # MAV_COMP_ID_MISSIONPLANNER
HEARTBEAT_PERIOD_S = 1.0  # MAVLink's heartbeat rate, and the one ArduSub's failsafe expects
MODES = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "CIRCLE": 7,
         "SURFACE": 9, "POSHOLD": 16, "MANUAL": 19}  # ArduSub's custom_mode numbers
MODE_NAMES = {number: name for name, number in MODES.items()}
STANDARD_GRAVITY = 9.80665  # m/s², ArduPilot's GRAVITY_MSS (RAW_IMU's mG)
SAMPLE_BUFFER = 2000  # samples kept between two loops at most (20 s of a 100 Hz IMU)
DISCOVERY_S = 1.5  # listening for other vehicles after the first heartbeat: one 1 Hz beat + 50 %
MAX_RATE_RAD_S = math.radians(2000.0)  # the widest range of a MEMS gyro (±2000 °/s)
PRESSURE_HPA = (1.0, 100_000.0)  # absolute pressure a depth sensor can read: to 1000 m of water
MAX_DEPTH_M = 11_000.0  # VFR_HUD's altitude: no sea is deeper
SYSTEM_OPTION = "?system="  # mavlink:CONNECTION?system=N: the vehicle's MAVLink system id


@dataclass(frozen=True)
class ManualControl:
    """One MANUAL_CONTROL message's axes (integers, as on the wire)."""

    x: int
    y: int
    z: int
    r: int

    def as_tuple(self) -> tuple[int, int, int, int]:
        return (self.x, self.y, self.z, self.r)


NEUTRAL = ManualControl(0, 0, 500, 0)


def manual_control(surge: float, yaw: float, heave: float) -> ManualControl:
    """The loop's normalised demands as MANUAL_CONTROL axes (the module docstring's mapping):
    each demand clipped to [−1, 1], a non-finite one taken as 0, rounded to the nearest integer."""
    def unit(value) -> float:
        try:
            value = float(value)
        except (TypeError, ValueError):
            return 0.0
        return min(1.0, max(-1.0, value)) if math.isfinite(value) else 0.0

    return ManualControl(x=round(1000 * unit(surge)), y=0, z=round(500 - 500 * unit(heave)),
                         r=round(1000 * unit(yaw)))


def parse_vehicle(spec: str) -> str:
    """The pymavlink connection string of ``mavlink:CONNECTION`` (with its ``?system=N``, if
    any), or a RovlibError saying what a vehicle is written as."""
    if not spec.startswith(PREFIX):
        raise RovlibError(f"unknown vehicle {spec!r}: give mavlink:CONNECTION, e.g. "
                          f"mavlink:udpin:0.0.0.0:14550")
    device, system = split_connection(spec[len(PREFIX):], spec)
    if not device.startswith(SCHEMES) or device.count(":") != 2 or \
            not device.rsplit(":", 1)[1].isdigit():
        raise RovlibError(f"vehicle {spec!r}: the connection must be one of "
                          f"{', '.join(s + 'HOST:PORT' for s in SCHEMES)}, optionally followed "
                          f"by {SYSTEM_OPTION}N (serial links need pyserial, which rovlib does "
                          f"not install: use the companion computer's UDP endpoint)")
    return spec[len(PREFIX):]


def split_connection(connection: str, spec: str | None = None) -> tuple[str, int | None]:
    """``(pymavlink connection string, system id or None)`` of ``HOST:PORT?system=N``; a bad
    id is a RovlibError naming ``spec`` (the user's text, default the connection)."""
    device, option, system = connection.partition(SYSTEM_OPTION)
    if not option:
        return connection, None
    if not system.isdigit() or not 1 <= int(system) <= 255:
        raise RovlibError(f"vehicle {spec or connection!r}: {SYSTEM_OPTION}N wants a MAVLink "
                          f"system id from 1 to 255, got {system!r}")
    return device, int(system)


def _mavlink():
    """pymavlink's MAVLink 2 ardupilotmega dialect (imported on first use: only a MAVLink vehicle
    needs it)."""
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega


class MavlinkVehicle:
    """The connection to an ArduSub vehicle (the module docstring): ``VehicleInterface`` plus
    ``demand`` (the loop's demands, as MANUAL_CONTROL), ``start`` (mode and arming, with
    ``arm=True`` only), ``status``, ``telemetry``, ``report`` and ``close``.

    ``connection`` is a pymavlink connection string (``udpin:0.0.0.0:14550``); the constructor
    returns once the vehicle's heartbeat has arrived, or raises a RovlibError after
    ``heartbeat_timeout_s``. ``on_event(text)``, if given, hears every event as it happens (the
    command line prints them). Close it (``close()`` or ``with``) to end its threads and socket.
    """

    layout = LAYOUTS["bluerov2"]  # for the loop's own mixing; ArduSub mixes its thrusters itself

    def __init__(self, connection: str, *, arm: bool = False, heartbeat_timeout_s: float = 5.0,
                 link_timeout_s: float = 3.0, max_age_s: float = 1.0, mode_timeout_s: float = 3.0,
                 surface_hpa: float = 1013.25, water_density_kg_m3: float = 997.0,
                 discovery_s: float = DISCOVERY_S, on_event=None):
        self.connection = connection
        device, self.system = split_connection(connection)
        self.arm_allowed = bool(arm)
        self.link_timeout_s = require_positive("link timeout", link_timeout_s)
        self.max_age_s = require_positive("reading age limit", max_age_s)
        self.mode_timeout_s = require_positive("mode timeout", mode_timeout_s)
        self.surface_pa = require_positive("surface pressure", surface_hpa) * 100.0
        self.water_density = require_positive("water density", water_density_kg_m3)
        self._on_event = on_event
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._closing = threading.Event()
        self._heard = threading.Event()
        self._t0 = time.monotonic()
        self._target: tuple[int, int] | None = None
        self._heartbeat: tuple[object, float] | None = None  # (message, local time)
        self._vehicles: dict[tuple[int, int], object] = {}  # every vehicle heard: its heartbeat
        self._vehicles_at: dict[tuple[int, int], float] = {}  # and when it arrived
        self.rejected: collections.Counter = collections.Counter()  # messages out of range
        self._bad: set[str] = set()  # kinds whose latest message was out of range
        self._latest: dict[str, tuple[object, float]] = {}
        self._samples: collections.deque = collections.deque(maxlen=SAMPLE_BUFFER)
        self._acks: dict[int, tuple[int, float]] = {}
        self._texts: collections.deque = collections.deque(maxlen=5)
        self._receive_error = ""
        self.events: list[tuple[float, str]] = []
        self.not_sent: list[ManualControl] = []  # what a dry run would have sent, per loop
        self.sent = 0  # MANUAL_CONTROL messages sent
        self.nan_readings = 0
        self._commanding = False
        self._given_up = ""
        self._wanted_mode = "MANUAL"
        self._mode_requested_at = 0.0
        self._link_lost_said = False
        self._link = self._open(device)
        self._threads = [threading.Thread(target=self._receive, name="mavlink-receive",
                                          daemon=True),
                         threading.Thread(target=self._beat, name="mavlink-heartbeat",
                                          daemon=True)]
        for thread in self._threads:
            thread.start()
        timeout = require_positive("heartbeat timeout", heartbeat_timeout_s)
        if not self._heard.wait(timeout):
            self.close()
            raise RovlibError(f"no heartbeat from a vehicle on {connection} within "
                              f"{heartbeat_timeout_s:g} s: is it powered, and is this where its "
                              f"MAVLink is sent? (nothing was sent to it)")
        try:
            self._choose(timeout, require_positive("discovery time", discovery_s))
        except RovlibError:
            self.close()
            raise

    def _choose(self, timeout_s: float, discovery_s: float) -> None:
        """Take the vehicle (the module docstring, "Which vehicle"), or a RovlibError naming
        what was heard."""
        m = _mavlink()
        deadline = time.monotonic() + (timeout_s if self.system is not None else discovery_s)
        while time.monotonic() < deadline:
            if self.system is not None and self._candidates(self.system):
                break
            time.sleep(0.02)
        heard = self._heard_list()
        if self.system is not None:
            chosen = self._candidates(self.system)
            if not chosen:
                raise RovlibError(f"no heartbeat from system {self.system} on {self.connection} "
                                  f"within {timeout_s:g} s; heard {heard}")
        else:
            chosen = [s for s in self._candidates() if self._vehicles[s].type ==
                      m.MAV_TYPE_SUBMARINE and self._vehicles[s].autopilot ==
                      m.MAV_AUTOPILOT_ARDUPILOTMEGA]
            systems = sorted({source[0] for source in chosen})
            if len(systems) > 1:
                raise RovlibError(f"{len(systems)} submarines on {self.connection} (systems "
                                  f"{', '.join(map(str, systems))}): name one, e.g. "
                                  f"{PREFIX}{self.connection}{SYSTEM_OPTION}{systems[0]}")
            if not chosen:
                raise RovlibError(f"no ArduSub submarine on {self.connection}: heard {heard} "
                                  f"(rovlib's modes and stick mapping are ArduSub's)")
        target = chosen[0]
        kind = self._vehicles[target].type
        if kind != m.MAV_TYPE_SUBMARINE:
            raise RovlibError(f"the vehicle on {self.connection} is {_type_name(kind)}, not a "
                              f"submarine (ArduSub): rovlib's modes and stick mapping are "
                              f"ArduSub's")
        with self._lock:
            self._target = target
            self._heartbeat = (self._vehicles[target], self._vehicles_at[target])

    def _candidates(self, system: int | None = None) -> list[tuple[int, int]]:
        """The vehicles heard (of ``system``), autopilots on ArduPilot first, by source."""
        m = _mavlink()
        with self._lock:
            found = [s for s in self._vehicles if system is None or s[0] == system]
            return sorted(found, key=lambda s: (self._vehicles[s].autopilot !=
                                                m.MAV_AUTOPILOT_ARDUPILOTMEGA, s))

    def _heard_list(self) -> str:
        with self._lock:
            vehicles = dict(self._vehicles)
        return "; ".join(f"system {s} component {c}: {_type_name(h.type)} on "
                         f"{_autopilot_name(h.autopilot)}" for (s, c), h in
                         sorted(vehicles.items())) or "no vehicle"

    # -- the link ---------------------------------------------------------------------------

    @staticmethod
    def _open(connection: str):
        os.environ.setdefault("MAVLINK20", "1")  # pymavlink picks MAVLink 2 from this variable
        from pymavlink import mavutil

        try:
            return mavutil.mavlink_connection(connection, source_system=GCS_SYSTEM,
                                              source_component=GCS_COMPONENT,
                                              dialect="ardupilotmega")
        except (OSError, ValueError) as error:
            raise RovlibError(f"cannot open the MAVLink connection {connection}: "
                              f"{error}") from None

    def _send(self, send) -> None:
        with self._send_lock:
            if not self._closing.is_set():
                send(self._link.mav)

    def _receive(self) -> None:
        while not self._closing.is_set():
            try:
                message = self._link.recv_match(blocking=True, timeout=0.05)
            except Exception as error:  # a closed or broken socket ends the link
                if not self._closing.is_set():
                    self._receive_error = str(error) or type(error).__name__
                return
            if message is not None:
                self._on_message(message, time.monotonic())

    def _beat(self) -> None:
        m = _mavlink()
        while not self._heard.wait(0.05):  # a udpin link can answer only once it has heard
            if self._closing.is_set():
                return
        while True:
            self._send(lambda mav: mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0,
                                                      0, m.MAV_STATE_ACTIVE))
            if self._closing.wait(HEARTBEAT_PERIOD_S):
                return

    def _on_message(self, message, now: float) -> None:
        m = _mavlink()
        kind = message.get_type()
        source = (message.get_srcSystem(), message.get_srcComponent())
        if kind == "HEARTBEAT":
            if message.type == m.MAV_TYPE_GCS or message.autopilot == m.MAV_AUTOPILOT_INVALID:
                return  # another ground station, a camera, ...: not the vehicle
            with self._lock:
                self._vehicles[source] = message
                self._vehicles_at[source] = now
                if source == self._target:
                    self._heartbeat = (message, now)
            self._heard.set()
            return
        if self._target is None or source[0] != self._target[0]:
            return  # another system's, or before the vehicle is known
        with self._lock:
            if kind in ("ATTITUDE", "SCALED_PRESSURE2", "VFR_HUD", "RAW_IMU"):
                self._latest[kind] = (message, now)
                if _in_range(message):
                    self._bad.discard(kind)
                else:  # kept for telemetry(); readings() and the samples never see it
                    self._bad.add(kind)
                    self.rejected[kind] += 1
                    return
            if kind == "ATTITUDE":
                self._samples.append(ImuSample(message.time_boot_ms * 1e-3, message.roll,
                                               message.pitch, message.yawspeed))
            elif kind == "RAW_IMU" and "ATTITUDE" in self._latest:
                attitude = self._latest["ATTITUDE"][0]
                force = np.array([message.xacc, message.yacc, message.zacc], float) * \
                    STANDARD_GRAVITY * 1e-3
                rate = np.array([message.xgyro, message.ygyro, message.zgyro], float) * 1e-3
                self._samples.append(InertialSample(message.time_usec * 1e-6, force, rate,
                                                    attitude.roll, attitude.pitch))
            elif kind == "COMMAND_ACK":
                self._acks[message.command] = (message.result, now)
            elif kind == "STATUSTEXT":
                self._texts.append(message.text)

    # -- the vehicle's state ----------------------------------------------------------------

    def _state(self) -> tuple[bool, str, float]:
        """(armed, mode name, age of the last heartbeat in s) from the vehicle's heartbeat."""
        m = _mavlink()
        with self._lock:
            message, at = self._heartbeat
        armed = bool(message.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
        return armed, MODE_NAMES.get(message.custom_mode, str(message.custom_mode)), \
            time.monotonic() - at

    @property
    def armed(self) -> bool:
        return self._state()[0]

    @property
    def mode(self) -> str:
        return self._state()[1]

    def telemetry(self) -> dict[str, dict]:
        """The latest of each message kept: its fields, ``time_boot_s`` (the vehicle's clock,
        where the message has one) and ``age_s`` (since it arrived here)."""
        now = time.monotonic()
        with self._lock:
            latest = dict(self._latest)
            if self._heartbeat is not None:
                latest["HEARTBEAT"] = self._heartbeat
        result = {}
        for kind, (message, at) in latest.items():
            fields = {k: v for k, v in message.to_dict().items() if k != "mavpackettype"}
            boot = fields["time_boot_ms"] * 1e-3 if "time_boot_ms" in fields else \
                fields["time_usec"] * 1e-6 if "time_usec" in fields else math.nan
            result[kind] = {**fields, "time_boot_s": boot, "age_s": now - at}
        return result

    def readings(self) -> Readings:
        now = time.monotonic()
        with self._lock:
            fresh = {k: m for k, (m, at) in self._latest.items()
                     if now - at <= self.max_age_s and k not in self._bad}
            samples = tuple(self._samples)
            self._samples.clear()
        heading = roll = pitch = depth = math.nan
        attitude = fresh.get("ATTITUDE")
        if attitude is not None:
            heading = attitude.yaw % (2 * math.pi)
            roll, pitch = attitude.roll, attitude.pitch
        if "SCALED_PRESSURE2" in fresh:
            pressure_pa = fresh["SCALED_PRESSURE2"].press_abs * 100.0
            depth = (pressure_pa - self.surface_pa) / (self.water_density * STANDARD_GRAVITY)
        elif "VFR_HUD" in fresh:
            depth = -fresh["VFR_HUD"].alt
        self.nan_readings += sum(not math.isfinite(v) for v in (heading, depth, roll))
        return Readings(now - self._t0, heading, roll, pitch, depth, samples)

    # -- commanding -------------------------------------------------------------------------

    def _event(self, text: str) -> None:
        self.events.append((time.monotonic() - self._t0, text))
        if self._on_event is not None:
            self._on_event(text)

    def _give_up(self, reason: str) -> None:
        if self._commanding:
            self._commanding = False
            self._given_up = f"not commanding: {reason}"
            self._event(f"{reason}; rovlib stopped commanding (ArduSub's own failsafes are in "
                        f"charge)")

    def _request_mode(self, name: str) -> None:
        m = _mavlink()
        target = self._target[0]
        self._wanted_mode, self._mode_requested_at = name, time.monotonic()
        self._send(lambda mav: mav.set_mode_send(target, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                 MODES[name]))

    def _wait(self, condition, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            time.sleep(0.02)
        return condition()

    def _command(self, command: int, *params: float) -> None:
        target_system, target_component = self._target
        with self._lock:
            self._acks.pop(command, None)
        values = (list(params) + [0.0] * 7)[:7]
        self._send(lambda mav: mav.command_long_send(target_system, target_component, command,
                                                     0, *values))

    def _refusal(self, command: int) -> str:
        """The autopilot's negative answer to ``command`` ('' if none yet), with its last text."""
        m = _mavlink()
        with self._lock:
            ack = self._acks.get(command)
            texts = list(self._texts)
        if ack is None or ack[0] in (m.MAV_RESULT_ACCEPTED, m.MAV_RESULT_IN_PROGRESS):
            return ""
        name = m.enums["MAV_RESULT"][ack[0]].name if ack[0] in m.enums["MAV_RESULT"] else ack[0]
        return f"{name}" + (f", '{texts[-1]}'" if texts else "")

    def start(self, timeout_s: float = 5.0) -> None:
        """With ``arm=True``: MANUAL, then armed, each confirmed by the vehicle's heartbeat
        within ``timeout_s`` (else a RovlibError naming what the vehicle said); from then on
        ``demand`` commands. A dry run (``arm=False``) sends nothing here."""
        if not self.arm_allowed:
            return
        m = _mavlink()
        self._request_mode("MANUAL")
        if not self._wait(lambda: self.mode == "MANUAL", timeout_s):
            raise RovlibError(f"the vehicle did not enter MANUAL within {timeout_s:g} s (it is "
                              f"in {self.mode}); it was not armed")
        if not self.armed:  # (armed already, e.g. by the pilot: taken over as it is)
            self._command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if not self._wait(lambda: self.armed or self._refusal(m.MAV_CMD_COMPONENT_ARM_DISARM),
                          timeout_s) or not self.armed:
            refusal = self._refusal(m.MAV_CMD_COMPONENT_ARM_DISARM)
            raise RovlibError("the vehicle refused to arm" + (f" ({refusal})" if refusal else
                                                             f" within {timeout_s:g} s"))
        self._mode_requested_at = time.monotonic()
        self._commanding, self._given_up = True, ""
        self._event("armed in MANUAL: commanding")

    @property
    def status(self) -> str:
        """'' while all is well (or in a dry run with the link up); else why rovlib is not
        commanding, or that the link is lost (checked now, as ``demand`` checks it)."""
        self._check()
        if self._given_up:
            return self._given_up
        age = self._state()[2]
        if age > self.link_timeout_s:
            return f"link lost: no heartbeat for {age:.1f} s"
        return ""

    def _check(self) -> None:
        """Give up commanding on a lost link, a disarm or a mode nobody here asked for."""
        armed, mode, age = self._state()
        if age > self.link_timeout_s:
            if not self._link_lost_said:
                self._link_lost_said = True
                self._event(f"link lost: no heartbeat for {age:.1f} s")
            self._give_up(f"link lost (no heartbeat for {age:.1f} s)")
            return
        self._link_lost_said = False
        if not self._commanding:
            return
        if not armed:
            self._give_up("the vehicle disarmed (its failsafe, or the pilot)")
        elif mode != self._wanted_mode and \
                time.monotonic() - self._mode_requested_at > self.mode_timeout_s:
            self._give_up(f"the vehicle is in {mode}, not {self._wanted_mode} (a failsafe, or "
                          f"the pilot)")

    def demand(self, surge: float, yaw: float, heave: float, safe: bool) -> ManualControl | None:
        """One loop's demands: MANUAL_CONTROL sent (and returned) while commanding; ALT_HOLD
        with neutral sticks in the safe state, MANUAL otherwise. None if nothing was sent (a dry
        run keeps it in ``not_sent``)."""
        wanted = "ALT_HOLD" if safe else "MANUAL"
        control = NEUTRAL if safe else manual_control(surge, yaw, heave)
        self._check()
        if not self.arm_allowed:
            self.not_sent.append(control)
            return None
        if not self._commanding:
            return None
        if wanted != self._wanted_mode:
            self._request_mode(wanted)
            self._event(f"asked for {wanted}" + (" (the loop's safe state)" if safe else ""))
        self._send_control(control)
        return control

    def _send_control(self, control: ManualControl) -> None:
        target = self._target[0]
        self._send(lambda mav: mav.manual_control_send(target, *control.as_tuple(), 0))
        self.sent += 1

    def apply(self, commands, period_s: float) -> None:
        """Per-thruster commands are not what ArduSub takes: ``rovlib.live.loop.fly`` calls
        ``demand`` on this vehicle instead."""
        raise RovlibError("a MAVLink vehicle takes the loop's demands (demand), not thruster "
                          "commands: ArduSub mixes its own thrusters")

    def stop(self) -> None:
        """Neutral sticks, then disarm (confirmed by the heartbeat within 3 s), if commanding
        (not over a lost link: ArduSub's failsafes have it then)."""
        self._check()
        if not self._commanding:
            return
        m = _mavlink()
        self._send_control(NEUTRAL)
        self._command(m.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        self._commanding = False
        if self._wait(lambda: not self.armed, 3.0):
            self._event("disarmed")
        else:
            self._event("asked to disarm, but the vehicle's heartbeat still says armed")

    def report(self) -> dict:
        """The vehicle's part of the run's summary (``rovlib.live.loop.fly``)."""
        armed, mode, age = self._state()
        rejected = [f"{n} {kind} out of range, not passed on"
                    for kind, n in sorted(self.rejected.items())]
        return {"vehicle": self.connection, "vehicle_commands_sent": self.sent,
                "vehicle_not_sent": len(self.not_sent), "vehicle_dry_run": not self.arm_allowed,
                "vehicle_events": [text for _, text in self.events] + rejected,
                "vehicle_mode": mode, "vehicle_armed": armed}

    def close(self) -> None:
        """``stop()``, then end the threads and the socket; idempotent."""
        if self._closing.is_set():
            return
        try:
            if self._heartbeat is not None:
                self.stop()
        finally:
            with self._send_lock:
                self._closing.set()
            for thread in self._threads:
                thread.join(timeout=2.0)
            self._link.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _in_range(message) -> bool:
    """Whether a reading message's values can be true (the module docstring, "Readings")."""
    kind = message.get_type()
    if kind == "ATTITUDE":
        angles = (message.roll, message.pitch, message.yaw)
        rates = (message.rollspeed, message.pitchspeed, message.yawspeed)
        return all(math.isfinite(v) for v in (*angles, *rates)) and \
            max(abs(message.roll), abs(message.yaw)) <= math.pi + 1e-6 and \
            abs(message.pitch) <= math.pi / 2 + 1e-6 and \
            max(abs(v) for v in rates) <= MAX_RATE_RAD_S
    if kind == "SCALED_PRESSURE2":
        return math.isfinite(message.press_abs) and \
            PRESSURE_HPA[0] <= message.press_abs <= PRESSURE_HPA[1]
    if kind == "VFR_HUD":
        return math.isfinite(message.alt) and abs(message.alt) <= MAX_DEPTH_M
    return True  # RAW_IMU: integers on the wire


def _type_name(number: int) -> str:
    entry = _mavlink().enums["MAV_TYPE"].get(number)
    return entry.name if entry is not None else f"MAV_TYPE {number}"


def _autopilot_name(number: int) -> str:
    entry = _mavlink().enums["MAV_AUTOPILOT"].get(number)
    return entry.name if entry is not None else f"MAV_AUTOPILOT {number}"


__all__ = ["MavlinkVehicle", "ManualControl", "NEUTRAL", "manual_control", "parse_vehicle",
           "split_connection"]
