"""The paper's reconstruction check: scattered samples of one day predict the rest of it.

A fraction (10 % in the paper) of the day's water cells, with Gaussian noise (std 1e-3 mg m-3),
conditions a GP with a trained kernel; the average relative error |pred - truth| / truth over the
held-out cells measures how well the kernel describes the day (paper: about 12 % with the
low-resolution kernel, 11 % with the high-resolution one).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from ..errors import InputError
from ..geo import LocalFrame
from .kernels import Matern
from .regression import GPRegressor


@dataclass
class Reconstruction:
    image: xr.DataArray  # the truth (lat, lon)
    mean: np.ndarray  # predicted mean on the grid (NaN off water)
    std: np.ndarray  # predicted std on the grid
    train_mask: np.ndarray  # cells used as samples
    relative_error: np.ndarray  # |pred - truth| / truth on held-out cells, NaN elsewhere
    n_train: int
    n_test: int

    @property
    def mean_relative_error(self) -> float:
        return float(np.nanmean(self.relative_error))

    @property
    def median_relative_error(self) -> float:
        return float(np.nanmedian(self.relative_error))


def reconstruct_day(
    image: xr.DataArray,
    kernel: Matern,
    frame: LocalFrame,
    *,
    fraction: float = 0.1,
    noise_std: float = 1e-3,
    seed: int = 0,
    with_std: bool = True,
) -> Reconstruction:
    """Condition a GP on `fraction` of the water cells of image (lat, lon), predict all of them.

    with_std=False skips the predictive std (the costly part: a triangular solve per cell).
    """
    if not 0 < fraction < 1:
        raise InputError(f"fraction must be in (0, 1); got {fraction}")
    values = np.asarray(image.transpose("lat", "lon").values, dtype=float)
    lon2, lat2 = np.meshgrid(image["lon"].values, image["lat"].values)
    gx, gy = frame.to_xy(lon2, lat2)
    water = np.flatnonzero(np.isfinite(values.ravel()))
    rng = np.random.default_rng(seed)
    n_train = max(3, int(round(fraction * len(water))))
    train = rng.choice(water, size=n_train, replace=False)
    train_mask = np.zeros(values.size, dtype=bool)
    train_mask[train] = True
    test = water[~train_mask[water]]
    X = np.column_stack([gx.ravel(), gy.ravel()])
    y = values.ravel()[train] + rng.normal(0.0, noise_std, n_train)
    gp = GPRegressor(kernel, noise_std).fit(X[train], y)
    mean = np.full(values.size, np.nan)
    std = np.full(values.size, np.nan)
    if with_std:
        mean[water], std[water] = gp.predict(X[water], return_std=True)
    else:
        mean[water] = gp.predict(X[water])
    rel = np.full(values.size, np.nan)
    truth = values.ravel()[test]
    rel[test] = np.abs(mean[test] - truth) / truth
    shape = values.shape
    return Reconstruction(
        image=image,
        mean=mean.reshape(shape),
        std=std.reshape(shape),
        train_mask=train_mask.reshape(shape),
        relative_error=rel.reshape(shape),
        n_train=n_train,
        n_test=len(test),
    )


def plot_reconstruction(rec: Reconstruction, out: str | Path, level: float | None = 7.45) -> Path:
    """Four panels: truth, predicted mean, predicted std, relative error on held-out cells."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from ..plots import draw_chlorophyll_map

    fig, axes = plt.subplots(2, 2, figsize=(12, 11), constrained_layout=True)
    truth = rec.image
    finite = truth.values[np.isfinite(truth.values)]
    vmin, vmax = float(np.percentile(finite, 1)), float(np.percentile(finite, 99.5))
    m = draw_chlorophyll_map(axes[0, 0], truth, level=level, vmin=vmin, vmax=vmax)
    axes[0, 0].set_title("truth")
    fig.colorbar(m, ax=axes[0, 0], label="mg m$^{-3}$", shrink=0.8)
    pred = truth.copy(data=rec.mean)
    m = draw_chlorophyll_map(axes[0, 1], pred, level=level, vmin=vmin, vmax=vmax)
    ty, tx = np.nonzero(rec.train_mask)
    axes[0, 1].scatter(truth["lon"].values[tx], truth["lat"].values[ty], s=1, c="red", alpha=0.4, label="samples")
    axes[0, 1].set_title(f"predicted mean ({rec.n_train} samples)")
    fig.colorbar(m, ax=axes[0, 1], label="mg m$^{-3}$", shrink=0.8)
    lon, lat = truth["lon"].values, truth["lat"].values
    # the std spans the noise (at the samples) to the prior's (far from them): a log scale shows both
    sd = rec.std[np.isfinite(rec.std) & (rec.std > 0)]
    sd_lo, sd_hi = (float(np.percentile(sd, 1)), float(np.percentile(sd, 99.5))) if sd.size else (1e-3, 1.0)
    std_norm = LogNorm(vmin=max(sd_lo, 1e-6), vmax=max(sd_hi, sd_lo * 1.01, 2e-6))
    for ax, data, title, cmap, norm, label in (
        (axes[1, 0], rec.std, "predicted std (log scale)", "magma", std_norm, "mg m$^{-3}$"),
        (
            axes[1, 1],
            rec.relative_error,
            f"relative error, held-out (mean {100 * rec.mean_relative_error:.1f} %)",
            "viridis",
            LogNorm(vmin=1e-3, vmax=1.0),
            "|pred - truth| / truth",
        ),
    ):
        mesh = ax.pcolormesh(lon, lat, np.ma.masked_invalid(data), cmap=cmap, norm=norm, shading="nearest")
        ax.set_facecolor("#8c8c8c")
        ax.set_title(title)
        ax.set_xlabel("longitude (deg E)")
        ax.set_ylabel("latitude (deg N)")
        ax.set_aspect(1.0 / np.cos(np.radians(float(np.mean(lat)))))
        fig.colorbar(mesh, ax=ax, label=label, shrink=0.8)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def reconstruct_file(
    data: str | Path,
    day: str,
    kernel_path: str | Path,
    out: str | Path,
    *,
    fraction: float = 0.1,
    noise_std: float = 1e-3,
    bbox: str | None = None,
    seed: int = 0,
) -> Reconstruction:
    """reconstruct_day on one day of a NetCDF file (optionally inside bbox 'W,S,E,N'), the figure written to out."""
    from ..data.fetch import parse_bbox
    from ..data.loader import day_slice, open_chlorophyll
    from ..outputs import check_output_file
    from .training import KernelFit

    check_output_file(out)
    fit = KernelFit.load(kernel_path)
    da = open_chlorophyll(data, bbox=parse_bbox(bbox) if bbox else None)
    image = day_slice(da, day)
    frame = LocalFrame.centred_on(float(da.lon.min()), float(da.lon.max()), float(da.lat.min()), float(da.lat.max()))
    rec = reconstruct_day(image, fit.kernel, frame, fraction=fraction, noise_std=noise_std, seed=seed)
    plot_reconstruction(rec, out)
    return rec
