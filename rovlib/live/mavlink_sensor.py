"""rovlib as ArduSub's velocity and distance sensor: the stereo pair where a DVL would be
(``rovlib live --vehicle mavlink:… --sensor-only``; how to set ArduSub up: docs/ardusub.md).

``MavlinkSensor`` is ``rovlib.live.mavlink.MavlinkVehicle`` (the same discovery of the vehicle, the
same 1 Hz ground-station heartbeat from its own thread, the same readings) that never commands:
it never sets a mode, never arms, never sends MANUAL_CONTROL (``start``, ``demand``, ``apply``
and ``stop`` send nothing). Instead ``rovlib.live.loop.fly`` hands it every loop's ``Decision``
(``sense``), and it sends at most one message of each kind per loop, as the Water Linked DVL's
driver for ArduSub does (bluerobotics/BlueOS-Water-Linked-DVL, ``dvl.py`` ``handle_velocity``):

- **VISION_POSITION_DELTA** — what ArduPilot's visual odometry takes as body-frame odometry
  (``AP_VisualOdom_Backend::handle_vision_position_delta_msg`` → ``NavEKF3_core::
  writeBodyFrameOdom``), with VISO_TYPE = 1 (MAVLink):

  - ``time_usec``: the frame's time on the source's clock, µs (monotonic; ArduPilot stamps the
    message with its own arrival time less VISO_DELAY_MS and does not read this field);
  - ``time_delta_usec``: the interval the velocity spans (the frames' own clock, µs; after a
    dropped frame it spans both periods);
  - ``angle_delta`` = ω_b Δt (rad), the rotation vector from the previous body frame to the
    current one, ω_b the camera's angular rate in body axes;
  - ``position_delta`` = Exp(ω_b Δt)ᵀ v_b Δt (m): the displacement over the interval expressed
    in the *current* body frame, as MAVLink defines the field (v_b, the camera's mean velocity in
    body axes, is expressed in the interval's first frame, ``rovlib.sim.recording``'s truth
    contract); the velocity is that of the camera, not of the body's origin: ArduPilot's EKF
    removes the lever arm itself from VISO_POS_X/Y/Z and its own gyro (``FuseBodyVel``);
  - ``confidence`` (0–100 %): EKF3 turns it into the observation's standard error by
    velErr = EK3_VIS_VERR_MIN + (EK3_VIS_VERR_MAX − EK3_VIS_VERR_MIN)(1 − confidence/100), the
    same on all three axes (R_VEL = velErr²). rovlib inverts that model for its own σ, the
    square root of the largest eigenvalue of the velocity's covariance in body axes (the worst
    direction, as one σ must serve all three), times ``VARIANCE_SCALE``: confidence =
    100 (VERR_MAX − σ)/(VERR_MAX − VERR_MIN), clipped to 0–100. With ArduPilot's defaults
    (0.1 and 0.9 m/s) vision's σ of a few mm/s is 100 %: the EKF cannot be told an error below
    EK3_VIS_VERR_MIN. Give ``verr_min_m_s``/``verr_max_m_s`` the vehicle's values. A method
    without a covariance (the comparison methods, ORB-SLAM3) is sent at confidence 0, the EKF's
    largest error.

- **DISTANCE_SENSOR** — a downward rangefinder (``orientation`` MAV_SENSOR_ROTATION_PITCH_270,
  which ArduPilot's MAVLink rangefinder, RNGFND1_TYPE = 10 with RNGFND1_ORIENT = 25, matches
  on; ``AP_RangeFinder_MAVLink::handle_msg``): ``current_distance`` the range from the camera to
  the bottom along body z, cm (for an untilted camera the distance along its optical axis; a
  tilted one is turned to body z through the fitted bottom plane); ``min_distance`` and
  ``max_distance`` the vision's operating range (``operating_range``), cm; ``covariance`` its
  variance in cm² (times ``DISTANCE_VARIANCE_SCALE``), rounded *up* (the field's step is 1 cm²;
  255 would be "unknown"); ``signal_quality`` 100 (1 − σ/6 cm), clipped to 2–100 (MAVLink: 0
  is unknown, 1 invalid; 6 cm is the largest standard deviation the covariance field is meant
  for), which ArduSub compares with RNGFND_SQ_MIN (90 by default); ``type``
  MAV_DISTANCE_SENSOR_UNKNOWN (stereo vision is none of the listed kinds); ``time_boot_ms`` the
  frame's time, ms.

**Invalid intervals are not sent** (counted in ``skipped``, by reason): a velocity or a distance
the loop does not judge valid, a field that would not be finite. ArduPilot fuses a
VISION_POSITION_DELTA of confidence 0 all the same, at the largest error: the zeros an invalid
estimate holds would be fused as a standstill. Not sending is what the DVL driver does with an
invalid reading (it returns before sending anything), and it is what the EKF expects of a sensor
that sees nothing: it dead-reckons on its IMU, and declares the source lost after its own
timeouts (VisualOdom unhealthy after 300 ms without a message, the rangefinder NoData after
500 ms). No field is ever NaN.

**Why not VISION_SPEED_ESTIMATE.** ArduPilot reads it as a velocity in the earth frame (NED,
``AP_VisualOdom_MAV::handle_vision_speed_estimate`` → ``writeExtNavVelData``), with the fixed
error VISO_VEL_M_NSE: its covariance field is never read. rovlib's velocity is in body axes;
rotating it into NED would take the vehicle's heading from its own ATTITUDE, a few tens of ms old,
to give ArduSub back what its EKF rotates better itself, and the covariance would be lost on the
way. Sent beside the delta it would be fused twice. So rovlib sends the delta only.

How far the covariance can be trusted: on rendered flights (nine cells: surveys, a turn, 0.2–0.6
m, relief, turbid water, a 20° tilt; ``benchmarks/sensor_covariance.py``), 88 % of the true
velocity errors lay within the least-squares covariance's 95 % ellipse (3 dof) and 96 % within
that of the covariance × ``VARIANCE_SCALE``; docs/ardusub.md has the table.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from rovlib.core.errors import RovlibError, require_positive
from rovlib.live.mavlink import MavlinkVehicle, _mavlink

# The least-squares covariance of the velocity (``motion.twist_covariance``) under-covers the
# true errors of rendered flights (88 % within its 95 % ellipse over 299 intervals of nine cells,
# the 95th percentile of the normalised error 1.40 x the chi-square one): its variance times 1.5
# covers 96 % (``benchmarks/sensor_covariance.py``; docs/ardusub.md)
VARIANCE_SCALE = 1.5
# the distance's plane-fit variance likewise: 90 % within the 95 % interval as it is, 96 % x 2
# (over relief only 48 %: the plane is the local mean bottom, not the point under the axis)
DISTANCE_VARIANCE_SCALE = 2.0
# the distances rovlib's vision was measured over (the out-of-sample study, 0.2-2 m:
# results/outofsample.md; docs/design.md, § Out of sample), for a configuration whose search is
# not bounded by its own distance_range_m (``FAST`` searches the whole row)
OPERATING_RANGE_M = (0.2, 2.0)
VERR_MIN_M_S, VERR_MAX_M_S = 0.1, 0.9  # EK3_VIS_VERR_MIN, EK3_VIS_VERR_MAX: ArduPilot's defaults
WORST_DISTANCE_STD_M = 0.06  # MAVLink DISTANCE_SENSOR: "Max standard deviation is 6cm"
UNKNOWN_COVARIANCE = 255  # DISTANCE_SENSOR.covariance: UINT8_MAX if unknown
UINT16_MAX = 65535


def operating_range(config) -> tuple[float, float]:
    """(near, far) m the vision measures over: ``config.distance_range_m`` (a
    ``pipeline.PipelineConfig``) if it bounds the search, else ``OPERATING_RANGE_M``."""
    bounded = getattr(config, "distance_range_m", None)
    return tuple(float(v) for v in bounded) if bounded else OPERATING_RANGE_M


def rotation(vector) -> np.ndarray:
    """The rotation matrix Exp([θ]×) of the rotation vector θ (Rodrigues' formula)."""
    theta = np.asarray(vector, float)
    angle = float(np.linalg.norm(theta))
    K = np.array([[0.0, -theta[2], theta[1]], [theta[2], 0.0, -theta[0]],
                  [-theta[1], theta[0], 0.0]])
    if angle < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(angle) / angle * K + (1 - math.cos(angle)) / angle ** 2 * K @ K


def confidence(velocity_covariance, verr_min_m_s: float = VERR_MIN_M_S,
               verr_max_m_s: float = VERR_MAX_M_S, scale: float = VARIANCE_SCALE) -> float:
    """VISION_POSITION_DELTA's confidence (0-100) for the 3 x 3 velocity covariance (m²/s²): the
    EKF's model inverted for σ = sqrt(scale × largest eigenvalue) (the module docstring); 0 if
    the covariance is not finite."""
    covariance = np.asarray(velocity_covariance, float)
    if covariance.shape != (3, 3) or not np.isfinite(covariance).all():
        return 0.0
    sigma = math.sqrt(max(float(np.linalg.eigvalsh(covariance).max()), 0.0) * scale)
    share = (verr_max_m_s - sigma) / (verr_max_m_s - verr_min_m_s)
    return float(np.clip(100.0 * share, 0.0, 100.0))


@dataclass(frozen=True)
class SensorMessages:
    """One loop's messages as field dictionaries (pymavlink's ``*_send`` keyword arguments), or
    None where that message is not sent, and why not."""

    delta: dict | None
    distance: dict | None
    delta_skipped: str = ""
    distance_skipped: str = ""


def sensor_messages(decision, *, distance_range_m=OPERATING_RANGE_M,
                    verr_min_m_s: float = VERR_MIN_M_S, verr_max_m_s: float = VERR_MAX_M_S,
                    variance_scale: float = VARIANCE_SCALE,
                    distance_variance_scale: float = DISTANCE_VARIANCE_SCALE,
                    sensor_id: int = 0) -> SensorMessages:
    """The VISION_POSITION_DELTA and DISTANCE_SENSOR of one ``rovlib.live.piloting.Decision`` (the module
    docstring), without sending them."""
    m = _mavlink()
    delta, why_not = None, ""
    twist = np.asarray(decision.body_twist, float)
    dt, frame_t = float(decision.interval_s), float(decision.frame_t)
    if not decision.vision_valid:
        why_not = "velocity invalid"
    elif not (np.isfinite(twist).all() and twist.shape == (6,)):
        why_not = "no velocity"
    elif not (math.isfinite(dt) and dt > 0 and math.isfinite(frame_t) and frame_t >= 0):
        why_not = "no interval"
    else:
        angle = twist[3:] * dt
        position = rotation(angle).T @ (twist[:3] * dt)
        covariance = np.asarray(decision.body_covariance, float)[:3, :3]
        delta = dict(time_usec=int(round(frame_t * 1e6)),
                     time_delta_usec=max(1, int(round(dt * 1e6))),
                     angle_delta=[float(v) for v in angle],
                     position_delta=[float(v) for v in position],
                     confidence=confidence(covariance, verr_min_m_s, verr_max_m_s,
                                           variance_scale))
    distance, distance_not = None, ""
    near, far = distance_range_m
    reading, std = float(decision.bottom_range_m), float(decision.bottom_range_std_m)
    if not decision.distance_valid:
        distance_not = "distance invalid"
    elif not (math.isfinite(reading) and reading > 0):
        distance_not = "no range along body z"
    elif not (math.isfinite(frame_t) and frame_t >= 0):
        distance_not = "no frame time"
    else:
        if math.isfinite(std):
            variance_cm2 = distance_variance_scale * (std * 100.0) ** 2
            covariance = int(min(254, max(1, math.ceil(variance_cm2))))
            scaled = math.sqrt(distance_variance_scale) * std
            quality = int(round(float(np.clip(100 * (1 - scaled / WORST_DISTANCE_STD_M), 2,
                                               100))))
        else:
            covariance, quality = UNKNOWN_COVARIANCE, 0  # MAVLink: 0 = unknown signal quality
        distance = dict(time_boot_ms=int(round(frame_t * 1e3)) % 2 ** 32,
                        min_distance=int(round(near * 100)), max_distance=int(round(far * 100)),
                        current_distance=int(min(UINT16_MAX - 1, round(reading * 100))),
                        type=m.MAV_DISTANCE_SENSOR_UNKNOWN, id=int(sensor_id),
                        orientation=m.MAV_SENSOR_ROTATION_PITCH_270, covariance=covariance,
                        horizontal_fov=0.0, vertical_fov=0.0, quaternion=[0.0, 0.0, 0.0, 0.0],
                        signal_quality=quality)
    return SensorMessages(delta, distance, why_not, distance_not)


class MavlinkSensor(MavlinkVehicle):
    """The vehicle on MAVLink with rovlib as its velocity and distance sensor (the module
    docstring): ``MavlinkVehicle`` that never arms, sets no mode and sends no MANUAL_CONTROL,
    plus ``sense(t, decision)``, which ``rovlib.live.loop.fly`` calls every loop in place of
    ``demand``. ``distance_range_m`` is the range sent as DISTANCE_SENSOR's min and max
    (``operating_range``); ``verr_min_m_s``, ``verr_max_m_s`` the vehicle's EK3_VIS_VERR_MIN and
    EK3_VIS_VERR_MAX (``confidence``). The other options are ``MavlinkVehicle``'s; ``arm`` is
    refused."""

    def __init__(self, connection: str, *, distance_range_m=OPERATING_RANGE_M,
                 verr_min_m_s: float = VERR_MIN_M_S, verr_max_m_s: float = VERR_MAX_M_S,
                 **options):
        if options.pop("arm", False):
            raise RovlibError("a sensor-only connection never arms the vehicle (drop --arm)")
        near, far = (float(v) for v in distance_range_m)
        if not 0 < near < far:
            raise RovlibError(f"distance range must be 0 < near < far metres, got "
                              f"{distance_range_m!r}")
        if not 0 < require_positive("EK3_VIS_VERR_MIN", verr_min_m_s) < \
                require_positive("EK3_VIS_VERR_MAX", verr_max_m_s):
            raise RovlibError(f"EK3_VIS_VERR_MIN ({verr_min_m_s:g}) must be below "
                              f"EK3_VIS_VERR_MAX ({verr_max_m_s:g})")
        self.distance_range_m = (near, far)
        self.verr_m_s = (float(verr_min_m_s), float(verr_max_m_s))
        self.deltas_sent = 0  # VISION_POSITION_DELTA messages sent
        self.distances_sent = 0  # DISTANCE_SENSOR messages sent
        self.skipped: collections.Counter = collections.Counter()  # (message, why) not sent
        self.last: SensorMessages | None = None
        self._last_usec = -1
        super().__init__(connection, arm=False, **options)

    def start(self, timeout_s: float = 5.0) -> None:
        """Nothing: a sensor sets no mode and never arms."""

    def demand(self, surge: float, yaw: float, heave: float, safe: bool) -> None:
        """Nothing is sent: the pilot (or ArduSub's own modes) commands the vehicle."""
        return None

    def apply(self, commands, period_s: float) -> None:
        """Nothing is sent (``demand``)."""

    def stop(self) -> None:
        """Nothing to undo: nothing was commanded."""

    def sense(self, t: float, decision) -> SensorMessages:
        """This loop's VISION_POSITION_DELTA and DISTANCE_SENSOR (``sensor_messages``), each sent
        if it can be, aimed at nobody (sensor messages are broadcast, as the DVL driver's);
        returns what was sent. A frame time that does not advance sends no delta (the same
        interval twice would be fused twice)."""
        self._check()  # a lost link is said, as for a commanding connection
        messages = sensor_messages(decision, distance_range_m=self.distance_range_m,
                                   verr_min_m_s=self.verr_m_s[0],
                                   verr_max_m_s=self.verr_m_s[1])
        delta, distance = messages.delta, messages.distance
        if delta is not None and delta["time_usec"] <= self._last_usec:
            messages = SensorMessages(None, distance, "frame time did not advance",
                                      messages.distance_skipped)
            delta = None
        if delta is not None:
            self._last_usec = delta["time_usec"]
            self._send(lambda mav: mav.vision_position_delta_send(**delta))
            self.deltas_sent += 1
        else:
            self.skipped["VISION_POSITION_DELTA", messages.delta_skipped] += 1
        if distance is not None:
            self._send(lambda mav: mav.distance_sensor_send(**distance))
            self.distances_sent += 1
        else:
            self.skipped["DISTANCE_SENSOR", messages.distance_skipped] += 1
        self.last = messages
        return messages

    def report(self) -> dict:
        """``MavlinkVehicle.report`` with what the sensor sent and did not send."""
        report = super().report()
        not_sent = [f"{n} {kind} not sent: {why}"
                    for (kind, why), n in sorted(self.skipped.items())]
        report.update(vehicle=f"{self.connection} (sensor only)",
                      vehicle_deltas_sent=self.deltas_sent,
                      vehicle_distances_sent=self.distances_sent,
                      vehicle_events=[f"sensor only: {self.deltas_sent} VISION_POSITION_DELTA "
                                      f"and {self.distances_sent} DISTANCE_SENSOR sent"]
                      + not_sent + report["vehicle_events"])
        return report


__all__ = ["MavlinkSensor", "SensorMessages", "confidence", "operating_range", "rotation",
           "sensor_messages", "OPERATING_RANGE_M", "VARIANCE_SCALE", "DISTANCE_VARIANCE_SCALE"]
