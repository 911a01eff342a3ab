"""The simulator's own reference autopilot: PD/PI control of heading, surge and distance on the
true state.

It lets ``rovlib simulate`` fly a scenario and record what the cameras see, with no vision in the
loop, so that recorded sequences are independent of the method under test. The paper's controllers
(fuzzy PD fed by stereo vision, ``rovlib.control.fuzzy``) are a separate thing and replace this in the
closed loop. The gains are chosen for the VideoRay Pro III parameter set (``rovlib.sim.vehicle``):
about 5.5 kg effective surge mass, 12 N of surge thrust, 2-3 N vertical, 0.45 N m of yaw moment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rovlib.control.missions import Setpoints


def wrap_pi(angle: float) -> float:
    """``angle`` wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class Gains:
    """Heading PD (N m/rad, N m s/rad), surge PI (N s/m, N/m), distance PID (N/m, N/(m s), N s/m).

    The distance integral carries any steady vertical force (net buoyancy of a vehicle not
    trimmed neutral, the tether's pull), which a PD alone would leave as a steady offset."""

    heading_p: float = 0.6
    heading_d: float = 0.35
    surge_p: float = 40.0
    surge_i: float = 8.0
    distance_p: float = 12.0
    distance_i: float = 3.0
    distance_d: float = 20.0


class Autopilot:
    """Demands (surge force X in N, yaw moment N in N m, heave force Z in N, +down) from setpoints
    and the true heading, yaw rate, surge speed, distance from the bottom and its rate."""

    # Anti-windup: each integral may carry about twice the steady force it exists for (the drag
    # at 0.2 m/s, 0.43 N; a net buoyancy of 0.2 N), no more, so steps do not overshoot.
    SURGE_INTEGRAL_LIMIT_M = 0.1
    DISTANCE_INTEGRAL_LIMIT_M_S = 0.15

    def __init__(self, gains: Gains = Gains()):
        self.gains = gains
        self.surge_integral = 0.0
        self.distance_integral = 0.0

    def demands(self, setpoints: Setpoints, heading: float, yaw_rate: float, surge: float,
                distance: float, distance_rate: float, dt: float) -> tuple[float, float, float]:
        g = self.gains
        heading_error = wrap_pi(setpoints.heading_rad - heading)
        yaw = g.heading_p * heading_error - g.heading_d * yaw_rate
        surge_error = setpoints.surge_m_s - surge
        self.surge_integral = _clip(self.surge_integral + surge_error * dt,
                                    self.SURGE_INTEGRAL_LIMIT_M)
        surge_force = g.surge_p * surge_error + g.surge_i * self.surge_integral
        # too far from the bottom (distance > setpoint) -> push down (+Z in body z, down)
        distance_error = distance - setpoints.distance_m
        self.distance_integral = _clip(self.distance_integral + distance_error * dt,
                                       self.DISTANCE_INTEGRAL_LIMIT_M_S)
        heave = (g.distance_p * distance_error + g.distance_i * self.distance_integral
                 + g.distance_d * distance_rate)
        return surge_force, yaw, heave


def _clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))
