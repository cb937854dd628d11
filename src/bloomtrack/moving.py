"""A world whose chlorophyll moves: the mission day's field advected by a current uniform over the
mission area, steady, tidal or read from a CMEMS physics file (data.currents).

value(x, y, t) = field(x - D_x(t), y - D_y(t)), D(t) the displacement of the water since t = 0 (the
integral of the current): the front translates while land stays where it is (a cell whose advected
value would come from land reads NaN, as under a cloud).  The gradient is the field's at the advected
point (exact), the distance to the front the field's front's distance from the advected point.  The
simulation loop sets the time each step (`set_time`); the truth columns of a block of rows use each
row's own time (`lagrangian`).  The tracker core never sees this: it gets the (static) chart; what it
may know of the drift is its own setting (estimator.field_drift_*).

A world whose chlorophyll changes between the daily images (`ImageSeriesWorld`): value(x, y, t) is
linear in time between the two images bracketing t (held before the first and after the last), its
gradient the same blend of the images' exact gradients; a drift can move it too (MovingWorld over it).

Worlds that change in time answer the truth of rows at their own times (world.World's `*_at_times`:
`gradient_at_times(xy, t)`, `distance_to_front_at_times(xy, t, level)`; a frozen world ignores t).
"""

from __future__ import annotations

