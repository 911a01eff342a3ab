"""The simulated vehicle the closed loop (``rovlib.live.loop``) drives: Fossen dynamics
(``rovlib.sim.vehicle``), the tether (``rovlib.sim.disturbances``), compass, IMU, pressure sensor
and, for the IMU + mono method, the inertial unit (``rovlib.sim.sensors``), a bottom it can touch,
and the true state for the log. It has the loop's ``rovlib.control.vehicles.VehicleInterface`` shape;
``rovlib.live.loop.run`` builds it for a scenario.

The bottom stops the vehicle: a camera may come no closer to it than ``BOTTOM_CLEARANCE_M`` (the
frame's skids), and the downward velocity is lost (an inelastic touch), so a method that misjudges
the distance bumps the bottom — counted — rather than ending the run.
"""

from __future__ import annotations

import math

import numpy as np

from rovlib.core.errors import RovlibError
from rovlib.sim import recording
from rovlib.sim.disturbances import TetherDrag
from rovlib.sim.sensors import Compass, DepthSensor, Imu, InertialUnit
from rovlib.sim.vehicle import PARAMETER_SETS, Vehicle
from rovlib.control.vehicles import Readings

BOTTOM_CLEARANCE_M = 0.05  # the simulated frame's skids: cameras no closer to the bottom


class SimulatedVehicle:
    """The simulated vehicle (``VehicleInterface``): Fossen dynamics, tether, compass, IMU and
    pressure sensor, and the true state for the log. ``settings`` is the loop's
    (``rovlib.live.loop_settings.LoopSettings``: its vehicle, seed and method); ``sensor_faults`` maps a sensor
    name ("compass", "depth", "imu") to loop times (s) at which it reads NaN (fault injection)."""

    # the missions' headings as they are (``rovlib.live.loop.fly``): this world's north is theirs, and
    # its runs start at the scenario's first heading, not at a heading a pilot armed at
    headings = "absolute"

    def __init__(self, settings, camera, eta0, sensor_faults: dict | None = None):
        self.settings = settings
        self.camera = camera
        self.vehicle = Vehicle(PARAMETER_SETS[settings.vehicle], dt=recording.PHYSICS_DT_S,
                               eta0=eta0,
                               tether=TetherDrag(anchor_ned=(0.0, 0.0, 0.0), seed=settings.seed))
        self.layout = self.vehicle.layout
        self.compass = Compass(seed=settings.seed)
        self.imu = Imu(seed=settings.seed + 1)
        self.depth = DepthSensor(seed=settings.seed + 2)
        # the accelerometer and gyro only where a method (IMU + mono), the rovlib controller
        # preset (its heading estimate) or a pipeline given the gyro's rates (fast-gyro) uses
        # them: sampling every physics step costs time the others should not pay
        self.inertial = InertialUnit(seed=settings.seed + 3) \
            if settings.method in ("imu", "orbslam3-mono-imu") \
            or getattr(settings, "controller", "paper") == "rovlib" \
            or getattr(getattr(settings, "pipeline", None), "gyro_std", 0) > 0 else None
        self.faults = {k: {round(float(t), 6) for t in v} for k, v in (sensor_faults or {}).items()}
        unknown = set(self.faults) - {"compass", "depth", "imu"}
        if unknown:
            raise RovlibError(f"unknown sensor {sorted(unknown)[0]!r} in sensor faults; "
                              f"known: compass, depth, imu")
        self.nan_readings = 0
        self.bottom_contacts = 0  # loops in which the vehicle touched the bottom

    @property
    def t(self) -> float:
        return self.vehicle.t

    def pose(self) -> np.ndarray:
        return self.vehicle.eta

    def twist(self) -> np.ndarray:
        """The body twist ν = (u, v, w, p, q, r) now (for a camera's exposure and trigger skew)."""
        return self.vehicle.nu

    def readings(self) -> Readings:
        t, eta, nu = self.vehicle.t, self.vehicle.eta, self.vehicle.nu
        heading = self.compass.read(t, eta, nu).heading
        imu = self.imu.read(t, eta, nu)
        depth = self.depth.read(t, eta, nu).depth
        roll, pitch = imu.roll, imu.pitch
        key = round(t, 6)
        if key in self.faults.get("compass", ()):
            heading = math.nan
        if key in self.faults.get("depth", ()):
            depth = math.nan
        if key in self.faults.get("imu", ()):
            roll = pitch = math.nan
        self.nan_readings += sum(not math.isfinite(v) for v in (heading, depth, roll))
        samples = (imu,) + (tuple(self.inertial.drain()) if self.inertial is not None else ())
        return Readings(t, heading, roll, pitch, depth, samples)

    def inertial_samples(self) -> list:
        """The accelerometer and gyro samples since the last ``readings`` or call (for a method
        fed between two loops, ``rovlib.live.loop``), without reading the other sensors."""
        return self.inertial.drain() if self.inertial is not None else []

    def truth(self) -> tuple[float, float, float]:
        """(true heading in degrees, surge m/s, distance from the bottom along the axis m)."""
        eta, nu = self.vehicle.eta, self.vehicle.nu
        return (math.degrees(eta[5]), float(nu[0]), recording.axis_distance(self.camera, eta))

    def apply(self, commands: np.ndarray, period_s: float) -> None:
        touched = False
        for _ in range(max(1, round(period_s / recording.PHYSICS_DT_S))):
            before = self.vehicle.nu
            self.vehicle.step(commands, kind="commands")
            touched |= self._bottom_contact()
            if self.inertial is not None:  # ν̇ over the physics step, for the specific force
                v = self.vehicle
                self.inertial.read(v.t, v.eta, v.nu, (v.nu - before) / recording.PHYSICS_DT_S)
        self.bottom_contacts += touched

    def _bottom_contact(self) -> bool:
        """The bottom stops the vehicle: a camera may come no closer to it than
        ``BOTTOM_CLEARANCE_M`` (the frame's skids), and the downward velocity is lost (an
        inelastic touch). A method that misjudges the distance bumps the bottom — counted in the
        summary — rather than ending the run."""
        eta = self.vehicle.eta
        seabed = self.camera.seabed
        if seabed.is_flat:  # depth_at is the depth everywhere: the same gaps, without its calls
            depth = float(seabed.depth)
            gaps = [depth - p[2] for p in self.camera.optical_centres(eta)]
        else:
            gaps = [float(seabed.depth_at(p[0], p[1])) - p[2] for _, p in self.camera.poses(eta)]
        lift = BOTTOM_CLEARANCE_M - min(gaps)
        if lift <= 0:
            return False
        nu = self.vehicle.nu
        eta[2] -= lift
        nu[2] = min(nu[2], 0.0)  # body heave: no further motion into the bottom
        self.vehicle.reset(eta, nu, self.vehicle.n, t0=self.vehicle.t)
        return True

    def stop(self) -> None:
        self.vehicle.step(np.zeros(self.layout.count), kind="commands")


__all__ = ["BOTTOM_CLEARANCE_M", "SimulatedVehicle"]
