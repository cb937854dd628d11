"""The field-trial world: the chlorophyll map shrunk by `scale` and placed at the vehicle's start.

As in the paper's Baltic trials, the vehicle runs at sea with GPS while its chlorophyll "sensor"
reads a map.  The coordinate chain, in degrees:
    real (GPS) position g  ->  virtual position v = g - offset,  offset = start - anchor
    virtual v on the scaled map  ->  map position p = origin + (v - origin) * scale
where the scaled map is the map shrunk by `scale` about `origin` (a map point p sits at
origin + (p - origin) / scale) and `anchor` is the scaled-map point the vehicle's start maps to.
`ScaledMapWorld` implements the World interface (world.py) in metres of a local frame around the
real start, so the simulation, the metrics and the log need no change.
"""

from __future__ import annotations

import numpy as np

from .chart import LandChart
from .errors import InputError
from .field import Field, FrontLine, PaperTruth, SegmentIndex
from .geo import LocalFrame, as_points, lonlat_jacobian
from .world import StaticWorld


class ScaledMapWorld(StaticWorld):
    """A field trial's world: the map's field scaled and placed at sea (trial.py's coordinate chain)."""

    field_trial = True

    @property
    def source_map(self) -> Field:
        return self.map

    def __init__(self, field: Field, scale: float, origin_lonlat, anchor_lonlat, start_lonlat) -> None:
        if scale <= 0:
            raise InputError(f"scale must be > 0; got {scale}")
        self.map = field
        self.scale = float(scale)
        self.origin = np.asarray(origin_lonlat, dtype=float)
        self.anchor = np.asarray(anchor_lonlat, dtype=float)
        self.start = np.asarray(start_lonlat, dtype=float)
        self.offset = self.start - self.anchor  # virtual = GPS - offset
        self.frame = LocalFrame(float(self.start[1]), float(self.start[0]))
        self.attrs = dict(field.attrs)
        self.land_mask = None
        self._fronts: dict[float, SegmentIndex | None] = {}
        self._chart: LandChart | None = None
        self._paper: PaperTruth | None = None

    # -- the coordinate chain ------------------------------------------------------------------
    def real_to_virtual(self, lon, lat):
        return np.asarray(lon, dtype=float) - self.offset[0], np.asarray(lat, dtype=float) - self.offset[1]

    def virtual_to_map(self, lon, lat):
        return (
            self.origin[0] + (np.asarray(lon, dtype=float) - self.origin[0]) * self.scale,
            self.origin[1] + (np.asarray(lat, dtype=float) - self.origin[1]) * self.scale,
        )

    def map_to_virtual(self, lon, lat):
        return (
            self.origin[0] + (np.asarray(lon, dtype=float) - self.origin[0]) / self.scale,
            self.origin[1] + (np.asarray(lat, dtype=float) - self.origin[1]) / self.scale,
        )

    def real_to_map(self, lon, lat):
        return self.virtual_to_map(*self.real_to_virtual(lon, lat))

    def _map_xy(self, pts: np.ndarray, lonlat=None) -> np.ndarray:
        lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1]) if lonlat is None else lonlat
        mlon, mlat = self.real_to_map(lon, lat)
        mx, my = self.map.frame.to_xy(mlon, mlat)
        return np.column_stack([mx, my])

    # -- the Field interface -------------------------------------------------------------------
    def value(self, xy):
        pts, single = as_points(xy)
        out = self.map.value(self._map_xy(pts))
        return out[0] if single else out

    def value_lonlat(self, lon, lat) -> np.ndarray:
        """The map's value at real (GPS) positions in lon/lat, through the chain with no frame in between (a
        replay reads the map at each recorded sample's own position)."""
        return self.map.value_lonlat(*self.real_to_map(lon, lat))

    def value_at(self, x: float, y: float) -> float:
        lon, lat = self.frame.to_lonlat_scalar(x, y)
        mlon = self.origin[0] + (lon - self.offset[0] - self.origin[0]) * self.scale
        mlat = self.origin[1] + (lat - self.offset[1] - self.origin[1]) * self.scale
        mx, my = self.map.frame.to_xy_scalar(mlon, mlat)
        return self.map.value_at(mx, my)

    def gradient(self, xy, lonlat=None):
        """d value / d (east, north) in metres at sea: the map's per-degree gradient times scale, chained."""
        pts, single = as_points(xy)
        dv_dlon, dv_dlat, inside = self.map.gradient_lonlat(self._map_xy(pts, lonlat))
        dv_dlon, dv_dlat = dv_dlon * self.scale, dv_dlat * self.scale  # per degree of real lon/lat
        dlon_dx, dlon_dy, dlat_dx, dlat_dy = lonlat_jacobian(self.frame, pts[:, 0], pts[:, 1])
        g = np.stack([dv_dlon * dlon_dx + dv_dlat * dlat_dx, dv_dlon * dlon_dy + dv_dlat * dlat_dy], axis=-1)
        g[~inside] = np.nan
        return g[0] if single else g

    def paper_gradient(self, xy, lonlat=None):
        """The true gradient's direction as the paper's figures take it (field.PaperTruth) at points at sea: the
        map nodes' central differences, chained to metres at sea where each node lies, normalised, and
        bilinearly blended in the map's lon/lat at the point's map position.  Compare directions only."""
        pts, single = as_points(xy)
        if self._paper is None:
            m = self.map
            nlon, nlat = np.meshgrid(m.lon, m.lat)
            vlon, vlat = self.map_to_virtual(nlon, nlat)
            x, y = self.frame.to_xy(vlon + self.offset[0], vlat + self.offset[1])
            # d(map lon, lat)/d(x, y) = scale x d(real lon, lat)/d(x, y)
            jac = tuple(self.scale * j for j in lonlat_jacobian(self.frame, x, y))
            self._paper = PaperTruth.of_grid(m.lon, m.lat, m.values, jac)
        lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1]) if lonlat is None else lonlat
        g = self._paper.at(*self.real_to_map(lon, lat))
        return g[0] if single else g

    def is_water(self, xy):
        pts, single = as_points(xy)
        out = self.map.is_water(self._map_xy(pts))
        return out[0] if single else out

    def at_sea(self, map_lines: list[FrontLine]) -> list[FrontLine]:
        """Lines of the map (a front) placed at sea: in this world's frame, lon/lat of the real position."""
        out = []
        for line in map_lines:
            vlon, vlat = self.map_to_virtual(line.lonlat[:, 0], line.lonlat[:, 1])
            lon, lat = vlon + self.offset[0], vlat + self.offset[1]
            x, y = self.frame.to_xy(lon, lat)
            out.append(FrontLine(xy=np.column_stack([x, y]), lonlat=np.column_stack([lon, lat])))
        return out

    def front(self, level: float) -> list[FrontLine]:
        """The scaled, placed front: polylines at sea, longest first."""
        return self.at_sea(self.map.front(level))

    def distance_to_front(self, xy, level: float):
        """Distance in metres at sea to the scaled, placed front."""
        pts, single = as_points(xy)
        key = float(level)
        if key not in self._fronts:
            lines = self.front(level)
            dx, dy = self.map.grid_spacing_m()
            self._fronts[key] = SegmentIndex.build(lines, max_seg_m=0.25 * min(dx, dy) / self.scale)
        index = self._fronts[key]
        d = index.distance(pts) if index is not None else np.full(len(pts), np.inf)
        return d[0] if single else d

    def distance_to_land(self, xy):
        """Metres at sea to the scaled map's land (the map's distance shrunk by the scale)."""
        pts, single = as_points(xy)
        lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1])
        chart = self.chart()
        out = np.array([chart.distance_to_land(a, b) for a, b in zip(lon.tolist(), lat.tolist())])
        return out[0] if single else out

    def chart(self) -> LandChart:
        """The scaled map's land as a chart at sea: real lon/lat go through the chain onto the map."""
        if self._chart is None:
            m = self.map
            rx, ry = self.metres_ratio()
            ox, oy = float(self.origin[0]), float(self.origin[1])
            offx, offy, k = float(self.offset[0]), float(self.offset[1]), self.scale

            def to_map(lon: float, lat: float) -> tuple[float, float]:
                return ox + (lon - offx - ox) * k, oy + (lat - offy - oy) * k

            self._chart = LandChart(
                m.lon, m.lat, m.land(), m.grid_spacing_m(), to_map=to_map, distance_scale=0.5 * (rx + ry)
            )
        return self._chart

    def metres_ratio(self) -> tuple[float, float]:
        """Metres at sea per metre of the map, east and north (for scaling a map kernel to the trial)."""
        m_real = self.frame.metres_per_degree()
        plon, plat = self.virtual_to_map(*self.anchor)  # where the trial sits on the map
        m_map = LocalFrame(float(plat), float(plon)).metres_per_degree()
        return m_real[0] / (m_map[0] * self.scale), m_real[1] / (m_map[1] * self.scale)
