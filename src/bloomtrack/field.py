"""A gridded chlorophyll field in a local metric frame: the simulated world and its truth.

The field is an interpolant of the source grid in (lon, lat) (interp.py): bicubic Hermite by default,
C1, whose exact derivative at a node is the grid's central difference; or bilinear, whose
derivative jumps at cell edges (`interpolation="bilinear"`, the world of earlier sessions).
``value`` and ``gradient`` come from the same interpolant (the gradient is its exact derivative,
carried into metres by the chain rule), and the sensor reads ``value_at``, the same surface.  A point
off the grid or in a cell with a NaN corner (land, cloud) gives NaN, never an exception.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import contourpy
import numpy as np
import xarray as xr
from numba import njit
from scipy.spatial import cKDTree

from . import interp
from .chart import LandChart
from .errors import InputError
from .geo import JacobianGrid, LocalFrame, as_points
from .world import StaticWorld

_EDGE_TOLERANCE_DEG = 1e-9


@dataclass(frozen=True)
class FrontLine:
    """One polyline of a level set, in the local frame (m) and in lon/lat (deg)."""

    xy: np.ndarray  # (M, 2) metres east, north
    lonlat: np.ndarray  # (M, 2) degrees

    @property
    def length_m(self) -> float:
        return float(np.sum(np.hypot(*np.diff(self.xy, axis=0).T)))


def node_central_differences(lon: np.ndarray, lat: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(d/dlon, d/dlat) per degree at every node of a regular grid (n_lat, n_lon): the grid's central
    differences (numpy.gradient's), one-sided next to a NaN node or the edge (interp.node_derivatives)."""
    d = interp.node_derivatives(values)
    return d[1] / np.gradient(lon)[None, :], d[2] / np.gradient(lat)[:, None]


class PaperTruth:
    """The true gradient direction as the paper's figures take it: the reference's
    `gp4aes.plotter.mission_plotter.Plotter.gradient_comparison` computes `np.gradient(chl)` at the grid's
    nodes, divides it by its norm there, and reads each component of that unit vector at the vehicle's
    position with `RegularGridInterpolator((lon, lat), ...)`, linear in degrees.  This does the same, with one
    change: the nodes' central differences are turned into metres east and north (the chain rule through the
    frame at each node) before they are normalised, where the reference normalises in grid-index units.  So
    at a node it is the direction of the grid's central difference, and inside a cell the bilinear blend of the
    four nodes' directions (not unit length; only its direction is compared).  NaN off the grid, and in a cell
    with a NaN corner (land, cloud) or a zero-gradient corner.

    node_lon, node_lat: the grid axes (deg) that points are looked up on; ux, uy: the unit direction at every
    node (n_lat, n_lon)."""

    def __init__(self, node_lon: np.ndarray, node_lat: np.ndarray, ux: np.ndarray, uy: np.ndarray) -> None:
        self.lon, self.lat = node_lon, node_lat
        self.ux, self.uy = np.ascontiguousarray(ux), np.ascontiguousarray(uy)

    @classmethod
    def of_grid(cls, lon, lat, values, jacobian_at_nodes) -> PaperTruth:
        """From a grid's values and d(lon, lat)/d(x, y) at its nodes (four arrays of the grid's shape, in
        degrees per metre of the frame the direction is wanted in)."""
        g_lon, g_lat = node_central_differences(lon, lat, values)
        dlon_dx, dlon_dy, dlat_dx, dlat_dy = jacobian_at_nodes
        gx = g_lon * dlon_dx + g_lat * dlat_dx
        gy = g_lon * dlon_dy + g_lat * dlat_dy
        with np.errstate(invalid="ignore", divide="ignore"):
            n = np.hypot(gx, gy)
            n = np.where(n > 0, n, np.nan)
            return cls(lon, lat, gx / n, gy / n)

    def at(self, lon, lat) -> np.ndarray:
        """(N, 2): the bilinear blend of the nodes' unit directions at points (lon, lat) of the grid."""
        lon = np.ascontiguousarray(lon, dtype=float)
        lat = np.ascontiguousarray(lat, dtype=float)
        out = np.empty((3, lon.size))
        res = np.empty((lon.size, 2))
        for k, comp in enumerate((self.ux, self.uy)):
            interp.many(self.lon, self.lat, comp, lon, lat, _EDGE_TOLERANCE_DEG, False, out)
            res[:, k] = out[0]
        return res


