"""CMEMS physics currents: the eastward/northward sea water velocity of a NetCDF file (found by CF
standard_name, e.g. the Baltic or global physics analysis `uo`, `vo`), as the area-mean surface
current around a point over time, for moving the chlorophyll field (moving.CurrentSeriesDrift).

The field is moved by one velocity at a time, the mean over the water cells within `radius_m` of
the point (the mission area): the front translates with the local current and keeps its shape.
A current that varies across the mission area (shear, eddies) is not represented.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyproj
import xarray as xr

from ..netcdf import NETCDF_LOCK
from .loader import DEPTH_NAMES, LAT_NAMES, LON_NAMES, DataError, DataFileNotFoundError, find_dim

EAST_NAMES = ("eastward_sea_water_velocity", "surface_eastward_sea_water_velocity")
NORTH_NAMES = ("northward_sea_water_velocity", "surface_northward_sea_water_velocity")
SPEED_UNITS = {"m s-1": 1.0, "m/s": 1.0, "m.s-1": 1.0, "m s**-1": 1.0, "cm s-1": 0.01, "cm/s": 0.01}


def _variable(ds: xr.Dataset, names: tuple[str, ...], path: Path) -> xr.DataArray:
    for v in ds.data_vars:
        if ds[v].attrs.get("standard_name") in names:
            return ds[v]
    found = ", ".join(f"{v} ({ds[v].attrs.get('standard_name', 'no standard_name')})" for v in ds.data_vars)
    raise DataError(f"{path}: no variable with standard_name {' or '.join(names)}; variables found: {found or 'none'}")


def _surface_grid(da: xr.DataArray, path: Path) -> xr.DataArray:
    """(time, lat, lon) of the shallowest level, in m/s, NaN on land."""
    lat, lon = find_dim(da, LAT_NAMES, "latitude"), find_dim(da, LON_NAMES, "longitude")
    if lat is None or lon is None or "time" not in da.dims:
        raise DataError(
            f"{path}: variable {da.name!r} has dims {da.dims}; expected (time, [depth,] latitude, longitude)"
        )
    depth = find_dim(da, DEPTH_NAMES, "depth")
    if depth is not None:
        da = da.isel({depth: int(np.argmin(np.abs(da[depth].values)))}, drop=True)
    units = str(da.attrs.get("units", "")).strip()
    if units not in SPEED_UNITS:
        raise DataError(f"{path}: variable {da.name!r} has units {units!r}; expected a speed such as 'm s-1'")
    da = da.rename({lat: "lat", lon: "lon"}).transpose("time", "lat", "lon")
    return da.astype(np.float64) * SPEED_UNITS[units]


def area_mean_current(
    path: str | Path, lon: float, lat: float, radius_m: float, day: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_s since 00:00 UTC of `day`, u_m_s, v_m_s): the surface current averaged over the water cells
    within radius_m of (lon, lat), at every time of the file.  Errors name the file and what is wrong."""
    path = Path(path)
    if not path.exists():
        raise DataFileNotFoundError(f"{path}: no such current file")
    try:
        with NETCDF_LOCK, xr.open_dataset(path) as ds:
            u = _surface_grid(_variable(ds, EAST_NAMES, path), path).load()
            v = _surface_grid(_variable(ds, NORTH_NAMES, path), path).load()
    except DataError:
        raise
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: cannot be read as NetCDF: {exc}") from exc
    glat, glon = np.meshgrid(u["lat"].values, u["lon"].values, indexing="ij")
    _, _, dist = pyproj.Geod(ellps="WGS84").inv(
        np.full(glon.size, lon), np.full(glat.size, lat), glon.ravel(), glat.ravel()
    )
    near = dist.reshape(glon.shape) <= radius_m
    if not near.any():
        raise DataError(
            f"{path}: no grid cell within {radius_m:g} m of lon {lon:g}, lat {lat:g} (the grid spans lon "
            f"{glon.min():g}..{glon.max():g}, lat {glat.min():g}..{glat.max():g})"
        )
    uu, vv = u.values[:, near], v.values[:, near]
    water = np.isfinite(uu) & np.isfinite(vv)
    n = water.sum(axis=1)
    if np.any(n == 0):
        k = int(np.flatnonzero(n == 0)[0])
        raise DataError(
            f"{path}: no water cell with a current within {radius_m:g} m of lon {lon:g}, lat {lat:g} "
            f"at {str(u['time'].values[k])[:19]} (land, or fill values)"
        )
    u_mean = np.where(water, uu, 0.0).sum(axis=1) / n
    v_mean = np.where(water, vv, 0.0).sum(axis=1) / n
    times = u["time"].values.astype("datetime64[s]")
    t_s = (times - np.datetime64(day[:10] + "T00:00:00", "s")).astype(np.float64)
    if t_s.size and (t_s.max() < 0 or t_s.min() > 86_400.0):
        raise DataError(
            f"{path}: covers {str(times.min())[:19]} to {str(times.max())[:19]}; "
            f"expected times on the mission day {day[:10]}"
        )
    order = np.argsort(t_s)
    if np.unique(t_s).size != t_s.size:
        raise DataError(f"{path}: the time axis repeats values: the file is damaged")
    return t_s[order], u_mean[order], v_mean[order]
