"""A gridded chlorophyll field in a local metric frame: the simulated world and its truth.

The field is bilinear in (lon, lat) on the source grid.  ``value`` and ``gradient`` come from the
same interpolant (the gradient is its exact derivative, carried into metres by the chain rule), so
finite differences of ``value`` reproduce ``gradient`` inside every cell.  A point off the grid or
in a cell with a NaN corner (land, cloud) gives NaN, never an exception.

Time: a Field is one image.  A time-varying world is a sequence of Fields with the same methods
(``value``, ``gradient``, ...) and an ``at(t)`` selector, so callers written against Field keep working.
"""

from __future__ import annotations

from dataclasses import dataclass

import contourpy
import numpy as np
import xarray as xr
from numba import njit
from scipy.spatial import cKDTree

from .chart import LandChart
from .geo import JacobianGrid, LocalFrame, as_points

_EDGE_TOLERANCE_DEG = 1e-9


@dataclass(frozen=True)
class FrontLine:
    """One polyline of a level set, in the local frame (m) and in lon/lat (deg)."""

    xy: np.ndarray  # (M, 2) metres east, north
    lonlat: np.ndarray  # (M, 2) degrees

    @property
    def length_m(self) -> float:
        return float(np.sum(np.hypot(*np.diff(self.xy, axis=0).T)))


