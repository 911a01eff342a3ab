"""An inertial unit's noise as its datasheet gives it: what a visual-inertial method is told.

A method that fuses an accelerometer and a gyro weighs their samples by the noise it is told the
unit has: the IMU analogue's scale filter (``rovlib.methods.inertial``, the column ``imu``) and
the real ORB-SLAM3 monocular-inertial (``rovlib.methods.orbslam3_mono``, ``orbslam3-mono-imu``) are both
given one ``ImuNoise``, ``rovlib.live.loop_settings.LoopSettings.imu_noise`` (``rovlib live --imu IMU.yaml``).
That is the unit's datasheet, or the user's own Allan-variance calibration of it, never the
simulator's sensor model (``rovlib.sim.sensors.InertialUnit``, the world): a method given the
world's exact noise is flattered, and a real vehicle has no world model to read it from. So in the
simulator the two may differ, as a real unit differs from its datasheet.

The quantities, per axis, in the continuous-time form of Kalibr's IMU noise model (J. Rehder et
al., "Extending kalibr: calibrating the extrinsics of multiple IMUs and of individual axes", ICRA
2016; github.com/ethz-asl/kalibr/wiki/IMU-Noise-Model-and-Intrinsics), the form ORB-SLAM3's
``IMU.Noise*``/``IMU.*Walk`` settings take:

* ``gyro_noise_density`` N_g, rad/s/√Hz (angle random walk: the Allan deviation at τ = 1 s);
* ``accel_noise_density`` N_a, m/s²/√Hz (velocity random walk);
* ``gyro_bias_walk`` K_g, rad/s²/√Hz (= rad/s/√s: the bias moves by K √Δt over Δt);
* ``accel_bias_walk`` K_a, m/s³/√Hz (= m/s²/√s);
* ``rate_hz``, the rate the samples reach the method (a sample's white noise is σ = N √rate;
  ORB-SLAM3 converts with it): over MAVLink the RAW_IMU stream's rate, not the chip's own.

The default, ``DATASHEET`` = ``ICM_20602``: TDK InvenSense's ICM-20602, the IMU of Blue Robotics'
Navigator flight controller, the BlueROV2's (ArduPilot lists it on the Navigator's SPI bus beside
the MMC5983 compass: ``libraries/AP_HAL_Linux/hwdef/navigator/hwdef.dat``). From its datasheet
(InvenSense DS-000176 rev. 1.0, 2016, "High performance specs", typical values) with the unit
conversions:

* gyroscope noise 4 mdps/√Hz: 0.004 °/s/√Hz × π/180 = 6.981e-5 rad/s/√Hz;
* accelerometer noise 100 µg/√Hz: 100e-6 × 9.80665 m/s² (standard gravity) = 9.807e-4 m/s²/√Hz;
* bias random walks: not in the datasheet (InvenSense gives none). Assumed: those of ORB-SLAM3's
  own EuRoC settings, Kalibr's identification of the EuRoC MAV's ADIS16448 (Burri et al., "The
  EuRoC micro aerial vehicle datasets", IJRR 35(10), 2016): 1.9393e-5 rad/s²/√Hz and 3.0e-3
  m/s³/√Hz. A consumer part drifts no less: calibrate your own unit and give its file;
* 100 Hz: the stream the simulator's unit delivers; a real vehicle's file says its own.

The file (YAML) is Kalibr's ``imu.yaml``, as Kalibr and ``allan_variance_ros`` write it::

    accelerometer_noise_density: 9.807e-4   # m/s²/√Hz
    accelerometer_random_walk: 3.0e-3       # m/s³/√Hz
    gyroscope_noise_density: 6.981e-5       # rad/s/√Hz
    gyroscope_random_walk: 1.9393e-5        # rad/s²/√Hz
    update_rate: 100.0                      # Hz
    rostopic: /imu0                         # (Kalibr's; ignored here)
    name: my BlueROV2's Navigator           # (optional)

``load`` reads it; a missing, unknown, negative or non-numeric key is one line naming the file and
the key.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from rovlib.core.errors import RovlibError, read_yaml, require_non_negative, require_positive

STANDARD_GRAVITY = 9.80665  # m/s²: what "µg" means in a datasheet

# Kalibr's imu.yaml keys -> ImuNoise fields
FILE_KEYS = {"gyroscope_noise_density": "gyro_noise_density",
             "accelerometer_noise_density": "accel_noise_density",
             "gyroscope_random_walk": "gyro_bias_walk",
             "accelerometer_random_walk": "accel_bias_walk",
             "update_rate": "rate_hz"}
IGNORED_KEYS = ("rostopic",)  # Kalibr's, meaningless here


@dataclass(frozen=True)
class ImuNoise:
    """An inertial unit's noise (module docstring for the units): white-noise densities (gyro
    rad/s/√Hz, accelerometer m/s²/√Hz), bias random walks (rad/s²/√Hz, m/s³/√Hz), the rate the
    samples arrive at (Hz) and a name saying where the numbers come from."""

    gyro_noise_density: float
    accel_noise_density: float
    gyro_bias_walk: float
    accel_bias_walk: float
    rate_hz: float
    name: str = ""

    def __post_init__(self) -> None:
        for field_name in ("gyro_noise_density", "accel_noise_density", "gyro_bias_walk",
                           "accel_bias_walk"):
            object.__setattr__(self, field_name,
                               require_non_negative(field_name, getattr(self, field_name)))
        object.__setattr__(self, "rate_hz", require_positive("IMU rate_hz", self.rate_hz))

    def describe(self) -> str:
        """One line: the name and the five numbers with their units."""
        return (f"{self.name or 'IMU'}: gyro {self.gyro_noise_density:.4g} rad/s/√Hz, accel "
                f"{self.accel_noise_density:.4g} m/s²/√Hz, bias walks "
                f"{self.gyro_bias_walk:.4g} rad/s²/√Hz and {self.accel_bias_walk:.4g} m/s³/√Hz, "
                f"{self.rate_hz:g} Hz")


ICM_20602 = ImuNoise(
    gyro_noise_density=math.radians(0.004),  # 4 mdps/√Hz (DS-000176)
    accel_noise_density=100e-6 * STANDARD_GRAVITY,  # 100 µg/√Hz (DS-000176)
    gyro_bias_walk=1.9393e-5,  # not in the datasheet: ORB-SLAM3's EuRoC (ADIS16448) value
    accel_bias_walk=3.0e-3,  # not in the datasheet: ORB-SLAM3's EuRoC (ADIS16448) value
    rate_hz=100.0,  # the stream's, not the chip's (module docstring)
    name="ICM-20602 datasheet (BlueROV2 Navigator)")
DATASHEET = ICM_20602  # what a method is given unless told otherwise


def load(path: str | os.PathLike) -> ImuNoise:
    """Kalibr's ``imu.yaml`` (module docstring) as an ``ImuNoise``; one line naming the file and
    the key on any fault."""
    path = Path(path)
    data = read_yaml(path, "IMU noise file")
    if not isinstance(data, dict):
        raise RovlibError(f"IMU noise file {path} is not a mapping of Kalibr's imu.yaml keys "
                          f"({', '.join(FILE_KEYS)})")
    unknown = sorted(str(k) for k in data if k not in FILE_KEYS and k not in IGNORED_KEYS
                     and k != "name")
    if unknown:
        raise RovlibError(f"IMU noise file {path}: unknown key {unknown[0]!r}; known: "
                          f"{', '.join(FILE_KEYS)}, name")
    values = {}
    for key, field_name in FILE_KEYS.items():
        if key not in data:
            raise RovlibError(f"IMU noise file {path}: missing {key!r}")
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RovlibError(f"IMU noise file {path}: {key} must be a number, got {value!r}")
        values[field_name] = value
    try:
        return ImuNoise(**values, name=str(data.get("name") or path.stem))
    except RovlibError as exc:
        raise RovlibError(f"IMU noise file {path}: {exc}") from None


__all__ = ["DATASHEET", "ICM_20602", "ImuNoise", "STANDARD_GRAVITY", "load"]