import bisect
import math
import threading
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .errors import InputError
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

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(D_x, D_y, u, v) at one time in plain floats (the tracker core's per-step path)."""
        return self.u * t, self.v * t, self.u, self.v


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

    def at(self, t: float) -> tuple[float, float, float, float]:
        w, ph = 2.0 * math.pi / self.period_s, math.radians(self.phase_deg)
        along = self.amplitude_m_s / w * (math.sin(w * t + ph) - math.sin(ph))
        speed = self.amplitude_m_s * math.cos(w * t + ph)
        ex, ey = drift_vector(1.0, self.bearing_deg)
        return ex * along, ey * along, ex * speed, ey * speed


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

    def at(self, t: float) -> tuple[float, float, float, float]:
        dx, dy = self.displacement(t)
        u, v = self.velocity(t)
        return float(dx), float(dy), float(u), float(v)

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

    def at(self, t: float) -> tuple[float, float, float, float]:
        parts = [p.at(t) for p in self.parts]
        return tuple(sum(q[k] for q in parts) for k in range(4))


def drift_of(motion, more: tuple = ()):
    """The drift of a config section's field motion (config.FieldMotion: its steady drift and tide) plus
    `more` drifts (e.g. a current file's); None for none."""
    m = motion
    return steady_and_tidal_drift(
        m.field_drift_m_s, m.field_drift_bearing_deg, m.field_tide_m_s, m.field_tide_bearing_deg,
        m.field_tide_period_s, m.field_tide_phase_deg, more,
    )  # fmt: skip


def steady_and_tidal_drift(
    steady_m_s: float, steady_bearing_deg: float, tide_m_s: float, tide_bearing_deg: float, tide_period_s: float,
    tide_phase_deg: float, more: tuple = (),
):  # fmt: skip
    """The drift of a steady current plus a tide (either 0: absent) plus `more` drifts; None for no drift."""
    parts = []
    if steady_m_s > 0:
        parts.append(SteadyDrift(*drift_vector(steady_m_s, steady_bearing_deg)))
    if tide_m_s > 0:
        parts.append(TidalDrift(tide_m_s, tide_bearing_deg, tide_period_s, tide_phase_deg))
    parts += list(more)
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else SumDrift(tuple(parts))


class MovingWorld:
    """A World (world.py) whose field drifts: `drift` has displacement(t) -> (..., 2) m (SteadyDrift,
    TidalDrift, CurrentSeriesDrift, SumDrift), or is a steady (east, north) velocity in m/s; land is the base's."""

    changes_in_time = True
    drifts = True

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
        return MovingWorld(self.base.copy(), self.drift)

    def set_time(self, t: float) -> None:
        self.t = float(t)
        dx, dy = self.drift.displacement(self.t)
        self._d = (float(dx), float(dy))
        self.base.set_time(t)  # an image series under the drift moves too

    def gradient_at_times(self, xy, t, lonlat=None) -> np.ndarray:
        """The true gradient at points (N, 2), each at its own time (N,)."""
        return self.base.gradient_at_times(self.lagrangian(xy, t), t)

    def value_at_times(self, xy, t) -> np.ndarray:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.where(self.base.is_water(xy), self.base.value_at_times(self.lagrangian(xy, t), t), np.nan)

    def distance_to_front_at_times(self, xy, t, level: float) -> np.ndarray:
        return self.base.distance_to_front_at_times(self.lagrangian(xy, t), t, level)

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

    def paper_gradient(self, xy, lonlat=None) -> np.ndarray:
        pts, single = self._shift(xy)
        g = self.base.paper_gradient(pts)
        return g[0] if single else g

    def paper_gradient_at_times(self, xy, t, lonlat=None) -> np.ndarray:
        """The paper's truth (field.PaperTruth) at points (N, 2), each at its own time (N,)."""
        return self.base.paper_gradient_at_times(self.lagrangian(xy, t), t)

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


class ImageSeriesWorld:
    """A World (world.py) whose chlorophyll is linear in time between images: `fields` (Field, one grid
    and land) at times `t_s` (s of mission time, ascending), held before the first and after the last.

    value and gradient are exact at every time (Field.blended).  The front is that of the blend at
    times `front_step_s` apart (cached); the distance to it at a time between two of them is the linear
    interpolation of the two signed distances (negative on the low side), which is exact for a front
    moving at constant velocity and keeps a crossing at zero."""

    field_trial = False
    changes_in_time = True
    drifts = False

    def __init__(self, fields: list, t_s, front_step_s: float = 900.0, _shared: tuple | None = None) -> None:
        t_s = np.asarray(t_s, dtype=float)
        if len(fields) < 1 or len(fields) != t_s.size or np.any(np.diff(t_s) <= 0):
            raise InputError("ImageSeriesWorld needs one field per time, at strictly ascending times")
        if front_step_s <= 0:
            raise InputError(f"front_step_s must be > 0; got {front_step_s}")
        self.fields, self.t_s, self.front_step_s = list(fields), t_s, float(front_step_s)
        self.frame, self.attrs = fields[0].frame, fields[0].attrs
        # (k, w) -> the blended Field, and its lock: shared by the copies (a fleet's vehicles, in threads)
        self._fronts, self._lock = _shared if _shared is not None else ({}, threading.Lock())
        self._t_list = self.t_s.tolist()
        self.set_time(0.0)

    def __getattr__(self, name):  # the grid, the land mask, lon/lat ...: the first image's (one grid)
        if name == "fields":
            raise AttributeError(name)
        return getattr(self.fields[0], name)

    @property
    def base(self) -> ImageSeriesWorld:  # no drift: at rest, it is itself
        return self

    @property
    def source_map(self) -> ImageSeriesWorld:
        return self

    def at_sea(self, map_lines: list) -> list:
        return map_lines

    def lagrangian(self, xy, t) -> np.ndarray:
        return np.asarray(xy, dtype=float)

    def copy(self) -> ImageSeriesWorld:
        """Another view with its own time (one per vehicle of a fleet); the front cache is shared."""
        return ImageSeriesWorld(self.fields, self.t_s, self.front_step_s, _shared=(self._fronts, self._lock))

    def bracket(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(k, w) per time: the value is (1 - w) fields[k] + w fields[k + 1] (k + 1 capped at the last)."""
        t = np.asarray(t, dtype=float)
        if self.t_s.size == 1:
            return np.zeros(t.shape, int), np.zeros(t.shape)
        k = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, self.t_s.size - 2)
        w = np.clip((t - self.t_s[k]) / (self.t_s[k + 1] - self.t_s[k]), 0.0, 1.0)
        return k, w

    def set_time(self, t: float) -> None:
        self.t = float(t)
        ts, n = self._t_list, len(self.fields)
        if n == 1:
            k, w = 0, 0.0
        else:  # bracket() of one time in plain floats (once per simulated step)
            k = min(max(bisect.bisect_right(ts, self.t) - 1, 0), n - 2)
            w = min(max((self.t - ts[k]) / (ts[k + 1] - ts[k]), 0.0), 1.0)
        self._k, self._w = k, w
        self._a, self._b = self.fields[k], self.fields[min(k + 1, n - 1)]

    def _blend(self, fa: np.ndarray, fb: np.ndarray, w) -> np.ndarray:
        w = np.asarray(w, dtype=float)
        return (1.0 - w) * fa + w * fb

    def value_at(self, x: float, y: float) -> float:
        a = self._a.value_at(x, y)
        return a if self._w == 0.0 else (1.0 - self._w) * a + self._w * self._b.value_at(x, y)

    def value(self, xy) -> np.ndarray:
        return self._blend(self._a.value(xy), self._b.value(xy), self._w)

    def gradient(self, xy, lonlat=None) -> np.ndarray:
        return self._blend(self._a.gradient(xy, lonlat), self._b.gradient(xy, lonlat), self._w)

    def _pair(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k, w = self.bracket(t)
        return k, np.minimum(k + 1, len(self.fields) - 1), w

    def _at_times(self, xy, t, of: str, width: int) -> np.ndarray:
        """Field method `of` (value, gradient) blended at each point's own time."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        k, k1, w = self._pair(np.broadcast_to(t, (len(xy),)))
        out = np.empty((len(xy), width)) if width > 1 else np.empty(len(xy))
        for a, b in set(zip(k.tolist(), k1.tolist())):  # one or two image pairs per block of rows
            sel = (k == a) & (k1 == b)
            fa, fb = getattr(self.fields[a], of)(xy[sel]), getattr(self.fields[b], of)(xy[sel])
            out[sel] = self._blend(fa, fb, w[sel][:, None] if width > 1 else w[sel])
        return out

    def gradient_at_times(self, xy, t, lonlat=None) -> np.ndarray:
        return self._at_times(xy, t, "gradient", 2)

    def paper_gradient(self, xy, lonlat=None) -> np.ndarray:
        return self._blend(self._a.paper_gradient(xy, lonlat), self._b.paper_gradient(xy, lonlat), self._w)

    def paper_gradient_at_times(self, xy, t, lonlat=None) -> np.ndarray:
        return self._at_times(xy, t, "paper_gradient", 2)

    def value_at_times(self, xy, t) -> np.ndarray:
        return self._at_times(xy, t, "value", 1)

    def is_water(self, xy) -> np.ndarray:
        return self.fields[0].is_water(xy)

    def distance_to_land(self, xy) -> np.ndarray:
        return self.fields[0].distance_to_land(xy)

    def chart(self):
        return self.fields[0].chart()

    def field_at(self, t: float):
        """The Field of the blend at time t (cached by its image pair and weight)."""
        k, w = self.bracket(t)
        key = (int(k), round(float(w), 12))
        with self._lock:
            if key not in self._fronts:
                a = self.fields[key[0]]
                b = self.fields[min(key[0] + 1, len(self.fields) - 1)]
                if len(self._fronts) >= 8:  # a few steps' worth: missions go forwards in time
                    self._fronts.pop(next(iter(self._fronts)))
                if 0.0 < key[1] < 1.0 and a.interpolation == "bicubic":  # each image refined once, then blended
                    a.refined(a.FRONT_REFINE), b.refined(b.FRONT_REFINE)
                self._fronts[key] = a if key[1] == 0.0 else (b if key[1] == 1.0 else a.blended(b, key[1]))
            return self._fronts[key]

    def front(self, level: float):
        """The front at the current time (the blend at the nearest front step)."""
        return self.field_at(round(self.t / self.front_step_s) * self.front_step_s).front(level)

    def distance_to_front(self, xy, level: float) -> np.ndarray:
        pts, single = as_points(xy)
        d = self.distance_to_front_at_times(pts, np.full(len(pts), self.t), level)
        return d[0] if single else d

    def distance_to_front_at_times(self, xy, t, level: float) -> np.ndarray:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        t = np.broadcast_to(np.asarray(t, dtype=float), (len(xy),))
        j = np.floor(t / self.front_step_s)
        s = t / self.front_step_s - j
        out = np.zeros(len(xy))
        for jj in np.unique(j):
            sel = j == jj
            for step, weight in ((jj, 1.0 - s[sel]), (jj + 1, s[sel])):
                f = self.field_at(step * self.front_step_s)
                d = f.distance_to_front(xy[sel], level)
                v = f.value(xy[sel])
                signed = np.where(np.isfinite(v) & (v < level), -d, d)
                out[sel] += np.where(weight > 0, weight * signed, 0.0)
        return np.abs(out)
