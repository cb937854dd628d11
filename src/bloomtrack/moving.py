"""A world whose chlorophyll moves: the mission day's field advected by a current uniform over the
mission area, steady, tidal or read from a CMEMS physics file (data.currents).

value(x, y, t) = field(x - D_x(t), y - D_y(t)), D(t) the displacement of the water since t = 0 (the
integral of the current): the front translates while land stays where it is (a cell whose advected
value would come from land reads NaN, as under a cloud).  The gradient is the field's at the advected
point (exact), the distance to the front the field's front's distance from the advected point.  The
simulation loop sets the time each step (`set_time`); the truth columns of a block of rows use each
row's own time (`lagrangian`).  The tracker core never sees this: it gets the (static) chart; what it
may know of the drift is its own setting (estimator.field_drift_*).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .geo import as_points


def drift_vector(speed_m_s: float, bearing_deg: float) -> tuple[float, float]:
    """(east, north) m/s of a compass bearing (towards)."""
    a = np.deg2rad(90.0 - bearing_deg)
    return float(speed_m_s * np.cos(a)), float(speed_m_s * np.sin(a))


@dataclass(frozen=True)
class SteadyDrift:
    """A steady current (east, north) m/s: D(t) = u t."""

    u: float
    v: float

    def displacement(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.stack([self.u * t, self.v * t], axis=-1)


@dataclass(frozen=True)
class TidalDrift:
    """A tidal current along one axis: speed(t) = amplitude cos(2 pi t / period + phase) towards the
    bearing (the other way on the ebb); D(t) = amplitude period / (2 pi) (sin(2 pi t / period + phase) - sin phase)."""

    amplitude_m_s: float
    bearing_deg: float
    period_s: float = 44_714.0  # the M2 tide
    phase_deg: float = 0.0

    def displacement(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        w, ph = 2.0 * np.pi / self.period_s, np.deg2rad(self.phase_deg)
        along = self.amplitude_m_s / w * (np.sin(w * t + ph) - np.sin(ph))
        ex, ey = drift_vector(1.0, self.bearing_deg)
        return np.stack([ex * along, ey * along], axis=-1)


@dataclass(frozen=True)
class CurrentSeriesDrift:
    """A current given at times t_s (s since the mission's day start, e.g. hourly model output), linear
    between them and held beyond them; D(t) is its exact integral from t = 0."""

    t_s: np.ndarray
    u: np.ndarray
    v: np.ndarray

    def displacement(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.stack([self._integral("u", t), self._integral("v", t)], axis=-1)

    def velocity(self, t) -> tuple[np.ndarray, np.ndarray]:
        return np.interp(t, self.t_s, self.u), np.interp(t, self.t_s, self.v)

    @cached_property
    def _knots(self) -> dict:
        """Per component: its integral at each of t_s (from t_s[0]) and at t = 0, computed once."""
        ts = np.asarray(self.t_s, dtype=float)
        out = {}
        for name in ("u", "v"):
            c = getattr(self, name)
            knots = np.concatenate([[0.0], np.cumsum(np.diff(ts) * (c[1:] + c[:-1]) / 2.0)])
            out[name] = (knots, self._primitive(c, knots, np.zeros(1))[0])
        return out

    def _integral(self, name: str, t: np.ndarray) -> np.ndarray:
        knots, at_zero = self._knots[name]
        return self._primitive(getattr(self, name), knots, t) - at_zero

    def _primitive(self, c: np.ndarray, knots: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The integral of the piecewise-linear, end-held c from t_s[0] to t (held c before t_s[0])."""
        ts = np.asarray(self.t_s, dtype=float)
        tt = np.atleast_1d(t)
        k = np.clip(np.searchsorted(ts, tt, side="right") - 1, 0, max(ts.size - 2, 0))
        out = np.empty(tt.shape)
        before, after = tt < ts[0], tt > ts[-1]
        out[before] = c[0] * (tt[before] - ts[0])
        out[after] = knots[-1] + c[-1] * (tt[after] - ts[-1])
        mid = ~(before | after)
        if ts.size > 1:
            km, tau = k[mid], tt[mid] - ts[k[mid]]
            slope = (c[km + 1] - c[km]) / (ts[km + 1] - ts[km])
            out[mid] = knots[km] + c[km] * tau + slope * tau**2 / 2.0
        else:
            out[mid] = 0.0
        return out.reshape(np.shape(t))


@dataclass(frozen=True)
class SumDrift:
    """Several currents at once: their displacements add."""

    parts: tuple

    def displacement(self, t) -> np.ndarray:
        return sum(p.displacement(t) for p in self.parts)


class MovingWorld:
    """A World (world.py) whose field drifts: `drift` has displacement(t) -> (..., 2) m (SteadyDrift,
    TidalDrift, CurrentSeriesDrift, SumDrift), or is a steady (east, north) velocity in m/s; land is the base's."""

    def __init__(self, base, drift) -> None:
        self.base = base
        self.drift = drift if hasattr(drift, "displacement") else SteadyDrift(*map(float, drift))
        self.t = 0.0
        self._d = (0.0, 0.0)  # the displacement at self.t
        self.frame, self.attrs = base.frame, base.attrs

    def __getattr__(self, name):  # the grid, the land mask, lon/lat ...: the base's
        return getattr(self.base, name)

    def copy(self) -> MovingWorld:
        """Another view of the same moving field with its own time (one per vehicle of a fleet)."""
        return MovingWorld(self.base, self.drift)

    def set_time(self, t: float) -> None:
        self.t = float(t)
        dx, dy = self.drift.displacement(self.t)
        self._d = (float(dx), float(dy))

    def lagrangian(self, xy, t) -> np.ndarray:
        """Points (N, 2) at times t (N,) in the field's own (drifting) frame."""
        return np.asarray(xy, dtype=float) - self.drift.displacement(np.asarray(t, dtype=float))

    def _shift(self, xy):
        pts, single = as_points(xy)
        return pts - self._d, single

    def value_at(self, x: float, y: float) -> float:
        if not self.base.is_water(np.array([x, y])):
            return float("nan")
        return self.base.value_at(x - self._d[0], y - self._d[1])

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

        dx, dy = self._d
        lines = []
        for line in self.base.front(level):
            xy = line.xy + [dx, dy]
            lon, lat = self.frame.to_lonlat(xy[:, 0], xy[:, 1])
            lines.append(replace(line, xy=xy, lonlat=np.column_stack([lon, lat])))
        return lines
