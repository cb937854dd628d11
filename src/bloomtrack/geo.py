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
            raise ValueError(f"LocalFrame origin out of range: lat0={self.lat0}, lon0={self.lon0}")
        crs = pyproj.CRS.from_proj4(
            f"+proj=tmerc +lat_0={self.lat0!r} +lon_0={self.lon0!r} +k=1 +x_0=0 +y_0=0 "
            "+ellps=WGS84 +units=m +no_defs"
        )
        object.__setattr__(self, "_fwd", pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True))
        object.__setattr__(self, "_inv", pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True))

    @classmethod
    def centred_on(cls, lon_min: float, lon_max: float, lat_min: float, lat_max: float) -> "LocalFrame":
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

    def metres_per_degree(self) -> tuple[float, float]:
        """Metres per degree of longitude and of latitude at the origin (for reporting scales)."""
        geod = pyproj.Geod(ellps="WGS84")
        d = 1e-3
        _, _, dx = geod.inv(self.lon0 - d / 2, self.lat0, self.lon0 + d / 2, self.lat0)
        _, _, dy = geod.inv(self.lon0, self.lat0 - d / 2, self.lon0, self.lat0 + d / 2)
        return dx / d, dy / d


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
