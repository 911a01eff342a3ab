"""The paper's Kalman filters for surge speed and distance from the bottom (§2.5, eqs. 21–25).

Both run on the constant-acceleration model x = (position, speed, acceleration),

    A = [[1, Δt, Δt²/2], [0, 1, Δt], [0, 0, 1]]                                  (eq. 21)

with filterpy's ``KalmanFilter``. Surge: the vision system measures the speed, H = [0 1 0]
(eq. 22), Q = 0.1 I (eq. 23), R = 25. Distance: it measures the distance, H = [1 0 0] (eq. 24),
Q = I (eq. 25), R = 125.

Units: the paper does not give them. R = 25 and R = 125 are plausible only as variances in
mm²/s² and mm² (standard deviations 5 mm/s and 11 mm; in m²/s² the filter would trust nothing),
and its IAE tables are of the same scale, so rovlib reads Q and R in millimetres and applies them
to states in metres scaled by 1e-6. ``predict`` runs every loop; ``update`` only when the frame
gave a valid measurement, so a frame without one lets the filter coast on its model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from rovlib.core import config
from rovlib.core.errors import RovlibError, require_positive

MM2 = 1e-6  # (mm)^2 in m^2
PAPER_DT_S = config.LOOP_PERIOD_S  # the loop period the paper's Q is given for


@dataclass(frozen=True)
class FilterSpec:
    """H (which state is measured), Q (process noise, scalar times I) and R, in mm units."""

    measured: int  # 0: position (distance), 1: speed (surge)
    q_mm: float
    r_mm: float


SURGE = FilterSpec(measured=1, q_mm=0.1, r_mm=25.0)  # eqs. (22)–(23), R = 25
DISTANCE = FilterSpec(measured=0, q_mm=1.0, r_mm=125.0)  # eqs. (24)–(25), R = 125


def transition(dt: float) -> np.ndarray:
    """The constant-acceleration state transition A(Δt) of eq. (21)."""
    return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])


class PaperFilter:
    """One of the paper's filters; ``step(measurement or None)`` returns the filtered value."""

    def __init__(self, spec: FilterSpec, dt: float):
        self.spec = spec
        self.dt = require_positive("filter dt", dt)
        kf = KalmanFilter(dim_x=3, dim_z=1)
        kf.H = np.zeros((1, 3))
        kf.H[0, spec.measured] = 1.0
        kf.R = np.array([[spec.r_mm * MM2]])
        self.kf = kf
        self.retime(self.dt)
        self.started = False

    def retime(self, dt: float) -> None:
        """Make the next ``step`` predict over ``dt`` seconds: a recording's real frame
        intervals (``rovlib.estimation.odometry.run`` with ``times``) are not all one period."""
        self.dt = require_positive("filter dt", dt)
        self.kf.F = transition(self.dt)
        # Q is the paper's per 0.2 s loop; another loop rate scales it with Δt (white noise of
        # the same intensity; exactly the paper's at 5 Hz)
        self.kf.Q = self.spec.q_mm * MM2 * np.eye(3) * (self.dt / PAPER_DT_S)

    @property
    def rate(self) -> float:
        """The filter's estimate of the measured quantity's rate of change (surge: the
        acceleration, m/s²; distance: its rate, m/s); 0 before the first measurement."""
        return float(self.kf.x[self.spec.measured + 1, 0]) if self.started else 0.0

    @property
    def value(self) -> float:
        """The filtered measured quantity (m or m/s); 0 before the first measurement."""
        return float(self.kf.x[self.spec.measured, 0]) if self.started else 0.0

    def step(self, measurement: float | None) -> float:
        """Predict one period, then correct with ``measurement`` if it is a finite number."""
        usable = measurement is not None and math.isfinite(float(measurement))
        if not self.started:
            if not usable:
                return 0.0
            self.kf.x = np.zeros((3, 1))
            self.kf.x[self.spec.measured, 0] = float(measurement)
            # start unsure of the unmeasured states, as sure of the measured one as R says
            self.kf.P = np.diag([1.0, 1.0, 1.0]) * 1e-2
            self.kf.P[self.spec.measured, self.spec.measured] = self.spec.r_mm * MM2
            self.started = True
            return self.value
        self.kf.predict()
        if usable:
            self.kf.update(np.array([[float(measurement)]]))
        if not np.all(np.isfinite(self.kf.x)):
            raise RovlibError("Kalman filter state became non-finite")  # a bug, not user input
        return self.value
