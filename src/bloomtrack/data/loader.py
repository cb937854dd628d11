"""Open CMEMS chlorophyll-a products into one canonical xarray form.

Canonical form: a float64 DataArray named ``chl`` with dims (time, lat, lon), ascending lat and lon,
values in mg m-3, NaN wherever the source has land, cloud or fill.  Both the Baltic MFC model
product (``chl`` with a depth axis) and the OLCI L3 product (``CHL``) arrive this way, and so does
the synthetic scenario, so nothing downstream re-parses files or guesses axis order.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from os import PathLike
from pathlib import Path

import numpy as np
import xarray as xr

from ..errors import InputError
from ..netcdf import NETCDF_LOCK

CHL_STANDARD_NAME = "mass_concentration_of_chlorophyll_a_in_sea_water"
KNOWN_CHL_NAMES = ("chl", "CHL", "chla", "CHLA", "chlor_a", "Chl", "chl_a")
LAT_NAMES = ("lat", "latitude", "nav_lat", "y")
LON_NAMES = ("lon", "longitude", "nav_lon", "x")
DEPTH_NAMES = ("depth", "deptht", "z", "lev")
CANONICAL_UNITS = "mg m-3"
# Source attributes worth carrying along (product id, resolution, platform ...).
KEPT_ATTRS = (
    "cmems_product_id",
    "title",
    "grid_resolution",
    "platform",
    "sensor",
    "product_level",
    "institution",
    "source",
    "timeliness",
    "product_version",
)


class DataError(InputError):
    """Base class of every data-ingestion error in bloomtrack."""


class DataFileNotFoundError(DataError, FileNotFoundError):
    """A data file named by the caller does not exist."""


class NoChlorophyllVariableError(DataError):
    """A file holds no variable recognisable as chlorophyll-a."""


class CoverageError(DataError):
    """The requested bbox or time lies outside what the data covers."""


class UnitsError(DataError):
    """The chlorophyll units cannot be turned into mg m-3."""


_MASS_FACTOR_TO_MG = {
    "kg": 1e6,
    "kilogram": 1e6,
    "g": 1e3,
    "gram": 1e3,
    "mg": 1.0,
    "milligram": 1.0,
    "ug": 1e-3,
    "microgram": 1e-3,
}
_VOLUME_FACTOR_TO_M3 = {"m3": 1.0, "m-3": 1.0, "l": 1e-3, "l-1": 1e-3}
_UNITS_RE = re.compile(r"^(kilogram|kg|gram|g|milligram|mg|microgram|ug)s?(?:/|\.|)(m3|m-3|l|l-1)$")


def units_factor_to_mg_m3(units: str) -> float:
    """Multiplicative factor from a chlorophyll concentration unit string to mg m-3.

    Accepts the spellings found in CMEMS and CF files: 'mg m-3', 'milligram m^-3', 'mg/m3',
    'mg.m-3', 'ug/L', 'µg l-1', 'kg m-3', ...  Raises UnitsError for anything else.
    """
    s = units.strip().lower().replace("µ", "u").replace("μ", "u")
    s = s.replace("**", "").replace("^", "").replace(" ", "").replace("·", "")
    s = s.replace("/m^3", "/m3")
    m = _UNITS_RE.match(s)
    if not m:
        raise UnitsError(f"cannot convert units {units!r} to mg m-3")
    mass, volume = m.groups()
    return _MASS_FACTOR_TO_MG[mass] / _VOLUME_FACTOR_TO_M3[volume]


def _find_chl_variable(ds: xr.Dataset, path: Path) -> str:
    by_standard_name = [v for v in ds.data_vars if ds[v].attrs.get("standard_name") == CHL_STANDARD_NAME]
    if by_standard_name:
        return str(by_standard_name[0])
    for name in KNOWN_CHL_NAMES:
        if name in ds.data_vars:
            return name
    found = ", ".join(f"{v} ({ds[v].attrs.get('standard_name', 'no standard_name')})" for v in ds.data_vars)
    raise NoChlorophyllVariableError(
        f"{path}: no chlorophyll-a variable (standard_name {CHL_STANDARD_NAME!r} or one of "
        f"{', '.join(KNOWN_CHL_NAMES)}); variables found: {found or 'none'}"
    )


def find_dim(da: xr.DataArray, names: Sequence[str], what: str) -> str | None:
    for d in da.dims:
        standard_name = da[d].attrs.get("standard_name") if d in da.coords else None
        if d in names or standard_name == what:
            return str(d)
    return None


def _check_axes(da: xr.DataArray, attrs: dict, path: Path) -> None:
    """A file that opens but whose coordinates cannot be a grid is damaged (e.g. cut short: the
    axes read back as zeros and the times as the epoch); say so rather than pass it on as data."""
    for name, lo, hi in (("lat", -90.0, 90.0), ("lon", -180.0, 360.0)):
        v = np.asarray(da[name].values, dtype=np.float64)
        if not np.all(np.isfinite(v)) or v.min() < lo or v.max() > hi:
            raise DataError(f"{path}: the {name} axis holds values outside {lo:g}..{hi:g} or non-finite: damaged file")
        if v.size > 1 and np.unique(v).size != v.size:
            raise DataError(
                f"{path}: the {name} axis repeats values ({v.size} points, {np.unique(v).size} distinct, "
                f"range {v.min():g}..{v.max():g}): the file is damaged (truncated?); expected a strictly monotonic axis"
            )
        # the CF/ACDD bounds the file declares, when it declares them, must match its own axis
        key = {"lat": "geospatial_lat_", "lon": "geospatial_lon_"}[name]
        if f"{key}min" in attrs and f"{key}max" in attrs and v.size > 1:
            a_lo, a_hi = float(attrs[f"{key}min"]), float(attrs[f"{key}max"])
            step = float(np.max(np.abs(np.diff(np.sort(v)))))
            if abs(v.min() - a_lo) > 2 * step or abs(v.max() - a_hi) > 2 * step:
                raise DataError(
                    f"{path}: the {name} axis spans {v.min():g}..{v.max():g} but the file's {key}min/max say "
                    f"{a_lo:g}..{a_hi:g}: the file is damaged or its attributes are wrong"
                )
    t = da["time"].values
    if t.size > 1 and np.unique(t).size != t.size:
        raise DataError(
            f"{path}: the time axis repeats values ({t.size} stamps, {np.unique(t).size} distinct): "
            "the file is damaged (truncated?)"
        )


def _canonicalise(ds: xr.Dataset, path: Path) -> xr.DataArray:
    var = _find_chl_variable(ds, path)
    da = ds[var]
    lat = find_dim(da, LAT_NAMES, "latitude")
    lon = find_dim(da, LON_NAMES, "longitude")
    if lat is None or lon is None:
        raise DataError(f"{path}: variable {var!r} has dims {da.dims}; expected latitude and longitude dims")
    depth = find_dim(da, DEPTH_NAMES, "depth")
    if depth is not None:
        # The surface layer: the shallowest depth.
        da = da.isel({depth: int(np.argmin(np.abs(da[depth].values)))}, drop=True)
    if "time" not in da.dims:
        if "time" in da.coords:
            da = da.expand_dims("time")
        else:
            raise DataError(f"{path}: variable {var!r} has no time axis (dims {da.dims})")
    extra = [d for d in da.dims if d not in ("time", lat, lon)]
    if extra:
        raise DataError(f"{path}: variable {var!r} has unexpected dims {extra}; expected (time, [depth,] lat, lon)")
    da = da.rename({lat: "lat", lon: "lon"}).transpose("time", "lat", "lon")
    _check_axes(da, ds.attrs, path)
    units = da.attrs.get("units")
    if units is None:
        raise UnitsError(
            f"{path}: variable {var!r} has no 'units' attribute; expected a concentration such as 'mg m-3'"
        )
    try:
        factor = units_factor_to_mg_m3(str(units))
    except UnitsError as exc:
        raise UnitsError(f"{path}: variable {var!r}: {exc}") from None
    values = da.values.astype(np.float64) * factor
    values[~np.isfinite(values)] = np.nan
    out = xr.DataArray(
        values,
        dims=("time", "lat", "lon"),
        coords={
            "time": da["time"].values,
            "lat": da["lat"].values.astype(np.float64),
            "lon": da["lon"].values.astype(np.float64),
        },
        name="chl",
    )
    out = out.sortby("lat").sortby("lon").sortby("time")
    out.attrs = {k: ds.attrs[k] for k in KEPT_ATTRS if k in ds.attrs}
    out.attrs.update(
        units=CANONICAL_UNITS,
        standard_name=CHL_STANDARD_NAME,
        long_name="chlorophyll-a concentration",
        source_file=str(path),
        source_variable=var,
        source_units=str(units),
    )
    out["lat"].attrs = {"units": "degrees_north", "standard_name": "latitude"}
    out["lon"].attrs = {"units": "degrees_east", "standard_name": "longitude"}
    return out


def coverage_text(da: xr.DataArray) -> str:
    """One-line description of what a canonical DataArray covers (for error messages)."""
    t = da["time"].values
    return (
        f"lon {da.lon.values.min():.4f}..{da.lon.values.max():.4f}, "
        f"lat {da.lat.values.min():.4f}..{da.lat.values.max():.4f}, "
        f"time {np.datetime_as_string(t.min(), unit='m')}..{np.datetime_as_string(t.max(), unit='m')}"
    )


def _select_bbox(da: xr.DataArray, bbox: Sequence[float], where: str) -> xr.DataArray:
    west, south, east, north = (float(v) for v in bbox)
    if not (west < east and south < north):
        raise InputError(
            f"bbox must be (west, south, east, north) with west < east and south < north; got {tuple(bbox)}"
        )
    half_dlon = 0.5 * float(np.median(np.diff(da.lon.values))) if da.lon.size > 1 else 0.0
    half_dlat = 0.5 * float(np.median(np.diff(da.lat.values))) if da.lat.size > 1 else 0.0
    lon, lat = da.lon.values, da.lat.values
    if (
        west < lon.min() - half_dlon
        or east > lon.max() + half_dlon
        or south < lat.min() - half_dlat
        or north > lat.max() + half_dlat
    ):
        raise CoverageError(
            f"{where}: bbox (west={west}, south={south}, east={east}, north={north}) is outside the "
            f"coverage: {coverage_text(da)}"
        )
    out = da.sel(lon=slice(west, east), lat=slice(south, north))
    if out.lon.size == 0 or out.lat.size == 0:
        raise CoverageError(f"{where}: bbox {tuple(bbox)} holds no grid cell; coverage: {coverage_text(da)}")
    return out


def parse_day(text, where: str = "day") -> np.datetime64:
    """A calendar day ("2021-04-17", or a time stamp that day) as numpy's datetime64[D]; a DataError naming where
    it came from and what is wanted, not numpy's parser's message."""
    try:
        return np.datetime64(text, "D")
    except ValueError:
        raise DataError(f"{where} {str(text)!r}: expected a date as YYYY-MM-DD (e.g. 2021-04-17)") from None


def _select_time(da: xr.DataArray, time, where: str) -> xr.DataArray:
    days = da["time"].values.astype("datetime64[D]")
    if isinstance(time, (tuple, list)) and len(time) == 2:
        start, end = (parse_day(t, f"{where}: time") for t in time)
        keep = (days >= start) & (days <= end)
        label = f"{start}..{end}"
    else:
        day = parse_day(time, f"{where}: time")
        keep = days == day
        label = str(day)
    if not keep.any():
        raise CoverageError(f"{where}: time {label} is outside the coverage: {coverage_text(da)}")
    return da.isel(time=np.flatnonzero(keep))


def open_chlorophyll(
    paths: str | PathLike | Iterable[str | PathLike],
    *,
    bbox: Sequence[float] | None = None,
    time=None,
) -> xr.DataArray:
    """Open one or more CMEMS chlorophyll-a NetCDF files as a canonical DataArray.

    paths: one file or several on the same grid (concatenated along time).
    bbox:  (west, south, east, north) in degrees; must lie inside the data's coverage.
    time:  one day ('2021-04-17': every time stamp of that calendar day, whatever its hour) or a
           (start, end) pair of days, inclusive.
    Returns dims (time, lat, lon), ascending, float64, mg m-3, NaN for land/cloud/fill.
    """
    if isinstance(paths, (str, PathLike)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise InputError("open_chlorophyll needs at least one path")
    arrays = []
    for path in paths:
        if not path.exists():
            raise DataFileNotFoundError(f"{path}: no such data file")
        try:
            with NETCDF_LOCK, xr.open_dataset(path) as ds:
                arrays.append(_canonicalise(ds, path))
        except DataError:
            raise
        except (OSError, ValueError) as exc:
            raise DataError(f"{path}: cannot be read as NetCDF: {exc}") from exc
    if len(arrays) == 1:
        da = arrays[0]
    else:
        ref = arrays[0]
        for p, a in zip(paths[1:], arrays[1:]):
            if (
                a.lat.size != ref.lat.size
                or a.lon.size != ref.lon.size
                or not (np.allclose(a.lat.values, ref.lat.values) and np.allclose(a.lon.values, ref.lon.values))
            ):
                raise DataError(f"{p}: grid differs from {paths[0]}; files must share one lat/lon grid")
        da = xr.concat(arrays, dim="time").sortby("time")
        da.attrs = dict(ref.attrs, source_file=", ".join(str(p) for p in paths))
    where = da.attrs["source_file"]
    if bbox is not None:
        da = _select_bbox(da, bbox, where)
    if time is not None:
        da = _select_time(da, time, where)
    return da


def day_slice(da: xr.DataArray, day) -> xr.DataArray:
    """The (lat, lon) image of one calendar day from a canonical DataArray (first stamp that day)."""
    sel = _select_time(da, day, da.attrs.get("source_file", "data"))
    return sel.isel(time=0)


def summary(da: xr.DataArray) -> dict:
    """What `bloomtrack data info` prints: times, bbox, grid spacing (m), NaN fraction per day, range."""
    from ..geo import LocalFrame

    frame = LocalFrame.centred_on(float(da.lon.min()), float(da.lon.max()), float(da.lat.min()), float(da.lat.max()))
    m_per_deg_lon, m_per_deg_lat = frame.metres_per_degree()
    dlon = float(np.median(np.diff(da.lon.values))) if da.lon.size > 1 else float("nan")
    dlat = float(np.median(np.diff(da.lat.values))) if da.lat.size > 1 else float("nan")
    values = da.values
    finite = values[np.isfinite(values)]
    return {
        "source": da.attrs.get("source_file", ""),
        "product": da.attrs.get("cmems_product_id") or da.attrs.get("title", ""),
        "times": [np.datetime_as_string(t, unit="m") for t in da["time"].values],
        "bbox": (float(da.lon.min()), float(da.lat.min()), float(da.lon.max()), float(da.lat.max())),
        "shape": tuple(int(s) for s in da.shape),
        "spacing_deg": (dlon, dlat),
        "spacing_m": (dlon * m_per_deg_lon, dlat * m_per_deg_lat),
        "nan_fraction": [float(np.isnan(values[k]).mean()) for k in range(values.shape[0])],
        "value_range": (float(finite.min()), float(finite.max())) if finite.size else (float("nan"), float("nan")),
        "units": da.attrs.get("units", ""),
    }


def describe(s: dict) -> list[tuple[str, str]]:
    """summary() as (label, text) rows for `bloomtrack data info`."""
    w, so, e, n = s["bbox"]
    rows = [
        ("grid (time, lat, lon)", " x ".join(map(str, s["shape"]))),
        ("bbox (W, S, E, N)", f"{w:.4f}, {so:.4f}, {e:.4f}, {n:.4f} deg"),
        (
            "spacing lon x lat",
            f"{s['spacing_deg'][0]:.5f} x {s['spacing_deg'][1]:.5f} deg = "
            f"{s['spacing_m'][0]:.0f} m x {s['spacing_m'][1]:.0f} m",
        ),
        ("value range", f"{s['value_range'][0]:.3g} .. {s['value_range'][1]:.3g} {s['units']}"),
    ]
    rows += [(f"  {t}", f"NaN (land/cloud) {100 * frac:.1f} %") for t, frac in zip(s["times"], s["nan_fraction"])]
    return rows
