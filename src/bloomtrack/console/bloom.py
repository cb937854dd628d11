"""The console's live bloom map: one BloomMapper per session (bloomtrack.bloommap) over the data image, fed
with the session's samples as they arrive, rendered on request as map layers (posterior and its standard
deviation as PNGs in the layer's bounds, the posterior's delta_ref front as GeoJSON) and as CF NetCDF."""

from __future__ import annotations

import io
import tempfile
import threading
from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib import colormaps
from matplotlib.colors import LogNorm, Normalize

from ..bloommap import BloomMap, BloomMapper
from ..field import Field
from .layers import front_geojson
from .session import RECORD_FIELDS

LON, LAT, CHL = (RECORD_FIELDS.index(k) for k in ("lon", "lat", "chl_measured"))
BLOOM_SPACING_M = 200.0  # the live map's cell size: the 300 m image's scale, cheap to redraw


class SessionBloomMap:
    """A session's bloom map, updated from its telemetry records when asked and only if samples came in."""

    def __init__(self, prior: Field, kernel, noise_std: float, bounds: list[list[float]], land: Field) -> None:
        (south, west), (north, east) = bounds
        self.mapper = BloomMapper(prior, kernel, noise_std, (west, east, south, north), BLOOM_SPACING_M, land=land)
        self._taken = 0
        self._map: BloomMap | None = None
        self._lock = threading.Lock()

    def current(self, records: list[list]) -> BloomMap:
        """The map after every record so far (records: the session's telemetry list, grows at its end)."""
        with self._lock:
            new = records[self._taken :]
            if new or self._map is None:
                rows = np.array([[r[LON], r[LAT], r[CHL]] for r in new], dtype=float).reshape(-1, 3)
                self.mapper.add(rows[:, 0], rows[:, 1], rows[:, 2])
                self._taken += len(new)
                self._map = self.mapper.update()
            return self._map


def _rgba_png(rgba: np.ndarray) -> bytes:
    from matplotlib.image import imsave

    buf = io.BytesIO()
    imsave(buf, rgba[::-1], format="png")  # north row first
    return buf.getvalue()


def mean_png(bmap: BloomMap, scale: dict) -> bytes:
    """The posterior in the day layers' colours (scale: MapLayers.scale), land and no data transparent."""
    import cmocean

    norm = LogNorm(vmin=scale["vmin"], vmax=scale["vmax"])
    v = bmap.mean
    rgba = cmocean.cm.algae(norm(np.where(np.isfinite(v) & (v > 0), v, np.nan)))
    rgba[~np.isfinite(v)] = 0.0
    return _rgba_png(rgba)


def std_png(bmap: BloomMap, variance: float) -> bytes:
    """The posterior standard deviation, 0 (known: dark) to the kernel's sqrt(variance) (the prior's), in magma;
    transparent where the samples changed nothing (the std is the prior's)."""
    prior_std = np.sqrt(variance)
    s = bmap.std
    rgba = colormaps["magma"](Normalize(0.0, prior_std)(np.where(np.isfinite(s), s, prior_std)))
    rgba[..., 3] = np.where(np.isfinite(s), 0.85 * np.clip(1.0 - s / prior_std, 0.0, 1.0) ** 0.5, 0.0)
    return _rgba_png(rgba)


def front_of(bmap: BloomMap, level: float, frame, variance: float) -> dict:
    """The posterior's delta_ref level set (GeoJSON) where the samples taught something (std below 0.9 of the
    prior's; elsewhere it is the prior's own front, drawn by the day layer)."""
    informed = np.where(bmap.std < 0.9 * np.sqrt(variance), bmap.mean, np.nan)
    image = xr.DataArray(informed, coords={"lat": bmap.lat, "lon": bmap.lon}, dims=("lat", "lon"))
    return front_geojson([line.lonlat for line in Field(image, frame=frame).front(level)], level)


def netcdf_bytes(bmap: BloomMap, level: float) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = bmap.write(Path(tmp) / "bloom_map.nc", level)
        return path.read_bytes()
