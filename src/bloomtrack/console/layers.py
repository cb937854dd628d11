"""The console's map layers, made once per world: each day's chlorophyll as a PNG in its lon/lat
bounds (cmocean algae on a log scale, as the report's figures; land grey, clouds transparent), the
front as GeoJSON (the world's own level set, the one the vehicle follows), the coastline (the edge of the
data's land mask, as GeoJSON) and the colour scale."""

from __future__ import annotations

import io
from dataclasses import dataclass

import cmocean
import numpy as np
import xarray as xr
from matplotlib.colors import LogNorm, to_hex

from ..plots import LAND_GREY


@dataclass
class MapLayers:
    days: list[str]  # ISO dates, the mission day last
    pngs: dict[str, bytes]  # day -> PNG
    bounds: list[list[float]]  # [[south, west], [north, east]] (cell edges)
    front: dict  # GeoJSON FeatureCollection of the mission day's front
    coastline: dict  # GeoJSON FeatureCollection: the edge of the data's land mask (cells NaN on every day)
    scale: dict  # {"vmin", "vmax", "units", "stops": [[fraction, "#rrggbb"], ...], "log": true}
    level: float
    mission_day: str


def _png(values: np.ndarray, land: np.ndarray, norm: LogNorm) -> bytes:
    """An RGBA PNG of a (lat ascending, lon) image, north row first."""
    from matplotlib.image import imsave

    rgba = cmocean.cm.algae(norm(np.where(np.isfinite(values) & (values > 0), values, np.nan)))
    rgba[~np.isfinite(values)] = (0.0, 0.0, 0.0, 0.0)  # cloud / no data: transparent
    grey = np.array([int(LAND_GREY[i : i + 2], 16) / 255.0 for i in (1, 3, 5)] + [1.0])
    rgba[land] = grey
    buf = io.BytesIO()
    imsave(buf, rgba[::-1], format="png")
    return buf.getvalue()


def lines_geojson(lines: list[np.ndarray], props: dict) -> dict:
    """Polylines (lon/lat) as a GeoJSON FeatureCollection, each feature with `props`."""
    features = [
        {
            "type": "Feature",
            "properties": props,
            "geometry": {"type": "LineString", "coordinates": np.round(line, 6).tolist()},
        }
        for line in lines
        if len(line) > 1
    ]
    return {"type": "FeatureCollection", "features": features}


def front_geojson(front_lines: list[np.ndarray], level: float, t_s: float | None = None) -> dict:
    """The front's polylines (lon/lat) as a GeoJSON FeatureCollection (t_s: the mission time it is of)."""
    return lines_geojson(front_lines, {"level_mg_m3": level} | ({} if t_s is None else {"t_s": t_s}))


def coastline_geojson(lon: np.ndarray, lat: np.ndarray, land: np.ndarray) -> dict:
    """The land mask's edge (the 0.5 contour of land = 1 between cell centres, contourpy) as GeoJSON."""
    import contourpy

    if not land.any() or land.all():
        return lines_geojson([], {})
    gen = contourpy.contour_generator(lon, lat, land.astype(float), line_type=contourpy.LineType.Separate)
    return lines_geojson(list(gen.lines(0.5)), {"what": "coastline (the data's land mask)"})


def build_layers(da: xr.DataArray, mission_day: str, front_lines: list[np.ndarray], level: float) -> MapLayers:
    """Layers from a canonical (time, lat, lon) DataArray: every day up to the mission day."""
    from ..data.loader import day_slice

    lon, lat = da["lon"].values, da["lat"].values
    land = np.all(np.isnan(da.values), axis=0)
    days = sorted({str(np.datetime_as_string(t, unit="D")) for t in da["time"].values})
    days = [d for d in days if d <= mission_day] or days
    images = {d: np.asarray(day_slice(da, d).transpose("lat", "lon").values, dtype=float) for d in days}
    finite = images[days[-1]][np.isfinite(images[days[-1]]) & (images[days[-1]] > 0)]
    vmin = float(np.percentile(finite, 1)) if finite.size else 0.1
    vmax = float(np.percentile(finite, 99.5)) if finite.size else 10.0
    norm = LogNorm(vmin=max(vmin, 1e-3), vmax=max(vmax, vmin * 1.01))
    dlon = float(np.median(np.diff(lon))) if lon.size > 1 else 0.0
    dlat = float(np.median(np.diff(lat))) if lat.size > 1 else 0.0
    bounds = [
        [float(lat[0] - dlat / 2), float(lon[0] - dlon / 2)],
        [float(lat[-1] + dlat / 2), float(lon[-1] + dlon / 2)],
    ]
    stops = [[float(f), to_hex(cmocean.cm.algae(f))] for f in np.linspace(0.0, 1.0, 9)]
    return MapLayers(
        days=days,
        pngs={d: _png(img, land, norm) for d, img in images.items()},
        bounds=bounds,
        front=front_geojson(front_lines, level),
        coastline=coastline_geojson(lon, lat, land),
        scale={"vmin": norm.vmin, "vmax": norm.vmax, "units": "mg m-3", "stops": stops, "log": True},
        level=level,
        mission_day=mission_day,
    )
