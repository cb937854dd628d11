"""Figures: chlorophyll maps in the paper's style (cmocean algae, land grey, front black)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import cmocean  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402
from matplotlib.colors import ListedColormap, LogNorm  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

LAND_GREY = "#8c8c8c"
CLOUD_COLOUR = "#f2f2f2"


def draw_chlorophyll_map(ax, image: xr.DataArray, land_mask: np.ndarray | None = None,
                         level: float | None = 7.45, vmin: float | None = None, vmax: float | None = None):
    """Draw one (lat, lon) chlorophyll image on ax; returns the colour mesh (for a colour bar)."""
    values = np.asarray(image.transpose("lat", "lon").values, dtype=float)
    lon, lat = image["lon"].values, image["lat"].values
    finite = values[np.isfinite(values) & (values > 0)]
    vmin = vmin if vmin is not None else (float(np.nanpercentile(finite, 1)) if finite.size else 0.1)
    vmax = vmax if vmax is not None else (float(np.nanpercentile(finite, 99.5)) if finite.size else 10.0)
    invalid = ~np.isfinite(values)
    land = land_mask if land_mask is not None else invalid
    cloud = invalid & ~land
    ax.set_facecolor("white")
    if cloud.any():
        ax.pcolormesh(lon, lat, np.where(cloud, 1.0, np.nan), cmap=ListedColormap([CLOUD_COLOUR]), shading="nearest")
    ax.pcolormesh(lon, lat, np.where(land, 1.0, np.nan), cmap=ListedColormap([LAND_GREY]), shading="nearest")
    mesh = ax.pcolormesh(lon, lat, np.ma.masked_invalid(values), cmap=cmocean.cm.algae,
                         norm=LogNorm(vmin=max(vmin, 1e-3), vmax=max(vmax, vmin * 1.01)), shading="nearest")
    if level is not None and np.nanmin(values) < level < np.nanmax(values):
        ax.contour(lon, lat, np.ma.masked_invalid(values), levels=[level], colors="black", linewidths=1.0)
    ax.set_xlabel("longitude (deg E)")
    ax.set_ylabel("latitude (deg N)")
    ax.set_aspect(1.0 / np.cos(np.radians(float(np.mean(lat)))))
    handles = [Patch(color=LAND_GREY, label="land")]
    if cloud.any():
        handles.append(Patch(facecolor=CLOUD_COLOUR, edgecolor="0.6", label="cloud / no data"))
    if level is not None:
        handles.append(plt.Line2D([], [], color="black", label=f"front {level:g} mg m$^{{-3}}$"))
    ax.legend(handles=handles, loc="lower left", fontsize=8, framealpha=0.9)
    return mesh


def plot_chlorophyll_map(image: xr.DataArray, out: str | Path, *, land_mask: np.ndarray | None = None,
                         level: float | None = 7.45, title: str | None = None) -> Path:
    """Write a one-panel chlorophyll map with a colour bar in mg m-3 to out (PNG)."""
    fig, ax = plt.subplots(figsize=(7, 7), constrained_layout=True)
    mesh = draw_chlorophyll_map(ax, image, land_mask=land_mask, level=level)
    fig.colorbar(mesh, ax=ax, label="chlorophyll-a (mg m$^{-3}$)", shrink=0.8)
    if title is None and "time" in image.coords:
        title = f"chlorophyll-a, {np.datetime_as_string(image['time'].values, unit='D')}"
    ax.set_title(title or "chlorophyll-a")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