class Field:
    """Chlorophyll (mg m-3) on a regular lon/lat grid, evaluated at points of a LocalFrame."""

    def __init__(
        self, image: xr.DataArray, frame: LocalFrame | None = None, land_mask: np.ndarray | None = None
    ) -> None:
        if set(image.dims) != {"lat", "lon"}:
            raise ValueError(f"Field needs a (lat, lon) image; got dims {image.dims}")
        image = image.transpose("lat", "lon")
        self.lon = np.asarray(image["lon"].values, dtype=float)
        self.lat = np.asarray(image["lat"].values, dtype=float)
        if self.lon.size < 2 or self.lat.size < 2:
            raise ValueError("Field needs at least a 2 x 2 grid")
        if np.any(np.diff(self.lon) <= 0) or np.any(np.diff(self.lat) <= 0):
            raise ValueError("Field grid coordinates must be strictly ascending")
        self.values = np.asarray(image.values, dtype=float)  # (n_lat, n_lon)
        self.attrs = dict(image.attrs)
        self.time = image["time"].values if "time" in image.coords else None
        self.frame = frame or LocalFrame.centred_on(self.lon[0], self.lon[-1], self.lat[0], self.lat[-1])
        self.land_mask = None if land_mask is None else np.asarray(land_mask, dtype=bool)
        if self.land_mask is not None and self.land_mask.shape != self.values.shape:
            raise ValueError(f"land_mask shape {self.land_mask.shape} != grid shape {self.values.shape}")
        self._fronts: dict[float, tuple[list[FrontLine], object]] = {}
        self._chart: LandChart | None = None
        self._jacobian: JacobianGrid | None = None

    @classmethod
    def from_dataarray(
        cls, da: xr.DataArray, day=None, frame: LocalFrame | None = None, with_land_mask: bool = True
    ) -> Field:
        """A Field from a canonical (time, lat, lon) DataArray: one day, land = NaN on every day."""
        from .data.loader import day_slice

        if "time" in da.dims:
            image = day_slice(da, day) if day is not None else da.isel(time=-1)
            land = np.all(np.isnan(da.values), axis=0) if with_land_mask else None
        else:
            image, land = da, None
        return cls(image, frame=frame, land_mask=land)

    # ------------------------------------------------------------------ interpolation core
    def _locate(self, pts: np.ndarray, lonlat=None):
        lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1]) if lonlat is None else lonlat
        eps = _EDGE_TOLERANCE_DEG  # points on the border (after a projection round trip) count as inside
        inside = (
            (lon >= self.lon[0] - eps)
            & (lon <= self.lon[-1] + eps)
            & (lat >= self.lat[0] - eps)
            & (lat <= self.lat[-1] + eps)
        )
        i = np.minimum(np.maximum(np.searchsorted(self.lon, lon, side="right") - 1, 0), self.lon.size - 2)
        j = np.minimum(np.maximum(np.searchsorted(self.lat, lat, side="right") - 1, 0), self.lat.size - 2)
        dlon = self.lon[i + 1] - self.lon[i]
        dlat = self.lat[j + 1] - self.lat[j]
        tx = np.minimum(np.maximum((lon - self.lon[i]) / dlon, 0.0), 1.0)
        ty = np.minimum(np.maximum((lat - self.lat[j]) / dlat, 0.0), 1.0)
        return i, j, tx, ty, dlon, dlat, inside

    def _corners(self, i, j):
        v = self.values
        return v[j, i], v[j, i + 1], v[j + 1, i], v[j + 1, i + 1]

    def value_at(self, x: float, y: float) -> float:
        """value() of one point as a float (the mission's per-step path); the same interpolant, compiled."""
        lon, lat = self.frame.to_lonlat_scalar(x, y)
        return _bilinear_at(self.lon, self.lat, self.values, lon, lat, _EDGE_TOLERANCE_DEG)

    def value(self, xy) -> np.ndarray:
        """Chlorophyll (mg m-3) at points xy (metres); NaN off the grid or next to a NaN cell."""
        pts, single = as_points(xy)
        i, j, tx, ty, _, _, inside = self._locate(pts)
        v00, v10, v01, v11 = self._corners(i, j)
        out = (1 - tx) * (1 - ty) * v00 + tx * (1 - ty) * v10 + (1 - tx) * ty * v01 + tx * ty * v11
        out = np.where(inside, out, np.nan)
        return out[0] if single else out

    def gradient_lonlat(self, xy, lonlat=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(dv/dlon, dv/dlat) in mg m-3 per degree at points xy (their lon/lat if known), and the inside mask."""
        pts, _ = as_points(xy)
        i, j, tx, ty, dlon, dlat, inside = self._locate(pts, lonlat)
        v00, v10, v01, v11 = self._corners(i, j)
        dv_dlon = ((1 - ty) * (v10 - v00) + ty * (v11 - v01)) / dlon
        dv_dlat = ((1 - tx) * (v01 - v00) + tx * (v11 - v10)) / dlat
        return dv_dlon, dv_dlat, inside

    def jacobian(self, x, y):
        """d(lon, lat)/d(x, y) at points of the frame (geo.JacobianGrid over this grid)."""
        if self._jacobian is None:
            gx, gy = self.grid_xy()
            self._jacobian = JacobianGrid(
                self.frame, (float(np.min(gx)), float(np.max(gx))), (float(np.min(gy)), float(np.max(gy)))
            )
        return self._jacobian(x, y)

    def gradient(self, xy, lonlat=None) -> np.ndarray:
        """True gradient (mg m-3 per m, east and north) at points xy; NaN where value is NaN.
        lonlat: the points' (lon, lat) when the caller has them."""
        pts, single = as_points(xy)
        dv_dlon, dv_dlat, inside = self.gradient_lonlat(pts, lonlat)
        dlon_dx, dlon_dy, dlat_dx, dlat_dy = self.jacobian(pts[:, 0], pts[:, 1])
        g = np.stack([dv_dlon * dlon_dx + dv_dlat * dlat_dx, dv_dlon * dlon_dy + dv_dlat * dlat_dy], axis=-1)
        g[~inside] = np.nan
        return g[0] if single else g

    def is_valid(self, xy) -> np.ndarray:
        """True where the field has a value (on the grid, no land or cloud corner)."""
        return np.isfinite(self.value(xy))

    def is_water(self, xy) -> np.ndarray:
        """True where the point is on the grid and not land.

        With a land mask (cells NaN on every day of the source) clouds do not count as land;
        without one, any NaN counts as not water.
        """
        pts, single = as_points(xy)
        if self.land_mask is None:
            out = np.isfinite(self.value(pts))
        else:
            lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1])
            i = np.clip(np.rint(np.interp(lon, self.lon, np.arange(self.lon.size))).astype(int), 0, self.lon.size - 1)
            j = np.clip(np.rint(np.interp(lat, self.lat, np.arange(self.lat.size))).astype(int), 0, self.lat.size - 1)
            on_grid = (lon >= self.lon[0]) & (lon <= self.lon[-1]) & (lat >= self.lat[0]) & (lat <= self.lat[-1])
            out = on_grid & ~self.land_mask[j, i]
        return out[0] if single else out

    def land(self) -> np.ndarray:
        """The land cells: the land mask, or without one every NaN cell of the image."""
        return self.land_mask if self.land_mask is not None else ~np.isfinite(self.values)

    def chart(self) -> LandChart:
        """The land as the vehicle's chart: distance to land on this grid (no chlorophyll values)."""
        if self._chart is None:
            self._chart = LandChart(self.lon, self.lat, self.land(), self.grid_spacing_m())
        return self._chart

    def distance_to_land(self, xy) -> np.ndarray:
        """Metres to the nearest land cell (nearest-cell look-up; 0 on land); NaN off the grid."""
        pts, single = as_points(xy)
        lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1])
        chart = self.chart()
        out = np.array([chart.distance_to_land(a, b) for a, b in zip(lon.tolist(), lat.tolist())])
        return out[0] if single else out

    # ------------------------------------------------------------------ grid helpers
    def grid_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) in metres of every grid node, each of the grid's shape (n_lat, n_lon)."""
        lon2, lat2 = np.meshgrid(self.lon, self.lat)
        return self.frame.to_xy(lon2, lat2)

    def grid_spacing_m(self) -> tuple[float, float]:
        """Median grid spacing in metres along lon (east) and lat (north)."""
        mx, my = self.frame.metres_per_degree()
        return float(np.median(np.diff(self.lon)) * mx), float(np.median(np.diff(self.lat)) * my)

    # ------------------------------------------------------------------ the front
    def front(self, level: float) -> list[FrontLine]:
        """Polylines of the level set {value == level}, longest first."""
        return self._front_index(level)[0]

    def _front_index(self, level: float):
        key = float(level)
        if key not in self._fronts:
            gen = contourpy.contour_generator(
                self.lon, self.lat, np.ma.masked_invalid(self.values), line_type=contourpy.LineType.Separate
            )
            lines = []
            for seg in gen.lines(key):
                if len(seg) < 2:
                    continue
                x, y = self.frame.to_xy(seg[:, 0], seg[:, 1])
                lines.append(FrontLine(xy=np.column_stack([x, y]), lonlat=np.asarray(seg, dtype=float)))
            lines.sort(key=lambda line: -line.length_m)
            self._fronts[key] = (lines, SegmentIndex.build(lines, max_seg_m=0.25 * min(self.grid_spacing_m())))
        return self._fronts[key]

    def distance_to_front(self, xy, level: float) -> np.ndarray:
        """Distance (m) from points xy to the nearest point of the level set; inf if there is none."""
        pts, single = as_points(xy)
        index = self._front_index(level)[1]
        d = index.distance(pts) if index is not None else np.full(len(pts), np.inf)
        d = np.where(np.all(np.isfinite(pts), axis=1), d, np.nan)
        return d[0] if single else d


