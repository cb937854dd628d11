"""Local metric frame: metres east (x) and north (y) of an origin, through pyproj.

Everything inside bloomtrack (GP, controller, vehicle) works in this frame; lon/lat appear only
when data is read, logs are written and maps are drawn.  The projection is a transverse Mercator
centred on the origin: conformal, so gradient directions keep their angles, and with a scale error
below 1e-4 within 60 km of the origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyproj

from .errors import InputError


@dataclass(frozen=True)
class LocalFrame:
    """East-north metric frame centred on (lat0, lon0), in degrees on WGS84."""

    lat0: float
    lon0: float
    _fwd: pyproj.Transformer = field(init=False, repr=False, compare=False)
    _inv: pyproj.Transformer = field(init=False, repr=False, compare=False)
    # the last to_lonlat_scalar call (x, y, lon, lat): a mission step asks twice for the same point
    _last: tuple = field(init=False, repr=False, compare=False, default=(None, None, 0.0, 0.0))

    def __post_init__(self) -> None:
        object.__setattr__(self, "lat0", float(self.lat0))
        object.__setattr__(self, "lon0", float(self.lon0))
        if not (-90.0 < self.lat0 < 90.0) or not (-180.0 <= self.lon0 <= 360.0):
            raise InputError(f"LocalFrame origin out of range: lat0={self.lat0}, lon0={self.lon0}")
        crs = pyproj.CRS.from_proj4(
            f"+proj=tmerc +lat_0={self.lat0!r} +lon_0={self.lon0!r} +k=1 +x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs"
        )
        object.__setattr__(self, "_fwd", pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True))
        object.__setattr__(self, "_inv", pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True))

    @classmethod
    def centred_on(cls, lon_min: float, lon_max: float, lat_min: float, lat_max: float) -> LocalFrame:
        """The default frame: origin at the centre of a lon/lat bounding box."""
        return cls(lat0=0.5 * (lat_min + lat_max), lon0=0.5 * (lon_min + lon_max))

    def to_xy(self, lon, lat) -> tuple[np.ndarray, np.ndarray]:
        """lon/lat in degrees -> (x east, y north) in metres; any array shape."""
        x, y = self._fwd.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_lonlat(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(x east, y north) in metres -> lon/lat in degrees; any array shape."""
        lon, lat = self._inv.transform(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)

    def to_lonlat_scalar(self, x: float, y: float) -> tuple[float, float]:
        """One point, as Python floats: five times faster than the array path (the mission's hot path).

        The last point is remembered (one immutable tuple, so threads never see half of it): the
        mission loop's stop check after a move and the next step's sensor ask for the same point.
        """
        last = self._last
        if last[0] == x and last[1] == y:
            return last[2], last[3]
        lon, lat = self._inv.transform(float(x), float(y))
        object.__setattr__(self, "_last", (x, y, lon, lat))
        return lon, lat

    def to_xy_scalar(self, lon: float, lat: float) -> tuple[float, float]:
        """One lon/lat point to (x, y) as Python floats (no array round trip)."""
        return self._fwd.transform(float(lon), float(lat))

    def metres_per_degree(self) -> tuple[float, float]:
        """Metres per degree of longitude and of latitude at the origin (for reporting scales)."""
        geod = pyproj.Geod(ellps="WGS84")
        d = 1e-3
        _, _, dx = geod.inv(self.lon0 - d / 2, self.lat0, self.lon0 + d / 2, self.lat0)
        _, _, dy = geod.inv(self.lon0, self.lat0 - d / 2, self.lon0, self.lat0 + d / 2)
        return dx / d, dy / d


def metres_per_degree_at(lon, lat) -> tuple[np.ndarray, np.ndarray]:
    """Metres per degree of longitude and of latitude at points (lon, lat) on WGS84 (pyproj.Geod)."""
    lon = np.atleast_1d(np.asarray(lon, dtype=float))
    lat = np.atleast_1d(np.asarray(lat, dtype=float))
    geod = pyproj.Geod(ellps="WGS84")
    d = 1e-3
    _, _, dx = geod.inv(lon - d / 2, lat, lon + d / 2, lat)
    _, _, dy = geod.inv(lon, lat - d / 2, lon, lat + d / 2)
    return np.asarray(dx) / d, np.asarray(dy) / d


