"""The bloom map: what the vehicle has learnt of the chlorophyll field, from the satellite prior and its samples.

A GP with the trained Matern 3/2 kernel (paper eqs. 1-2) around the prior as mean (the previous days' mean
image: what the vehicle knows before it dives), conditioned on every sample so far (paper eqs. 4-5 on the
residual sample - prior).  The samples are averaged per cell of the map's grid first (one pseudo-sample per
cell, its noise variance the sensor's plus the spread inside the cell, over the count): a 1 Hz track puts
tens of readings in a 100 m cell, and the GP sees a few hundred cells where it would see 20 000 samples.
Cells farther than `reach_lengthscales` length scales from every sampled cell keep the prior (the kernel is
below 1 % of its variance there).  The result is a lat/lon grid written as CF NetCDF.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr
from scipy.spatial import cKDTree

from .errors import InputError
from .field import Field
from .gp.kernels import Matern
from .gp.regression import GPRegressor
from .netcdf import NETCDF_LOCK


@dataclass(frozen=True)
class BloomMap:
    """The posterior on the grid (lat, lon), in mg m-3; NaN on land."""

    lon: np.ndarray
    lat: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    prior: np.ndarray
    n_samples: int
    n_cells_sampled: int

    def to_dataset(self, level: float | None = None) -> xr.Dataset:
        """CF-1.8 dataset: posterior mean and std, the prior, and (given) the delta_ref level as an attribute."""
        coords = {
            "lat": ("lat", self.lat, {"units": "degrees_north", "standard_name": "latitude"}),
            "lon": ("lon", self.lon, {"units": "degrees_east", "standard_name": "longitude"}),
        }
        chl = "mass_concentration_of_chlorophyll_a_in_sea_water"
        ds = xr.Dataset(
            {
                "chl_posterior": (
                    ("lat", "lon"),
                    self.mean,
                    {"units": "mg m-3", "standard_name": chl, "long_name": "posterior mean chlorophyll-a"},
                ),
                "chl_posterior_std": (
                    ("lat", "lon"),
                    self.std,
                    {"units": "mg m-3", "long_name": "posterior standard deviation of chlorophyll-a"},
                ),
                "chl_prior": (
                    ("lat", "lon"),
                    self.prior,
                    {"units": "mg m-3", "standard_name": chl, "long_name": "prior: the previous days' mean"},
                ),
            },
            coords=coords,
            attrs={
                "Conventions": "CF-1.8",
                "title": "bloomtrack bloom map: satellite prior conditioned on the vehicle's samples",
                "n_samples": int(self.n_samples),
                "n_cells_sampled": int(self.n_cells_sampled),
            },
        )
        if level is not None:
            ds.attrs["delta_ref"] = float(level)
        return ds

    def write(self, path: str | Path, level: float | None = None) -> Path:
        path = Path(path)
        encoding = {
            v: {"zlib": True, "complevel": 4, "_FillValue": np.nan}
            for v in ("chl_posterior", "chl_posterior_std", "chl_prior")
        }
        ds = self.to_dataset(level)
        with NETCDF_LOCK:
            ds.to_netcdf(path, encoding=encoding)
        return path


class BloomMapper:
    """Samples in, bloom map out: add() as samples arrive (cheap: per-cell sums), update() for the map.

    prior: the previous days' mean as a Field (its frame is the mission's); bounds_lonlat: (lon_min, lon_max,
    lat_min, lat_max) of the map; spacing_m: the grid's cell size; land: a Field whose land() marks land (the
    world) or None; prior_shift_m: how far (east, north) the field has drifted since the prior's images, the
    prior moved with it.
    """

    def __init__(
        self,
        prior: Field,
        kernel: Matern,
        noise_std: float,
        bounds_lonlat: tuple[float, float, float, float],
        spacing_m: float = 100.0,
        reach_lengthscales: float = 4.0,
        land: Field | None = None,
        bin_m: float | None = None,
        prior_shift_m: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        if spacing_m <= 0:
            raise InputError(f"bloom map spacing_m must be > 0; got {spacing_m}")
        lon_min, lon_max, lat_min, lat_max = (float(v) for v in bounds_lonlat)
        if not (lon_min < lon_max and lat_min < lat_max):
            raise InputError(f"bloom map bounds must be (lon_min < lon_max, lat_min < lat_max); got {bounds_lonlat}")
        frame = prior.frame
        lat_c = 0.5 * (lat_min + lat_max)
        x0, y0 = frame.to_xy(np.array([lon_min, lon_min]), np.array([lat_c, lat_c + 0.01]))
        x1, _ = frame.to_xy(np.array([lon_min + 0.01]), np.array([lat_c]))
        m_per_deg_lat = float(np.hypot(x0[1] - x0[0], y0[1] - y0[0]) / 0.01)
        m_per_deg_lon = float(np.hypot(x1[0] - x0[0], 0.0) / 0.01) or 1.0
        self.lon = np.arange(lon_min, lon_max, spacing_m / m_per_deg_lon)
        self.lat = np.arange(lat_min, lat_max, spacing_m / m_per_deg_lat)
        lon2, lat2 = np.meshgrid(self.lon, self.lat)
        gx, gy = frame.to_xy(lon2, lat2)
        self._xy = np.column_stack([gx.ravel(), gy.ravel()])
        self.frame, self.kernel, self.noise_std = frame, kernel, float(noise_std)
        self.reach_m = reach_lengthscales * max(kernel.lengthscales)
        self.prior_shift_m = np.asarray(prior_shift_m, dtype=float)
        prior_values = prior.value(self._xy - self.prior_shift_m)
        fill = np.nanmean(prior_values) if np.isfinite(prior_values).any() else 0.0
        self._prior = np.where(np.isfinite(prior_values), prior_values, fill)  # clouds of every day: the area's mean
        water = np.ones(self._xy.shape[0], bool) if land is None else land.is_water(self._xy)
        self._water = water
        self.prior_field, self._fill = prior, fill
        # the pseudo-samples' cells: bin_m (default a quarter of the shorter length scale, at least one grid cell)
        self.bin_m = float(bin_m) if bin_m else max(spacing_m, min(kernel.lengthscales) / 4.0)
        self._bin_dlon, self._bin_dlat = self.bin_m / m_per_deg_lon, self.bin_m / m_per_deg_lat
        n_bins = (
            int(np.ceil((lon_max - lon_min) / self._bin_dlon)) + 1,
            int(np.ceil((lat_max - lat_min) / self._bin_dlat)) + 1,
        )
        self._n_bins_lon = n_bins[0]
        self._sums = np.zeros((5, n_bins[0] * n_bins[1]))  # count, residual, residual^2, x, y
        self.n_samples = 0

    @property
    def shape(self) -> tuple[int, int]:
        return (self.lat.size, self.lon.size)

    def _bins(self, lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """The flat index of the bin_m cell holding each lon/lat; -1 outside the map."""
        j = np.floor((lon - self.lon[0]) / self._bin_dlon).astype(int)
        i = np.floor((lat - self.lat[0]) / self._bin_dlat).astype(int)
        n_lat = self._sums.shape[1] // self._n_bins_lon
        inside = (
            (i >= 0) & (i < n_lat) & (j >= 0) & (j < self._n_bins_lon) & (lon <= self.lon[-1]) & (lat <= self.lat[-1])
        )
        return np.where(inside, i * self._n_bins_lon + j, -1)

    def add(self, lon, lat, chl_mg_m3, shift_m=None) -> int:
        """Add samples (arrays); NaN samples and samples off the grid are skipped. shift_m (N, 2): how far each
        sample's water has drifted since it was read (the map shows the field as it is now). Returns how many
        were taken."""
        lon, lat, chl = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (lon, lat, chl_mg_m3))
        if shift_m is not None:
            x, y = self.frame.to_xy(lon, lat)
            shift_m = np.asarray(shift_m, dtype=float).reshape(-1, 2)
            lon, lat = self.frame.to_lonlat(x + shift_m[:, 0], y + shift_m[:, 1])
        ok = np.isfinite(chl) & np.isfinite(lon) & np.isfinite(lat)
        cell = np.full(lon.shape, -1)
        cell[ok] = self._bins(lon[ok], lat[ok])
        ok &= cell >= 0
        if not ok.any():
            return 0
        lon, lat, chl, cell = lon[ok], lat[ok], chl[ok], cell[ok]
        x, y = self.frame.to_xy(lon, lat)
        prior = self.prior_field.value(np.column_stack([x, y]) - self.prior_shift_m)
        resid = chl - np.where(np.isfinite(prior), prior, self._fill)
        for row, v in enumerate((np.ones_like(resid), resid, resid * resid, x, y)):
            self._sums[row] += np.bincount(cell, weights=v, minlength=self._sums.shape[1])
        self.n_samples += int(ok.sum())
        return int(ok.sum())

    def update(self, with_std: bool = True) -> BloomMap:
        """The map from every sample added so far (paper eqs. 4-5 on the per-cell mean residuals)."""
        shape = self.shape
        count, s_r, s_rr, s_x, s_y = self._sums
        sampled = np.flatnonzero(count > 0)
        mean = self._prior.copy()
        std = np.full(mean.size, np.sqrt(self.kernel.variance))
        if sampled.size:
            n = count[sampled]
            r_mean = s_r[sampled] / n
            spread = np.maximum(s_rr[sampled] / n - r_mean**2, 0.0)
            noise_var = (self.noise_std**2 + spread) / n + 1e-8 * self.kernel.variance
            at = np.column_stack([s_x[sampled] / n, s_y[sampled] / n])  # each pseudo-sample at its samples' mean
            gp = GPRegressor(self.kernel, self.noise_std).fit(at, r_mean, noise_var=noise_var)
            dist, _ = cKDTree(at).query(self._xy, distance_upper_bound=self.reach_m)
            near = np.flatnonzero(np.isfinite(dist) & self._water)
            if with_std:
                d_mean, d_std = gp.predict(self._xy[near], return_std=True)
                std[near] = d_std
            else:
                d_mean = gp.predict(self._xy[near])
            mean[near] += d_mean
        land = ~self._water
        mean[land], std[land] = np.nan, np.nan
        prior = np.where(land, np.nan, self._prior)
        return BloomMap(
            self.lon,
            self.lat,
            mean.reshape(shape),
            std.reshape(shape),
            prior.reshape(shape),
            self.n_samples,
            int(sampled.size),
        )


def track_bounds(lon, lat, margin_m: float, frame) -> tuple[float, float, float, float]:
    """The lon/lat box of a track padded by margin_m on every side."""
    lon, lat = np.asarray(lon, float), np.asarray(lat, float)
    ok = np.isfinite(lon) & np.isfinite(lat)
    if not ok.any():
        raise InputError("a bloom map needs a track with at least one finite position")
    x, y = frame.to_xy(lon[ok], lat[ok])
    xs = np.array([x.min() - margin_m, x.max() + margin_m])
    ys = np.array([y.min() - margin_m, y.max() + margin_m])
    blon, blat = frame.to_lonlat(np.repeat(xs, 2), np.tile(ys, 2))
    return float(blon.min()), float(blon.max()), float(blat.min()), float(blat.max())
