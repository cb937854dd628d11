"""The vehicle's chart: where the land is, from the data's land mask (prior knowledge, not the true field).

The tracker core asks it, at every step, how far the vehicle is from land and whether a planned
point is at sea.  It holds a distance-to-land grid (metres, 0 on land) on the data's lon/lat grid,
computed once by a Euclidean distance transform; a look-up is the nearest cell.  A field-trial
chart maps real positions onto the scaled map first (trial.py) and scales the distance back.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Callable

import numpy as np
from scipy.ndimage import distance_transform_edt

from .errors import InputError


class LandChart:
    """Distance to land (m) at lon/lat; NaN off the chart."""

    def __init__(
        self,
        lon: np.ndarray,
        lat: np.ndarray,
        land: np.ndarray,
        spacing_m: tuple[float, float],
        to_map: Callable[[float, float], tuple[float, float]] | None = None,
        distance_scale: float = 1.0,
    ) -> None:
        land = np.asarray(land, dtype=bool)
        if land.shape != (len(lat), len(lon)):
            raise InputError(f"land mask shape {land.shape} != (lat, lon) = ({len(lat)}, {len(lon)})")
        self.lon = [float(v) for v in lon]
        self.lat = [float(v) for v in lat]
        self.land = land
        dx, dy = spacing_m
        self.distance_m = (
            distance_transform_edt(~land, sampling=(dy, dx)) if land.any() else np.full(land.shape, math.inf)
        )
        self._rows = self.distance_m.tolist()  # Python floats: the per-step look-up stays in Python
        self.to_map = to_map
        self.distance_scale = float(distance_scale)
        # a nearly regular grid (every CMEMS product, float32 axes): the nearest cell by arithmetic and a
        # check of the neighbours, else by bisection
        self._regular = None
        if len(lon) > 2 and len(lat) > 2:
            dlon, dlat = np.diff(lon), np.diff(lat)
            if np.ptp(dlon) <= 0.1 * abs(dlon[0]) and np.ptp(dlat) <= 0.1 * abs(dlat[0]):
                self._regular = (self.lon[0], float(np.mean(dlon)), self.lat[0], float(np.mean(dlat)))

    @staticmethod
    def _nearest_regular(axis: list[float], v: float, v0: float, dv: float) -> int:
        k = min(max(int((v - v0) / dv + 0.5), 0), len(axis) - 1)
        while k > 0 and abs(axis[k - 1] - v) < abs(axis[k] - v):
            k -= 1
        while k < len(axis) - 1 and abs(axis[k + 1] - v) < abs(axis[k] - v):
            k += 1
        return k

    @staticmethod
    def _nearest(axis: list[float], v: float) -> int:
        k = bisect_left(axis, v)
        if k == 0:
            return 0
        if k == len(axis):
            return k - 1
        return k if axis[k] - v < v - axis[k - 1] else k - 1

    def _cell(self, lon: float, lat: float) -> tuple[int, int] | None:
        if self.to_map is not None:
            lon, lat = self.to_map(lon, lat)
        lo, la = self.lon, self.lat
        if not (lo[0] <= lon <= lo[-1] and la[0] <= lat <= la[-1]):
            return None
        if self._regular is not None:
            lon0, dlon, lat0, dlat = self._regular
            return self._nearest_regular(la, lat, lat0, dlat), self._nearest_regular(lo, lon, lon0, dlon)
        return self._nearest(la, lat), self._nearest(lo, lon)

    def distance_to_land(self, lon: float, lat: float) -> float:
        """Metres from (lon, lat) to the nearest land cell (0 on land, inf with no land); NaN off the chart."""
        cell = self._cell(lon, lat)
        if cell is None:
            return math.nan
        return self._rows[cell[0]][cell[1]] * self.distance_scale

    def along_segment(self, lon0: float, lat0: float, lon1: float, lat1: float) -> np.ndarray:
        """Points (n, 2) of lon/lat from (lon0, lat0) to (lon1, lat1), at most half a chart cell apart."""
        (m0, n0), (m1, n1) = (
            (self.to_map(lon0, lat0), self.to_map(lon1, lat1)) if self.to_map else ((lon0, lat0), (lon1, lat1))
        )
        cell_lon = (self.lon[-1] - self.lon[0]) / max(len(self.lon) - 1, 1)
        cell_lat = (self.lat[-1] - self.lat[0]) / max(len(self.lat) - 1, 1)
        cells = max(abs(m1 - m0) / cell_lon, abs(n1 - n0) / cell_lat)
        s = np.linspace(0.0, 1.0, max(int(math.ceil(2.0 * cells)), 1) + 1)
        return np.column_stack([lon0 + s * (lon1 - lon0), lat0 + s * (lat1 - lat0)])

    def land_at_lonlat(self, lon: float, lat: float) -> str:
        """'water', 'land' or 'off' (outside the chart) at (lon, lat)."""
        cell = self._cell(lon, lat)
        if cell is None:
            return "off"
        return "land" if self.land[cell] else "water"
