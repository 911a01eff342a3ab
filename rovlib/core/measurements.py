"""What a vehicle's sensors deliver, one sample type per sensor: compass, IMU attitude, inertial
unit (accelerometer + gyro) and pressure depth.

The methods and the loop read these (``rovlib.control.vehicles.Readings.samples``, ``observe`` of the IMU +
mono method); the simulator's sensors (``rovlib.sim.sensors``) produce them from the true state,
and an adapter to a real vehicle would produce them from its own. Units are SI, angles in radians,
vectors in body axes (SNAME/Fossen: x forward, y starboard, z down; docs/design.md, § Frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CompassSample:
    time: float  # s, when the sample was taken
    heading: float  # rad, in [0, 2π)


@dataclass(frozen=True)
class ImuSample:
    time: float  # s
    roll: float  # rad
    pitch: float  # rad
    yaw_rate: float  # rad/s, body r


@dataclass(frozen=True, eq=False)
class InertialSample:
    time: float  # s
    specific_force: np.ndarray  # m/s², body axes (3,): accelerometer, f = v̇ + ω×v − Rᵀg_n
    angular_rate: np.ndarray  # rad/s, body axes (3,): gyro (p, q, r)
    roll: float  # rad, from the AHRS
    pitch: float  # rad, from the AHRS


@dataclass(frozen=True)
class DepthSample:
    time: float  # s
    depth: float  # m, positive down


__all__ = ["CompassSample", "DepthSample", "ImuSample", "InertialSample"]
