"""A world whose chlorophyll moves: the mission day's field advected by a steady drift velocity.

value(x, y, t) = field(x - u t, y - v t): the front translates at (u, v) m/s while land stays where it
is (a cell whose advected value would come from land reads NaN, as under a cloud).  The gradient is
the field's at the advected point (exact), the distance to the front the field's front's distance
from the advected point.  The simulation loop sets the time each step (`set_time`); the truth columns
of a block of rows use each row's own time (`lagrangian`).  The tracker core never sees this: it
gets the (static) chart; what it may know of the drift is its own setting (estimator.field_drift_*).
"""

from __future__ import annotations

import numpy as np

from .geo import as_points


def drift_vector(speed_m_s: float, bearing_deg: float) -> tuple[float, float]:
    """(east, north) m/s of a compass bearing (towards)."""
    a = np.deg2rad(90.0 - bearing_deg)
    return float(speed_m_s * np.cos(a)), float(speed_m_s * np.sin(a))


class MovingWorld:
    """A World (world.py) whose field drifts at `velocity_m_s` (east, north); land is the base's."""

    def __init__(self, base, velocity_m_s: tuple[float, float]) -> None:
        self.base = base
        self.u, self.v = map(float, velocity_m_s)
        self.t = 0.0
        self.frame, self.attrs = base.frame, base.attrs

    def __getattr__(self, name):  # the grid, the land mask, lon/lat ...: the base's
        return getattr(self.base, name)

    def set_time(self, t: float) -> None:
        self.t = float(t)

    def lagrangian(self, xy, t) -> np.ndarray:
        """Points (N, 2) at times t (N,) in the field's own (drifting) frame."""
        pts = np.asarray(xy, dtype=float)
        t = np.asarray(t, dtype=float)
        return np.column_stack([pts[:, 0] - self.u * t, pts[:, 1] - self.v * t])

    def _shift(self, xy):
        pts, single = as_points(xy)
        return pts - [self.u * self.t, self.v * self.t], single

    def value_at(self, x: float, y: float) -> float:
        if not self.base.is_water(np.array([x, y])):
            return float("nan")
        return self.base.value_at(x - self.u * self.t, y - self.v * self.t)

    def value(self, xy) -> np.ndarray:
        pts, single = self._shift(xy)
        out = np.where(self.base.is_water(np.asarray(xy, dtype=float).reshape(-1, 2)), self.base.value(pts), np.nan)
        return out[0] if single else out

    def gradient(self, xy, lonlat=None) -> np.ndarray:
        pts, single = self._shift(xy)
        g = self.base.gradient(pts)
        return g[0] if single else g

    def is_water(self, xy) -> np.ndarray:
        return self.base.is_water(xy)

    def distance_to_land(self, xy) -> np.ndarray:
        return self.base.distance_to_land(xy)

    def distance_to_front(self, xy, level: float) -> np.ndarray:
        pts, single = self._shift(xy)
        d = self.base.distance_to_front(pts, level)
        return d[0] if single else d

    def chart(self):
        return self.base.chart()

    def front(self, level: float):
        """The front at the current time (the base's, translated)."""
        from dataclasses import replace

        dx, dy = self.u * self.t, self.v * self.t
        lines = []
        for line in self.base.front(level):
            xy = line.xy + [dx, dy]
            lon, lat = self.frame.to_lonlat(xy[:, 0], xy[:, 1])
            lines.append(replace(line, xy=xy, lonlat=np.column_stack([lon, lat])))
        return lines