class Field(StaticWorld):
    """Chlorophyll (mg m-3) on a regular lon/lat grid, evaluated at points of a LocalFrame."""

    def __init__(
        self,
        image: xr.DataArray,
        frame: LocalFrame | None = None,
        land_mask: np.ndarray | None = None,
        interpolation: str = "bicubic",
    ) -> None:
        if set(image.dims) != {"lat", "lon"}:
            raise InputError(f"Field needs a (lat, lon) image; got dims {image.dims}")
        image = image.transpose("lat", "lon")
        self.lon = np.asarray(image["lon"].values, dtype=float)
        self.lat = np.asarray(image["lat"].values, dtype=float)
        if self.lon.size < 2 or self.lat.size < 2:
            raise InputError("Field needs at least a 2 x 2 grid")
        if np.any(np.diff(self.lon) <= 0) or np.any(np.diff(self.lat) <= 0):
            raise InputError("Field grid coordinates must be strictly ascending")
        self.values = np.asarray(image.values, dtype=float)  # (n_lat, n_lon)
        self.attrs = dict(image.attrs)
        self.time = image["time"].values if "time" in image.coords else None
        self.frame = frame or LocalFrame.centred_on(self.lon[0], self.lon[-1], self.lat[0], self.lat[-1])
        self.land_mask = None if land_mask is None else np.asarray(land_mask, dtype=bool)
        if self.land_mask is not None and self.land_mask.shape != self.values.shape:
            raise InputError(f"land_mask shape {self.land_mask.shape} != grid shape {self.values.shape}")
        if interpolation not in ("bicubic", "bilinear"):
            raise InputError(f"interpolation must be 'bicubic' or 'bilinear'; got {interpolation!r}")
        self.interpolation = interpolation
        self._bicubic = interpolation == "bicubic"
        self._grid = interp.node_derivatives(self.values) if self._bicubic else self.values
        self._fronts: dict[float, tuple[list[FrontLine], object]] = {}
        self._chart: LandChart | None = None
        self._jacobian: JacobianGrid | None = None
        self._refined: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._paper: PaperTruth | None = None

    @classmethod
    def from_dataarray(
        cls,
        da: xr.DataArray,
        day=None,
        frame: LocalFrame | None = None,
        with_land_mask: bool = True,
        interpolation: str = "bicubic",
    ) -> Field:
        """A Field from a canonical (time, lat, lon) DataArray: one day, land = NaN on every day."""
        from .data.loader import day_slice

        if "time" in da.dims:
            image = day_slice(da, day) if day is not None else da.isel(time=-1)
            land = np.all(np.isnan(da.values), axis=0) if with_land_mask else None
        else:
            image, land = da, None
        return cls(image, frame=frame, land_mask=land, interpolation=interpolation)

    # ------------------------------------------------------------------ interpolation core
    def _many(self, pts: np.ndarray, lonlat=None) -> np.ndarray:
        """(3, N): the interpolant's value, d/dlon and d/dlat (per degree) at points (their lon/lat if known)."""
        lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1]) if lonlat is None else lonlat
        out = np.empty((3, len(pts)))
        interp.many(
            self.lon,
            self.lat,
            self._grid,
            np.ascontiguousarray(lon, dtype=float),
            np.ascontiguousarray(lat, dtype=float),
            _EDGE_TOLERANCE_DEG,
            self._bicubic,
            out,
        )
        return out

    def value_at(self, x: float, y: float) -> float:
        """value() of one point as a float (the mission's per-step path); the same interpolant, compiled."""
        lon, lat = self.frame.to_lonlat_scalar(x, y)
        if self._bicubic:
            return interp.bicubic_at(self.lon, self.lat, self._grid, lon, lat, _EDGE_TOLERANCE_DEG)[0]
        return interp.bilinear_at(self.lon, self.lat, self._grid, lon, lat, _EDGE_TOLERANCE_DEG)[0]

    def value_lonlat(self, lon, lat) -> np.ndarray:
        """Chlorophyll (mg m-3) at points given in lon/lat (deg): the same interpolant, no frame in between."""
        lon = np.atleast_1d(np.asarray(lon, dtype=float))
        return self._many(np.empty((lon.size, 2)), (lon, np.atleast_1d(np.asarray(lat, dtype=float))))[0]

    def value(self, xy) -> np.ndarray:
        """Chlorophyll (mg m-3) at points xy (metres); NaN off the grid or next to a NaN cell."""
        pts, single = as_points(xy)
        out = self._many(pts)[0]
        return out[0] if single else out

    def gradient_lonlat(self, xy, lonlat=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(dv/dlon, dv/dlat) in mg m-3 per degree at points xy (their lon/lat if known), and where they are finite."""
        pts, _ = as_points(xy)
        out = self._many(pts, lonlat)
        return out[1], out[2], np.isfinite(out[0])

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

    def paper_truth(self) -> PaperTruth:
        """The paper's truth of this grid, in this field's frame (kept)."""
        if self._paper is None:
            gx, gy = self.grid_xy()
            self._paper = PaperTruth.of_grid(self.lon, self.lat, self.values, self.jacobian(gx, gy))
        return self._paper

    def paper_gradient(self, xy, lonlat=None) -> np.ndarray:
        """The true gradient's direction as the paper's figures take it (PaperTruth) at points xy; NaN off the
        grid or in a cell with a NaN corner.  Its norm is not the gradient's: compare directions only."""
        pts, single = as_points(xy)
        lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1]) if lonlat is None else lonlat
        g = self.paper_truth().at(lon, lat)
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

    FRONT_REFINE = 4  # the bicubic surface sampled 4 x finer than the grid for its level set

    def refined(self, factor: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lon, lat, values) of the interpolant on a grid `factor` times finer (NaN where it is NaN); kept."""
        if factor not in self._refined:
            self._refined[factor] = self._refine(factor)
        return self._refined[factor]

    def _refine(self, factor: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lon = np.interp(np.arange((self.lon.size - 1) * factor + 1) / factor, np.arange(self.lon.size), self.lon)
        lat = np.interp(np.arange((self.lat.size - 1) * factor + 1) / factor, np.arange(self.lat.size), self.lat)
        lon2, lat2 = np.meshgrid(lon, lat)
        out = np.empty((3, lon2.size))
        interp.many(self.lon, self.lat, self._grid, lon2.ravel(), lat2.ravel(), _EDGE_TOLERANCE_DEG, self._bicubic, out)
        return lon, lat, out[0].reshape(lon2.shape)

    def blended(self, other: Field, w: float) -> Field:
        """The field (1 - w) self + w other on the same grid and land: its interpolant (value, gradient,
        refined grid) is exactly that blend of theirs (both are linear in the node values); NaN where
        either is NaN.  A time between two images (moving.ImageSeriesWorld)."""
        if self.values.shape != other.values.shape or not (
            np.array_equal(self.lon, other.lon) and np.array_equal(self.lat, other.lat)
        ):
            raise InputError("blended: the two fields must share one grid")
        out = copy.copy(self)
        out.values = (1.0 - w) * self.values + w * other.values
        out._grid = (1.0 - w) * self._grid + w * other._grid
        out._fronts = {}
        out._refined = {}
        out._paper = None
        for k in self._refined.keys() & other._refined.keys():
            lon, lat, a = self._refined[k]
            out._refined[k] = (lon, lat, (1.0 - w) * a + w * other._refined[k][2])
        return out

    def _front_index(self, level: float):
        key = float(level)
        if key not in self._fronts:
            # the level set of the interpolant: marching squares on the grid is exact for the bilinear
            # one; the bicubic one is sampled FRONT_REFINE x finer first (75 m on the 300 m OLCI grid)
            lon, lat, values = (
                (self.lon, self.lat, self.values) if not self._bicubic else self.refined(self.FRONT_REFINE)
            )
            gen = contourpy.contour_generator(
                lon, lat, np.ma.masked_invalid(values), line_type=contourpy.LineType.Separate
            )
            segs = [seg for seg in gen.lines(key) if len(seg) >= 2]
            lines = []
            if segs:  # every line's vertices at once (the Newton steps are per point)
                ends = np.cumsum([len(seg) for seg in segs])[:-1]
                ll = np.concatenate(segs)
                x, y = self.frame.to_xy(ll[:, 0], ll[:, 1])
                xy = np.column_stack([x, y])
                if self._bicubic:
                    xy = self._onto_level(xy, key)
                lon, lat = self.frame.to_lonlat(xy[:, 0], xy[:, 1])
                for p, q in zip(np.split(xy, ends), np.split(np.column_stack([lon, lat]), ends), strict=True):
                    lines.append(FrontLine(xy=p, lonlat=q))
            lines.sort(key=lambda line: -line.length_m)
            self._fronts[key] = (lines, SegmentIndex.build(lines, max_seg_m=0.25 * min(self.grid_spacing_m())))
        return self._fronts[key]

    def _onto_level(self, xy: np.ndarray, level: float, iterations: int = 8) -> np.ndarray:
        """Points moved onto the level set by Newton steps along the gradient (the refined contour's
        vertices are within about 1e-4 mg m-3 of it; a few steps bring them to round-off)."""
        xy = xy.copy()
        active = np.arange(len(xy))  # points not yet on the level to round-off (most are after 3 steps)
        for _ in range(iterations):
            p = xy[active]
            v = self.value(p)
            g = self.gradient(p)
            g2 = np.sum(g * g, axis=1)
            ok = np.isfinite(v) & np.isfinite(g2) & (g2 > 0) & (np.abs(v - level) > 1e-12 * max(1.0, abs(level)))
            active = active[ok]
            if active.size == 0:
                break
            xy[active] -= ((v[ok] - level) / g2[ok])[:, None] * g[ok]
        return xy

    def distance_to_front(self, xy, level: float) -> np.ndarray:
        """Distance (m) from points xy to the nearest point of the level set; inf if there is none."""
        pts, single = as_points(xy)
        index = self._front_index(level)[1]
        d = index.distance(pts) if index is not None else np.full(len(pts), np.inf)
        d = np.where(np.all(np.isfinite(pts), axis=1), d, np.nan)
        return d[0] if single else d


def densified(p: np.ndarray, max_seg_m: float) -> np.ndarray:
    """The polyline p (N, 2) with each segment cut into equal pieces of at most max_seg_m (its vertices kept)."""
    seg_len = np.hypot(*np.diff(p, axis=0).T)
    n_sub = np.maximum(1, np.ceil(seg_len / max_seg_m).astype(int))
    per = np.repeat(n_sub, n_sub)  # t = 0, 1/n, ..., (n - 1)/n along each segment of n sub-segments
    t = (np.arange(per.size) - np.repeat(np.cumsum(n_sub) - n_sub, n_sub)) / per
    k = np.repeat(np.arange(len(p) - 1), n_sub)
    return np.vstack([p[k] + t[:, None] * (p[k + 1] - p[k]), p[-1:]])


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
        chunks = [densified(line.xy, max_seg_m) for line in lines]
        ok = [np.r_[np.ones(len(dense) - 1, bool), False] for dense in chunks]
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