def as_points(xy) -> tuple[np.ndarray, bool]:
    """Points as an (N, 2) float array, and whether a single (2,) point was given."""
    pts = np.asarray(xy, dtype=float)
    single = pts.ndim == 1
    pts = np.atleast_2d(pts)
    if pts.shape[-1] != 2:
        raise InputError(f"points must have shape (2,) or (N, 2); got {np.shape(xy)}")
    return pts, single


def lonlat_jacobian(frame: LocalFrame, x: np.ndarray, y: np.ndarray, step_m: float = 1.0):
    """d(lon, lat)/d(x, y) in degrees per metre at points (x, y), by central differences.

    Returns four arrays (dlon_dx, dlon_dy, dlat_dx, dlat_dy) of the points' shape.  Used to turn a
    gradient on a lon/lat grid into a gradient in the metric frame (chain rule).
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    h = step_m
    xs = np.concatenate([x + h, x - h, x, x])
    ys = np.concatenate([y, y, y + h, y - h])
    lon, lat = frame.to_lonlat(xs, ys)
    n = x.size
    lon = lon.reshape(4, n)
    lat = lat.reshape(4, n)
    shape = x.shape
    dlon_dx = ((lon[0] - lon[1]) / (2 * h)).reshape(shape)
    dlat_dx = ((lat[0] - lat[1]) / (2 * h)).reshape(shape)
    dlon_dy = ((lon[2] - lon[3]) / (2 * h)).reshape(shape)
    dlat_dy = ((lat[2] - lat[3]) / (2 * h)).reshape(shape)
    return dlon_dx, dlon_dy, dlat_dx, dlat_dy


class JacobianGrid:
    """lonlat_jacobian on a regular grid of the frame, bilinearly interpolated (a field's many truth look-ups).

    The frame's Jacobian is smooth at the scale of the Earth: with nodes every `spacing_m` (500 m) the
    interpolation error is about (spacing / R)^2 / 8 ~ 1e-9 relative, the size of the central
    differences' own round-off; at four pyproj transforms a point fewer, it is five times faster.
    Points outside the grid get the central differences directly.
    """

    def __init__(
        self, frame: LocalFrame, x_range: tuple[float, float], y_range: tuple[float, float], spacing_m: float = 500.0
    ) -> None:
        self.frame = frame
        self.h = float(spacing_m)
        self.x0, self.y0 = float(x_range[0]) - self.h, float(y_range[0]) - self.h
        nx = int(np.ceil((x_range[1] - self.x0) / self.h)) + 2
        ny = int(np.ceil((y_range[1] - self.y0) / self.h)) + 2
        gx, gy = np.meshgrid(self.x0 + self.h * np.arange(nx), self.y0 + self.h * np.arange(ny))
        self.nodes = np.stack(lonlat_jacobian(frame, gx, gy))  # (4, ny, nx)
        self.nx, self.ny = nx, ny

    def __call__(self, x: np.ndarray, y: np.ndarray):
        """(dlon_dx, dlon_dy, dlat_dx, dlat_dy) at points (x, y), as lonlat_jacobian."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        fx = (x - self.x0) / self.h
        fy = (y - self.y0) / self.h
        inside = (fx >= 0) & (fx < self.nx - 1) & (fy >= 0) & (fy < self.ny - 1)
        i = np.where(inside, fx, 0).astype(int)
        j = np.where(inside, fy, 0).astype(int)
        tx, ty = np.where(inside, fx - i, 0.0), np.where(inside, fy - j, 0.0)
        n = self.nodes
        out = (
            (1 - tx) * (1 - ty) * n[:, j, i]
            + tx * (1 - ty) * n[:, j, i + 1]
            + (1 - tx) * ty * n[:, j + 1, i]
            + tx * ty * n[:, j + 1, i + 1]
        )
        if not inside.all():
            out[:, ~inside] = np.stack(lonlat_jacobian(self.frame, x[~inside], y[~inside]))
        return out[0], out[1], out[2], out[3]
