"""What is fixed to the vehicle around the cameras: the left camera's mount and the laser scaler.

Both the methods (a real vehicle's) and the simulator's renderer need these, so they live here and
not in ``rovlib.sim`` (docs/design.md, § Frames). The body frame is SNAME/Fossen (x forward,
y starboard, z down), the camera frame OpenCV's (x right, y down, z along the optical axis).

* ``Mount``: the left camera's tilt about body y (positive pitches the optical axis forward) and
  its optical centre in the body frame (the lever arm r_bc). R_bc = ``rovlib.calibration.geometry.
  mount_rotation(tilt)``: at zero tilt camera x = body y, camera y = −body x, camera z = body z
  (looking straight down). The right camera follows from the stereo calibration.
* ``Lasers``: two laser pointers parallel to the left optical axis, ±separation/2 along the left
  camera's x axis from its optical centre — the two-dot scaler of inspection ROVs and the rig of the
  paper's "SLAM lasers" comparison (its eq. 1 scales by the separation). How the simulator renders
  the dots is in ``rovlib.sim.camera`` ("Laser scalers").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rovlib.core.errors import RovlibError, as_finite, finite_vector, require_positive
from rovlib.calibration.geometry import mount_rotation


@dataclass(frozen=True)
class Mount:
    """How the left camera sits on the vehicle: tilt about body y (forward-positive, rad) and the
    position of its optical centre in the body frame (metres, x forward, y starboard, z down)."""

    tilt_rad: float = 0.0
    left_position_m: tuple[float, float, float] = (0.0, -0.05, 0.0)

    def __post_init__(self) -> None:
        tilt = as_finite("mount tilt_rad", self.tilt_rad)
        if abs(tilt) >= math.pi / 2:
            raise RovlibError(f"mount tilt_rad must be within (-pi/2, pi/2), got {self.tilt_rad!r}")
        object.__setattr__(self, "tilt_rad", tilt)
        object.__setattr__(self, "left_position_m",
                           tuple(finite_vector("mount left_position_m", self.left_position_m, 3)))

    @property
    def rotation(self) -> np.ndarray:
        """R_bc: body <- left camera."""
        return mount_rotation(self.tilt_rad)

    @property
    def position(self) -> np.ndarray:
        return np.array(self.left_position_m, float)


@dataclass(frozen=True)
class Lasers:
    """Two parallel laser pointers on the left camera (module docstring).

    Assumed values: 10 cm apart (the common spacing of ROV laser scalers), spots of 4 mm 1/e^2
    radius (a few-mW green pointer after a metre of water), ``power`` the spot's peak radiance in
    units of full scale before attenuation (10: the core saturates to beyond 1 m in the pool and
    turbid presets; a few-mW pointer outshines lamps and daylight by far).
    """

    separation_m: float = 0.10
    spot_radius_m: float = 0.004
    power: float = 10.0

    def __post_init__(self) -> None:
        require_positive("lasers separation_m", self.separation_m)
        require_positive("lasers spot_radius_m", self.spot_radius_m)
        require_positive("lasers power", self.power)

    @property
    def origins(self) -> np.ndarray:
        """2 x 3: the beams' origins in the left camera frame, (-s/2, 0, 0) then (+s/2, 0, 0)."""
        half = 0.5 * self.separation_m
        return np.array([[-half, 0.0, 0.0], [half, 0.0, 0.0]])


__all__ = ["Lasers", "Mount"]
