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
from matplotlib.ticker import MaxNLocator  # noqa: E402

from .logschema import BRANCH  # noqa: E402

LAND_GREY = "#8c8c8c"
CLOUD_COLOUR = "#f2f2f2"


def draw_chlorophyll_map(
    ax,
    image: xr.DataArray,
    land_mask: np.ndarray | None = None,
    level: float | None = 7.45,
    vmin: float | None = None,
    vmax: float | None = None,
    front_lines: list[np.ndarray] | None = None,
):
    """Draw one (lat, lon) chlorophyll image on ax; returns the colour mesh (for a colour bar).
    The front at `level`: front_lines (lon/lat polylines, e.g. the world's own level set, which the
    vehicle follows) or else the contour of the grid."""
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
    mesh = ax.pcolormesh(
        lon,
        lat,
        np.ma.masked_invalid(values),
        cmap=cmocean.cm.algae,
        norm=LogNorm(vmin=max(vmin, 1e-3), vmax=max(vmax, vmin * 1.01)),
        shading="nearest",
    )
    if level is not None and front_lines is not None:
        for line in front_lines:
            ax.plot(line[:, 0], line[:, 1], color="black", lw=1.0)
        ax.set_xlim(lon.min(), lon.max())
        ax.set_ylim(lat.min(), lat.max())
    elif level is not None and np.nanmin(values) < level < np.nanmax(values):
        ax.contour(lon, lat, np.ma.masked_invalid(values), levels=[level], colors="black", linewidths=1.0)
    ax.xaxis.set_major_locator(MaxNLocator(5))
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


def plot_chlorophyll_map(
    image: xr.DataArray,
    out: str | Path,
    *,
    land_mask: np.ndarray | None = None,
    level: float | None = 7.45,
    title: str | None = None,
) -> Path:
    """Write a one-panel chlorophyll map with a colour bar in mg m-3 to out (PNG)."""
    fig, ax = plt.subplots(figsize=(7, 7), constrained_layout=True)
    mesh = draw_chlorophyll_map(ax, image, land_mask=land_mask, level=level)
    chlorophyll_colorbar(fig, mesh, ax, shrink=0.8)
    if title is None and "time" in image.coords:
        title = f"chlorophyll-a, {np.datetime_as_string(image['time'].values, unit='D')}"
    ax.set_title(title or "chlorophyll-a")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


# ---------------------------------------------------------------------------------------- missions
def chlorophyll_colorbar(fig, mesh, ax, shrink: float):
    """The chlorophyll colour bar of a log-scaled map, ticked at plain values (0.5, 1, 2, 5, 10, ... mg m-3; on a
    narrow range, a zoom's, every 1-9 of its decades, so that it has at least three ticks)."""
    from matplotlib.ticker import FixedLocator, NullLocator

    bar = fig.colorbar(mesh, ax=ax, label="chlorophyll-a (mg m$^{-3}$)", shrink=shrink)
    lo, hi = mesh.norm.vmin, mesh.norm.vmax
    for ladder in ((1, 2, 5), (1, 2, 3, 4, 5, 6, 7, 8, 9)):
        ticks = [v * 10.0**e for e in range(-3, 4) for v in ladder if lo <= v * 10.0**e <= hi]
        if len(ticks) >= 3:
            break
    bar.ax.yaxis.set_major_locator(FixedLocator(ticks))
    bar.ax.yaxis.set_minor_locator(NullLocator())
    bar.ax.set_yticklabels([f"{t:g}" for t in ticks])
    return bar