@njit(cache=True)
def _bilinear_at(lon_axis, lat_axis, values, lon, lat, eps):
    """Field.value's interpolant at one (lon, lat); NaN off the grid (beyond eps) or next to a NaN cell."""
    nx, ny = lon_axis.size, lat_axis.size
    if not (lon_axis[0] - eps <= lon <= lon_axis[nx - 1] + eps and lat_axis[0] - eps <= lat <= lat_axis[ny - 1] + eps):
        return np.nan
    i = min(max(np.searchsorted(lon_axis, lon, side="right") - 1, 0), nx - 2)
    j = min(max(np.searchsorted(lat_axis, lat, side="right") - 1, 0), ny - 2)
    tx = min(max((lon - lon_axis[i]) / (lon_axis[i + 1] - lon_axis[i]), 0.0), 1.0)
    ty = min(max((lat - lat_axis[j]) / (lat_axis[j + 1] - lat_axis[j]), 0.0), 1.0)
    return (
        (1 - tx) * (1 - ty) * values[j, i]
        + tx * (1 - ty) * values[j, i + 1]
        + (1 - tx) * ty * values[j + 1, i]
        + tx * ty * values[j + 1, i + 1]
    )


class SegmentIndex:
    """Exact point-to-polyline distance, accelerated by a KD-tree on densified vertices."""

    def __init__(self, verts: np.ndarray, seg_ok: np.ndarray) -> None:
        self.verts = verts
        self.seg_ok = seg_ok  # seg_ok[k]: verts[k] -> verts[k+1] is a segment
        self.tree = cKDTree(verts)

    @classmethod
    def build(cls, lines: list[FrontLine], max_seg_m: float) -> SegmentIndex | None:
        if not lines:
            return None
        chunks, ok = [], []
        for line in lines:
            p = line.xy
            seg_len = np.hypot(*np.diff(p, axis=0).T)
            n_sub = np.maximum(1, np.ceil(seg_len / max_seg_m).astype(int))
            t = np.concatenate([np.arange(n) / n for n in n_sub])
            k = np.repeat(np.arange(len(p) - 1), n_sub)
            dense = np.vstack([p[k] + t[:, None] * (p[k + 1] - p[k]), p[-1:]])
            chunks.append(dense)
            ok.append(np.r_[np.ones(len(dense) - 1, bool), False])
        return cls(np.vstack(chunks), np.concatenate(ok))

    def distance(self, pts: np.ndarray) -> np.ndarray:
        finite = np.all(np.isfinite(pts), axis=1)
        out = np.full(len(pts), np.nan)
        if not finite.any():
            return out
        q = pts[finite]
        k = min(8, len(self.verts))
        _, idx = self.tree.query(q, k=k)
        out[finite] = _nearest_segment_distance(q, np.atleast_2d(idx).reshape(len(q), k), self.verts, self.seg_ok)
        return out


@njit(cache=True)
def _nearest_segment_distance(q, idx, verts, seg_ok):
    """Distance from each point q[n] to the nearest segment touching one of its k nearest vertices idx[n]."""
    n_seg = len(verts) - 1
    out = np.empty(len(q))
    for n in range(len(q)):
        px, py = q[n, 0], q[n, 1]
        best = np.inf
        for v in idx[n]:
            for s in (v - 1, v):  # the segments before and after the vertex
                if s < 0 or s >= n_seg or not seg_ok[s]:
                    continue
                ax, ay = verts[s, 0], verts[s, 1]
                abx, aby = verts[s + 1, 0] - ax, verts[s + 1, 1] - ay
                apx, apy = px - ax, py - ay
                t = min(max((apx * abx + apy * aby) / max(abx * abx + aby * aby, 1e-300), 0.0), 1.0)
                dx, dy = apx - t * abx, apy - t * aby
                d = np.sqrt(dx * dx + dy * dy)
                if d < best:
                    best = d
        out[n] = best
    return out
