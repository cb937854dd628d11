"""The kinematic vehicle: constant speed, heading rate-limited towards the commanded course.

With max_turn_rate_rad_s=None it is the reference code's point that moves speed * dt along the
commanded direction every step.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(a):
    """Angle(s) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


class KinematicVehicle:
    """State: position (x, y) in metres of the local frame, heading in rad (counter-clockwise from east)."""

    def __init__(self, xy, heading_rad: float, speed_m_s: float = 1.0,
                 max_turn_rate_rad_s: float | None = None) -> None:
        if speed_m_s < 0:
            raise ValueError(f"speed_m_s must be >= 0; got {speed_m_s}")
        self.xy = np.array(xy, dtype=float).reshape(2)
        self.heading = float(heading_rad)
        self.speed_m_s = float(speed_m_s)
        self.max_turn_rate_rad_s = max_turn_rate_rad_s

    @property
    def velocity(self) -> np.ndarray:
        return self.speed_m_s * np.array([np.cos(self.heading), np.sin(self.heading)])

    def step(self, dt_s: float, course_rad: float, current_m_s=(0.0, 0.0)) -> np.ndarray:
        """Turn towards course_rad (rate-limited), move for dt_s, drift with the current; returns xy."""
        error = float(wrap_angle(course_rad - self.heading))
        if self.max_turn_rate_rad_s is not None:
            limit = self.max_turn_rate_rad_s * dt_s
            error = min(max(error, -limit), limit)
        self.heading = float(wrap_angle(self.heading + error))
        self.xy = self.xy + dt_s * (self.velocity + np.asarray(current_m_s, dtype=float))
        return self.xy.copy()
