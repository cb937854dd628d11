"""The kinematic vehicle: constant speed, heading rate-limited towards the commanded course.

With max_turn_rate_rad_s=None it is the reference code's point that moves speed * dt along the
commanded direction every step.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError

TWO_PI = 2.0 * math.pi


def wrap_angle(a):
    """Angle(s) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


def wrap_angle_scalar(a: float) -> float:
    """wrap_angle for one float, in plain Python (the per-step path); the same formula."""
    return math.pi - (math.pi - a) % TWO_PI


class KinematicVehicle:
    """State: position (x, y) in metres of the local frame, heading in rad (counter-clockwise from east)."""

    def __init__(
        self, xy, heading_rad: float, speed_m_s: float = 1.0, max_turn_rate_rad_s: float | None = None
    ) -> None:
        if speed_m_s < 0:
            raise InputError(f"speed_m_s must be >= 0; got {speed_m_s}")
        self.x, self.y = (float(v) for v in np.asarray(xy, dtype=float).reshape(2))
        self.heading = float(heading_rad)
        self.speed_m_s = float(speed_m_s)
        self.max_turn_rate_rad_s = max_turn_rate_rad_s

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @property
    def position(self) -> tuple[float, float]:
        return self.x, self.y

    @property
    def speed(self) -> float:
        return self.speed_m_s

    @property
    def velocity(self) -> np.ndarray:
        return self.speed_m_s * np.array([np.cos(self.heading), np.sin(self.heading)])

    def step(self, dt_s: float, course_rad: float, current_m_s=(0.0, 0.0), speed_m_s: float | None = None) -> None:
        """Turn towards course_rad (rate-limited), move for dt_s at speed_m_s (None: as before), drift with
        the current."""
        if speed_m_s is not None:
            self.speed_m_s = float(speed_m_s)
        error = wrap_angle_scalar(course_rad - self.heading)
        if self.max_turn_rate_rad_s is not None:
            limit = self.max_turn_rate_rad_s * dt_s
            error = min(max(error, -limit), limit)
        h = self.heading = wrap_angle_scalar(self.heading + error)
        self.x += dt_s * (self.speed_m_s * math.cos(h) + current_m_s[0])
        self.y += dt_s * (self.speed_m_s * math.sin(h) + current_m_s[1])
