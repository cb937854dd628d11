"""The default scenario: a synthetic coastal bloom, written in the layout of the real CMEMS products.

Deterministic from a seed.  Two NetCDF files, like the real pair in the paper:
- a coarse daily "model" set (about 1.85 km x 1.47 km, variable ``chl`` (time, depth, lat, lon),
  12:00 time stamps, a depth axis of length 1), used to train the kernel;
- a 300 m daily "L3" set (variable ``CHL`` (time, lat, lon), 00:00 time stamps, clouds as NaN),
  used as the simulated world.
Both carry the CF standard_name, units and a -999 fill, so they go through the same loader as the
real files.  The scene: a meandering coastline to the east (land = NaN), a bloom along the coast
whose offshore edge crosses 7.45 mg m-3 along a meandering front that drifts a little from day to
day, log-normal texture correlated at kilometre scale, values about 0.1 to 60 mg m-3.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr
from scipy.ndimage import gaussian_filter

from ..geo import LocalFrame
from ..netcdf import NETCDF_LOCK
from .loader import CHL_STANDARD_NAME

ORIGIN_LAT, ORIGIN_LON = 61.45, 20.95  # centre of the synthetic scene
HALF_EXTENT_M = 30_000.0  # the scene is 60 km x 60 km
FIRST_DAY = np.datetime64("2024-05-01")
N_DAYS = 4
LOW_CHL, HIGH_CHL = 2.0, 28.0  # offshore and bloom plateaus (mg m-3)
FRONT_WIDTH_M = 1_500.0
MODEL_FILE = "synthetic_model_chl_daily.nc"
L3_FILE = "synthetic_olci_l3_chl_300m_daily.nc"
CLOUD_FRACTION = (0.20, 0.15, 0.25, 0.0)  # per day; the mission day is clear so the world is whole


@dataclass(frozen=True)
class SyntheticScenario:
    """Where the scenario was written and how to fly it."""

    model_path: Path
    l3_path: Path
    days: tuple[str, ...]
    mission_day: str
    start_lon: float
    start_lat: float
    start_heading_deg: float  # math convention: counter-clockwise from east


def _coast_x_m(y: np.ndarray) -> np.ndarray:
    return 20_000.0 + 3_000.0 * np.sin(2 * np.pi * y / 25_000.0) + 1_500.0 * np.sin(2 * np.pi * y / 9_000.0 + 1.0)


def _front_offset_m(y: np.ndarray, day: int) -> np.ndarray:
    """Distance of the front from the coast (m), meandering and drifting with the day."""
    return (
        12_000.0
        + 2_500.0 * np.sin(2 * np.pi * y / 18_000.0 + 0.35 * day)
        + 1_000.0 * np.sin(2 * np.pi * y / 7_000.0 + 0.6 * day)
    )


def _texture(rng: np.random.Generator, shape, sigma_cells: float, n_days: int, std: float) -> np.ndarray:
    """Spatially correlated log-texture, AR(1) in time so consecutive days look alike."""
    out = np.empty((n_days, *shape))
    prev = None
    for d in range(n_days):
        fresh = gaussian_filter(rng.standard_normal(shape), sigma_cells, mode="reflect")
        fresh /= fresh.std()
        prev = fresh if prev is None else 0.8 * prev + 0.6 * fresh
        out[d] = prev
    return std * out / out.std()


def _log_chl(x: np.ndarray, y: np.ndarray, day: int) -> np.ndarray:
    """Smooth part of log(chl): bloom plateau inshore of the front, a gentle offshore decline."""
    dist_from_coast = _coast_x_m(y) - x
    s = (_front_offset_m(y, day) - dist_from_coast) / FRONT_WIDTH_M
    plateau = np.log(LOW_CHL) + (np.log(HIGH_CHL) - np.log(LOW_CHL)) / (1.0 + np.exp(-s))
    return plateau - 0.25 * np.clip(dist_from_coast, 0, None) / 30_000.0


def _grid(frame: LocalFrame, dlat_deg: float, dlon_deg: float):
    lon_min, lat_min = frame.to_lonlat(-HALF_EXTENT_M, -HALF_EXTENT_M)
    lon_max, lat_max = frame.to_lonlat(HALF_EXTENT_M, HALF_EXTENT_M)
    lat = np.arange(float(lat_min), float(lat_max), dlat_deg)
    lon = np.arange(float(lon_min), float(lon_max), dlon_deg)
    lon2, lat2 = np.meshgrid(lon, lat)
    x, y = frame.to_xy(lon2, lat2)
    return lat, lon, x, y


def _atomic_to_netcdf(ds: xr.Dataset, path: Path, encoding: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    os.close(fd)
    try:
        with NETCDF_LOCK:
            ds.to_netcdf(tmp, encoding=encoding, engine="netcdf4")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def generate(outdir: str | os.PathLike, seed: int = 0, cloud_fraction=CLOUD_FRACTION) -> SyntheticScenario:
    """Write the synthetic scenario's two files into outdir and describe it."""
    outdir = Path(outdir)
    rng = np.random.default_rng(seed)
    frame = LocalFrame(ORIGIN_LAT, ORIGIN_LON)
    days = FIRST_DAY + np.arange(N_DAYS)
    fill = np.float32(-999.0)

    # 300 m L3 "observations"
    lat_h, lon_h, xh, yh = _grid(frame, 300.0 / 111_320.0, 300.0 / (111_320.0 * np.cos(np.radians(ORIGIN_LAT))))
    tex_h = _texture(rng, xh.shape, sigma_cells=3.5, n_days=N_DAYS, std=0.22)
    land_h = xh > _coast_x_m(yh)
    chl_h = np.empty((N_DAYS, *xh.shape))
    for d in range(N_DAYS):
        chl_h[d] = np.exp(_log_chl(xh, yh, d) + tex_h[d])
        chl_h[d][land_h] = np.nan
        frac = cloud_fraction[d] if d < len(cloud_fraction) else cloud_fraction[-1]
        if frac > 0:
            cloud_noise = gaussian_filter(rng.standard_normal(xh.shape), 6.0)
            chl_h[d][cloud_noise > np.quantile(cloud_noise[~land_h], 1.0 - frac)] = np.nan
    l3 = xr.Dataset(
        {
            "CHL": (
                ("time", "lat", "lon"),
                chl_h.astype(np.float32),
                {
                    "standard_name": CHL_STANDARD_NAME,
                    "long_name": "Chlorophyll a concentration",
                    "units": "milligram m^-3",
                    "type": "surface",
                    "valid_min": 0.01,
                    "valid_max": 300.0,
                },
            )
        },
        coords={
            "time": ("time", days.astype("datetime64[ns]"), {"standard_name": "time", "axis": "T"}),
            "lat": ("lat", lat_h.astype(np.float32), {"units": "degrees_north", "standard_name": "latitude"}),
            "lon": ("lon", lon_h.astype(np.float32), {"units": "degrees_east", "standard_name": "longitude"}),
        },
        attrs={
            "title": "bloomtrack synthetic L3 chlorophyll-a, 300 m daily (OLCI-like)",
            "cmems_product_id": "SYNTHETIC_BLOOMTRACK_L3_300M",
            "grid_resolution": " 0.3 km",
            "product_level": "L3",
            "platform": "synthetic",
            "Conventions": "CF-1.6",
            "source": f"bloomtrack.data.synthetic seed={seed}",
        },
    )

    # coarse "model" daily means: same scene, smoothed, on a 1/60 x 1/36 degree grid
    lat_c, lon_c, xc, yc = _grid(frame, 1.0 / 60.0, 1.0 / 36.0)
    tex_c = _texture(rng, xc.shape, sigma_cells=1.0, n_days=N_DAYS, std=0.12)
    land_c = xc > _coast_x_m(yc)
    chl_c = np.exp(np.stack([_log_chl(xc, yc, d) for d in range(N_DAYS)]) + tex_c)
    chl_c[:, land_c] = np.nan
    model = xr.Dataset(
        {
            "chl": (
                ("time", "depth", "lat", "lon"),
                chl_c[:, None].astype(np.float32),
                {"standard_name": CHL_STANDARD_NAME, "long_name": "Chlorophyll_a_Concentration", "units": "mg m-3"},
            )
        },
        coords={
            "time": (
                "time",
                (days + np.timedelta64(12, "h")).astype("datetime64[ns]"),
                {"standard_name": "time", "axis": "T"},
            ),
            "depth": (
                "depth",
                np.array([1.0], np.float32),
                {"units": "m", "positive": "down", "standard_name": "depth"},
            ),
            "lat": ("lat", lat_c.astype(np.float32), {"units": "degrees_north", "standard_name": "latitude"}),
            "lon": ("lon", lon_c.astype(np.float32), {"units": "degrees_east", "standard_name": "longitude"}),
        },
        attrs={
            "title": "bloomtrack synthetic biogeochemical model daily means",
            "cmems_product_id": "SYNTHETIC_BLOOMTRACK_MODEL",
            "grid_resolution": "1 min lat x 1 min 40 s lon",
            "Conventions": "CF-1.6",
            "source": f"bloomtrack.data.synthetic seed={seed}",
        },
    )
    model_path, l3_path = outdir / MODEL_FILE, outdir / L3_FILE
    _atomic_to_netcdf(model, model_path, {"chl": {"_FillValue": fill, "zlib": True}})
    _atomic_to_netcdf(l3, l3_path, {"CHL": {"_FillValue": fill, "zlib": True}})

    # A start about 4 km offshore of the front at y = -5 km, heading east towards the coast.
    start_lon, start_lat = frame.to_lonlat(2_000.0, -5_000.0)
    return SyntheticScenario(
        model_path=model_path,
        l3_path=l3_path,
        days=tuple(str(d) for d in days),
        mission_day=str(days[-1]),
        start_lon=float(start_lon),
        start_lat=float(start_lat),
        start_heading_deg=0.0,
    )
