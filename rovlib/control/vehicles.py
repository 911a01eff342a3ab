"""The vehicle side of the closed loop (``rovlib.live.loop``): what a vehicle must offer the loop, what
its sensors say at one loop, and a vehicle that sends nothing.

``VehicleInterface`` is the shape the loop drives; the simulator's vehicle
(``rovlib.sim.simulated_vehicle.SimulatedVehicle``), ``DryRunVehicle`` (a recording or cameras off
the vehicle) and an adapter to a real vehicle (``rovlib.live.mavlink.MavlinkVehicle``: ArduSub) all
have it. Nothing here depends on the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from rovlib.control.allocation import LAYOUTS
from rovlib.core.errors import RovlibError


@dataclass(frozen=True)
class Readings:
    """What the vehicle's own sensors say at one loop: NaN for a reading that is missing."""

    t: float
    heading_rad: float = math.nan  # compass
    roll_rad: float = math.nan
    pitch_rad: float = math.nan
    depth_m: float = math.nan  # pressure sensor, positive down
    samples: tuple = ()  # sensor samples since the last loop (``rovlib.core.measurements`` types)


class VehicleInterface(Protocol):
    """The shape of a vehicle the loop can drive: the simulator's, or an adapter to a real one.

    ``layout`` is its ``rovlib.control.allocation.ThrusterLayout`` (for the mixing's capacities);
    ``readings()`` returns the latest compass/IMU/depth values without blocking;
    ``apply(commands, period_s)`` sends normalised thruster commands in [-1, 1] (a real adapter
    writes them to the thrusters and returns at once; the simulator integrates one period);
    ``stop()`` sets every thruster to zero. A real adapter may also offer ``truth()`` -> None.

    A vehicle whose autopilot mixes its own thrusters (``rovlib.live.mavlink``) offers
    ``demand(surge, yaw, heave, safe)``, which ``rovlib.live.loop.fly`` calls with the loop's
    normalised demands instead of ``apply``; and optionally ``start()`` (called just before the
    first loop: arming), ``status`` ('' or a line the run log's status column carries after
    ``"; vehicle: "``) and ``report()`` (a dict added to the run's summary). ``headings``, if it
    has one, says how ``rovlib.live.loop.fly`` takes the missions' heading setpoints: ``"arming"``
    (the default: relative to the heading at arming) or ``"absolute"`` (the simulator's).
    """

    layout: object

    def readings(self) -> Readings: ...

    def apply(self, commands: np.ndarray, period_s: float) -> None: ...

    def stop(self) -> None: ...


class DryRunVehicle:
    """A vehicle that sends nothing (``VehicleInterface``): for running the loop on a recording
    or on cameras off the vehicle. Its sensors read NaN, so heading control stays at zero
    output; the commands the loop would have sent are kept in ``sent``. ``vehicle`` names its
    thruster layout (``rovlib.control.allocation.LAYOUTS``)."""

    def __init__(self, vehicle: str = "videoray"):
        if vehicle not in LAYOUTS:
            raise RovlibError(f"unknown vehicle {vehicle!r}; known: {', '.join(LAYOUTS)}")
        self.layout = LAYOUTS[vehicle]
        self.sent: list[np.ndarray] = []
        self.stopped = False
        self._t = 0.0

    def readings(self) -> Readings:
        return Readings(self._t)

    def apply(self, commands: np.ndarray, period_s: float) -> None:
        self.sent.append(np.array(commands, float))
        self._t += period_s

    def stop(self) -> None:
        self.stopped = True


__all__ = ["DryRunVehicle", "Readings", "VehicleInterface"]