def save_figure(fig, out: Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _track(ds):
    return ds["lon"].values, ds["lat"].values


def plot_mission_overview(
    ds: xr.Dataset,
    image: xr.DataArray | None,
    out: Path,
    level: float,
    land_mask: np.ndarray | None = None,
    bbox=None,
    front_lines: list[np.ndarray] | None = None,
    end_front_lines: list[np.ndarray] | None = None,
) -> Path:
    """Field (cmocean algae), front black, trajectory red, start star, end square; for a field that changes
    in time, end_front_lines: the front at the mission's end (dashed)."""
    fig, ax = plt.subplots(figsize=(8, 7), constrained_layout=True)
    lon, lat = _track(ds)
    if image is not None:
        if bbox is not None:
            w, s, e, n = bbox
            keep_lon = (image.lon >= w) & (image.lon <= e)
            keep_lat = (image.lat >= s) & (image.lat <= n)
            land = None if land_mask is None else land_mask[np.ix_(keep_lat.values, keep_lon.values)]
            image = image.isel(lon=keep_lon, lat=keep_lat)
        else:
            land = land_mask
        mesh = draw_chlorophyll_map(ax, image, land_mask=land, level=level, front_lines=front_lines)
        chlorophyll_colorbar(fig, mesh, ax, shrink=0.8)
    draw_front_at_end(ax, end_front_lines or [])
    ax.plot(lon, lat, color="red", lw=1.2, label="AUV trajectory")
    draw_loops_left(ax, ds, lon, lat)
    ax.plot(lon[0], lat[0], marker="*", ms=14, color="red", mec="black", ls="none", label="start")
    ax.plot(lon[-1], lat[-1], marker="s", ms=9, color="red", mec="black", ls="none", label="end")
    _one_legend(ax, loc="upper left")
    t_h = float(ds["time"].values[-1]) / 3600.0 if ds.sizes["obs"] else 0.0
    ax.set_title(f"mission overview: {t_h:.2f} h")
    return save_figure(fig, out)


def draw_loops_left(ax, ds: xr.Dataset, lon: np.ndarray, lat: np.ndarray) -> None:
    """The stretches flown leaving a closed contour (the tree's "leave" branch): orange, a dot where each began."""
    if "branch" not in ds:
        return
    leave = ds["branch"].values == BRANCH.leave
    if not leave.any():
        return
    ax.plot(np.where(leave, lon, np.nan), np.where(leave, lat, np.nan), color="orange", lw=2.4,
            label="leaving a closed contour")  # fmt: skip
    began = np.flatnonzero(leave & ~np.r_[False, leave[:-1]])
    ax.plot(lon[began], lat[began], marker="o", ms=7, color="orange", mec="black", ls="none")


def draw_front_at_end(ax, lines: list[np.ndarray]) -> None:
    """The front at the mission's end (lon/lat polylines) of a field that changes in time: black, dashed."""
    for k, line in enumerate(lines):
        ax.plot(line[:, 0], line[:, 1], color="black", lw=1.0, ls="--", label=None if k else "front at the end")


def _one_legend(ax, loc: str = "lower left", fontsize: int = 8) -> None:
    """One legend with the map's entries (land, cloud, front) and the lines and arrows drawn after it."""
    old = ax.get_legend()
    handles = list(old.legend_handles) if old is not None else []
    labels = [t.get_text() for t in old.get_texts()] if old is not None else []
    h, lab = ax.get_legend_handles_labels()
    ax.legend(handles=handles + h, labels=labels + lab, loc=loc, fontsize=fontsize, framealpha=0.9)


def mission_bbox(
    lon: np.ndarray, lat: np.ndarray, also=None, min_ratio: float = 0.5
) -> tuple[float, float, float, float]:
    """(west, south, east, north) around a track (and the points `also`, e.g. the nearest front), padded,
    no side under min_ratio of the other in metres: a straight track is not drawn as a thin strip."""
    if also is not None and len(also):
        lon = np.concatenate([lon, np.asarray(also)[:, 0]])
        lat = np.concatenate([lat, np.asarray(also)[:, 1]])
    coslat = np.cos(np.radians(float(np.mean(lat))))
    w, e, s, n = float(lon.min()), float(lon.max()), float(lat.min()), float(lat.max())
    width, height = (e - w) * coslat, n - s  # degrees of latitude, comparable
    side = max(width, height, 0.01)
    width, height = max(width, min_ratio * side, 0.01), max(height, min_ratio * side, 0.01)
    cx, cy = (w + e) / 2, (s + n) / 2
    half_lon, half_lat = 0.65 * width / coslat + 0.01, 0.65 * height + 0.005
    return (cx - half_lon, cy - half_lat, cx + half_lon, cy + half_lat)


def _quiver_panel(ax, ds, idx, pairs, image, level, land_mask, unit: bool = True, front_lines=None):
    """Arrows along a stretch of track: unit vectors (unit=True) or lengths relative to the largest.
    Each panel has its own colour bar (its own stretch of the field sets the colour range)."""
    mesh = None
    lon, lat = _track(ds)
    w, s, e, n = mission_bbox(lon[idx], lat[idx], min_ratio=0.6)
    pad_lon, pad_lat = (e - w) / 2, (n - s) / 2
    c_lon, c_lat = (w + e) / 2, (s + n) / 2
    if image is not None:
        sub_lon = (image.lon >= c_lon - pad_lon) & (image.lon <= c_lon + pad_lon)
        sub_lat = (image.lat >= c_lat - pad_lat) & (image.lat <= c_lat + pad_lat)
        if int(sub_lon.sum()) > 1 and int(sub_lat.sum()) > 1:
            land = None if land_mask is None else land_mask[np.ix_(sub_lat.values, sub_lon.values)]
            mesh = draw_chlorophyll_map(
                ax, image.isel(lon=sub_lon, lat=sub_lat), land_mask=land, level=level, front_lines=front_lines
            )
    ax.plot(lon[idx], lat[idx], color="red", lw=1.0)
    step = max(1, len(idx) // 25)
    q = idx[::step]
    scale_lat = np.cos(np.radians(c_lat))
    mags = np.concatenate([np.hypot(ux[q], uy[q]) for ux, uy, _, _ in pairs])
    biggest = float(np.max(mags[np.isfinite(mags)])) if not unit and np.isfinite(mags).any() else 1.0
    for ux, uy, colour, label in pairs:
        u, v = ux[q], uy[q]
        norm = np.hypot(u, v) if unit else np.full(len(q), biggest)
        norm[norm == 0] = np.nan
        ax.quiver(lon[q], lat[q], u / norm / scale_lat, v / norm, color=colour, scale=25, width=0.004, label=label)
    ax.set_xlim(c_lon - pad_lon, c_lon + pad_lon)
    ax.set_ylim(c_lat - pad_lat, c_lat + pad_lat)
    _one_legend(ax, fontsize=7)
    if mesh is not None:
        chlorophyll_colorbar(ax.figure, mesh, ax, shrink=0.7)
    return mesh


def plot_mission_zooms(
    ds: xr.Dataset, image, out: Path, level: float, land_mask=None, minutes: float = 30.0, front_lines=None
) -> Path:
    """Zoomed maps of a tracking stretch: true vs estimated gradient arrows; seek and follow arrows."""
    tracking = np.flatnonzero(ds["phase"].values == 1)
    if tracking.size == 0:
        tracking = np.arange(ds.sizes["obs"])
    dt = float(np.median(np.diff(ds["time"].values))) if ds.sizes["obs"] > 1 else 1.0
    span = max(2, int(minutes * 60 / dt))
    mid = tracking[len(tracking) // 2]
    idx = np.arange(max(tracking[0], mid - span // 2), min(tracking[-1] + 1, mid + span // 2))
    fig, axes = plt.subplots(1, 2, figsize=(13, 6), constrained_layout=True)
    v = lambda n: ds[n].values  # noqa: E731
    t = ds["time"].values
    when = f"t = {t[idx[0]] / 3600.0:.2f} - {t[idx[-1]] / 3600.0:.2f} h"
    _quiver_panel(
        axes[0],
        ds,
        idx,
        [
            (v("grad_true_x"), v("grad_true_y"), "black", "true gradient (world's derivative)"),
            (v("grad_est_x"), v("grad_est_y"), "orange", "estimated gradient"),
        ],
        image,
        level,
        land_mask,
        front_lines=front_lines,
    )
    axes[0].set_title(f"gradient: true vs estimated ({when})")
    _quiver_panel(
        axes[1],
        ds,
        idx,
        [(v("seek_x"), v("seek_y"), "blue", "seek"), (v("follow_x"), v("follow_y"), "magenta", "follow")],
        image,
        level,
        land_mask,
        unit=False,
        front_lines=front_lines,
    )
    axes[1].set_title(f"control law: seek and follow, to scale ({when})")
    return save_figure(fig, out)


def plot_mission_timeseries(ds: xr.Dataset, out: Path, level: float) -> Path:
    """Chlorophyll vs reference; gradient angle estimated vs true; seek and follow magnitudes."""
    t_h = ds["time"].values / 3600.0
    fig, axes = plt.subplots(3, 1, figsize=(11, 10), sharex=True, constrained_layout=True)
    ax = axes[0]
    ax.plot(t_h, ds["chl_measured"].values, color="0.6", lw=0.6, label="measured")
    ax.plot(t_h, ds["chl_filtered"].values, color="green", lw=0.8, label="filtered")
    ax.plot(t_h, ds["chl_true"].values, color="black", lw=0.8, label="true")
    ax.axhline(level, color="red", lw=1.0, ls="--", label=f"reference {level:g}")
    tv = ds["chl_true"].values  # the whole mission: the approach to the front too, not only the tracking
    tv = tv[np.isfinite(tv)]
    if tv.size:
        lo, hi = np.percentile(tv, [0.5, 99.5])
        ax.set_ylim(min(lo, level - 0.2), max(hi, level + 0.2))
    ax.set_ylabel("chlorophyll-a (mg m$^{-3}$)")
    ax.legend(fontsize=8, ncol=4)
    ax = axes[1]
    ang = lambda x, y: np.degrees(np.arctan2(ds[y].values, ds[x].values))  # noqa: E731
    ax.plot(t_h, ang("grad_true_x", "grad_true_y"), ".", ms=1, color="black", label="true (world's derivative)")
    if "grad_paper_x" in ds:
        label = "true (paper's: nodes' central differences)"
        ax.plot(t_h, ang("grad_paper_x", "grad_paper_y"), ".", ms=1, color="tab:red", label=label)
    ax.plot(t_h, ang("grad_est_x", "grad_est_y"), ".", ms=1, color="orange", label="estimated")
    ax.set_ylabel("gradient direction (deg from east)")
    ax.set_ylim(-180, 180)
    ax.legend(fontsize=8, markerscale=8)
    ax = axes[2]
    ax.plot(t_h, np.hypot(ds["seek_x"].values, ds["seek_y"].values), lw=0.7, color="blue", label="|seek|")
    ax.plot(t_h, np.hypot(ds["follow_x"].values, ds["follow_y"].values), lw=0.7, color="magenta", label="|follow|")
    ax.set_yscale("log")
    ax.set_ylabel("|seek|, |follow| (1: the law's unit-free components)")
    ax.set_xlabel("time (h)")
    ax.legend(fontsize=8)
    return save_figure(fig, out)


def plot_branch_timeline(ds: xr.Dataset, branches: dict, events: list[dict], out: Path) -> Path:
    """The behaviour tree's active branch over time, with the first of each kind of logged event."""
    t_h = ds["time"].values / 3600.0
    br = ds["branch"].values
    fig, ax = plt.subplots(figsize=(11, 3.2), constrained_layout=True)
    colours = {"plan": "tab:blue", "track": "tab:green", "leave": "tab:orange", "abort": "tab:red", "end": "0.3"}
    for name, code in branches.items():
        sel = br == code
        if sel.any():
            ax.scatter(t_h[sel], np.full(sel.sum(), code), s=4, marker="|", color=colours.get(name, "k"), label=name)
    seen = set()
    t_all = ds["time"].values
    for ev in events:
        if ev["code"] in seen or not len(t_all):
            continue
        seen.add(ev["code"])
        k = min(int(np.searchsorted(t_all, ev["t"])), len(t_all) - 1)
        ax.annotate(
            ev["text"],
            (ev["t"] / 3600.0, br[k]),
            xytext=(0, 12),
            textcoords="offset points",
            fontsize=7,
            rotation=20,
            color="tab:red",
        )
    ax.set_yticks(list(branches.values()), list(branches.keys()))
    ax.set_xlabel("time (h)")
    ax.set_title("behaviour tree: active branch")
    return save_figure(fig, out)


# ------------------------------------------------------------------------------------------- bloom map
def plot_bloom_map(bloom: xr.Dataset, track_lon, track_lat, out: Path, level: float | None = None) -> Path:
    """The bloom map (bloomtrack.bloommap's CF dataset) in three panels: the posterior with its delta_ref
    contour beside the prior's, its standard deviation, and posterior minus prior, each with the track."""
    post, std, prior = (bloom[k] for k in ("chl_posterior", "chl_posterior_std", "chl_prior"))
    level = bloom.attrs.get("delta_ref", level)
    lon, lat = bloom["lon"].values, bloom["lat"].values
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.5), constrained_layout=True)
    ax = axes[0]
    mesh = draw_chlorophyll_map(ax, post, level=None)
    chlorophyll_colorbar(fig, mesh, ax, shrink=0.8)
    if level is not None:
        for values, colour, style in ((post.values, "red", "-"), (prior.values, "black", "--")):
            if np.nanmin(values) < level < np.nanmax(values):
                ax.contour(lon, lat, values, levels=[level], colors=colour, linewidths=1.2, linestyles=style)
        ax.plot([], [], color="red", label=f"{level:g} mg m$^{{-3}}$, posterior")
        ax.plot([], [], color="black", ls="--", label="the same, prior")
    ax.set_title("posterior mean chlorophyll-a")
    s = axes[1].pcolormesh(lon, lat, np.ma.masked_invalid(std.values), cmap="magma_r", shading="nearest")
    fig.colorbar(s, ax=axes[1], label="posterior std (mg m$^{-3}$)", shrink=0.8)
    axes[1].set_title("what the vehicle is unsure of")
    diff = post.values - prior.values
    lim = float(np.nanpercentile(np.abs(diff), 99.5)) if np.isfinite(diff).any() else 1.0
    d = axes[2].pcolormesh(lon, lat, np.ma.masked_invalid(diff), cmap="RdBu_r", vmin=-lim, vmax=lim, shading="nearest")
    fig.colorbar(d, ax=axes[2], label="posterior - prior (mg m$^{-3}$)", shrink=0.8)
    axes[2].set_title("what the samples changed")
    for ax in axes:
        ax.plot(track_lon, track_lat, color="tab:cyan", lw=0.8, label="AUV track")
        ax.set_xlim(lon[0], lon[-1])
        ax.set_ylim(lat[0], lat[-1])
        ax.set_xlabel("longitude (deg E)")
        ax.set_aspect(1.0 / np.cos(np.deg2rad(np.mean(lat))))
    axes[0].set_ylabel("latitude (deg N)")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"bloom map: the previous days' mean conditioned on {bloom.attrs.get('n_samples', '?')} samples")
    return save_figure(fig, out)
