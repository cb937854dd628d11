"""A fleet's measures (mission.fleet): the front length its tracks covered and its share, the pooled tracking
and gradient errors, the minimum separation, and its figure."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .config import MissionConfig

COVER_M = 500.0  # a front point within this of some vehicle's track is covered


def front_coverage(xy: np.ndarray, t: np.ndarray, world, level: float) -> tuple[float, float]:
    """(front length within COVER_M of some track point, front length within the tracks' bounding box + 2 km),
    in metres.  The front is the level set of the world's field, densified to 25 m.  In a drifting world
    (`drifts`: a steady drift, a tide, a current) the track points are taken into the water's
    frame of t = 0 and compared with that front, so a vehicle that stays on a moving front covers it; a
    world whose images change in time (and no drift) gives the front of the tracks' middle time."""
    from scipy.spatial import cKDTree

    from ..field import densified

    xy, t = np.asarray(xy, dtype=float), np.asarray(t, dtype=float)
    if world.drifts:
        xy, front_world = world.lagrangian(xy, t), world.base
    elif world.changes_in_time:
        front_world = world.copy()
        front_world.set_time(0.5 * (float(t.min()) + float(t.max())))
    else:
        front_world = world
    dense = [densified(line.xy, 25.0) for line in front_world.front(level) if len(line.xy) >= 2]
    if not dense:
        return 0.0, 0.0
    pts = np.vstack([0.5 * (d[1:] + d[:-1]) for d in dense])  # the 25-m pieces' midpoints and lengths
    seg = np.concatenate([np.hypot(*np.diff(d, axis=0).T) for d in dense])
    lo, hi = xy.min(axis=0) - 2000.0, xy.max(axis=0) + 2000.0
    region = np.all((pts >= lo) & (pts <= hi), axis=1)
    covered = cKDTree(xy).query(pts[region], distance_upper_bound=COVER_M)[0] <= COVER_M
    return float(seg[region][covered].sum()), float(seg[region].sum())


def fleet_metrics(logdirs: list[Path], world, level: float) -> dict:
    """Per-vehicle metrics; the front length within COVER_M of some track (front_coverage: in the water's
    frame for a drifting world), per hour and as a share of the front within the tracks' region (their
    bounding box + 2 km); the smallest distance between two vehicles at the same time."""
    from ..metrics import compute_metrics
    from ..missionlog import read_log

    logs = [read_log(d) for d in logdirs]
    per = [compute_metrics(ds) for ds in logs]
    tracks = np.vstack([np.column_stack([ds["x"].values, ds["y"].values]) for ds in logs])
    times = np.concatenate([ds["time"].values for ds in logs])
    hours = max(float(ds["time"].values[-1]) for ds in logs) / 3600.0
    covered_m, region_m = front_coverage(tracks, times, world, level)
    sep = math.inf
    for a in range(len(logs)):
        for b in range(a + 1, len(logs)):
            n = min(logs[a].sizes["obs"], logs[b].sizes["obs"])
            d = np.hypot(
                logs[a]["x"].values[:n] - logs[b]["x"].values[:n], logs[a]["y"].values[:n] - logs[b]["y"].values[:n]
            )
            sep = min(sep, float(d.min()))
    grad = np.concatenate([_grad_errors(ds) for ds in logs])
    n_track = np.array([m.get("tracking_steps") or 0 for m in per], dtype=float)
    rms = np.array([m.get("tracking_rms") if m.get("tracking_rms") is not None else np.nan for m in per], dtype=float)
    ok = (n_track > 0) & np.isfinite(rms)
    return {
        "vehicles": len(logs),
        "vehicle_hours": float(sum(float(ds["time"].values[-1]) for ds in logs) / 3600.0),
        "front_covered_m": covered_m,
        "front_covered_m_per_h": covered_m / hours if hours > 0 else math.nan,
        "front_share_covered": covered_m / region_m if region_m > 0 else math.nan,
        "min_separation_m": sep if len(logs) > 1 else None,
        "gradient_median_rad": float(np.median(grad)) if grad.size else None,
        # every vehicle's tracking steps together (the RMS of all of them)
        "tracking_rms": float(np.sqrt(np.sum(n_track[ok] * rms[ok] ** 2) / n_track[ok].sum())) if ok.any() else None,
        "tracking_steps": int(n_track.sum()),
        "reached_front": [bool(m.get("reached_front")) for m in per],
        "per_vehicle": per,
    }


def _grad_errors(ds) -> np.ndarray:
    from ..logschema import PHASE
    from ..metrics import angle_between

    track = ds["phase"].values == PHASE.track
    est = np.column_stack([ds["grad_est_x"].values, ds["grad_est_y"].values])[track]
    true = np.column_stack([ds["grad_true_x"].values, ds["grad_true_y"].values])[track]
    e = angle_between(est, true)
    return e[np.isfinite(e)]


def plot_fleet(logdirs: list[Path], world, cfg: MissionConfig, out: Path) -> Path:
    """The mission day's field and front with every vehicle's track (and, for a front that moves, the front
    at the mission's end, dashed)."""
    import matplotlib.pyplot as plt

    from ..data.loader import day_slice, open_chlorophyll
    from ..missionlog import read_log
    from ..plots import draw_chlorophyll_map, draw_front_at_end, mission_bbox, save_figure

    base = world.base
    logs = [read_log(d) for d in logdirs]
    lon = np.concatenate([ds["lon"].values for ds in logs])
    lat = np.concatenate([ds["lat"].values for ds in logs])
    w, s, e, n = mission_bbox(lon, lat)
    da = open_chlorophyll(base.attrs.get("source_file")) if base.attrs.get("source_file") else None
    fig, ax = plt.subplots(figsize=(8, 7), constrained_layout=True)
    if da is not None:
        image = day_slice(da, cfg.data.day) if cfg.data.day else da.isel(time=-1)
        image = image.sel(lon=slice(w, e), lat=slice(s, n))
        lines = [line.lonlat for line in base.front(cfg.control.delta_ref)]
        mesh = draw_chlorophyll_map(ax, image, level=cfg.control.delta_ref, front_lines=lines)
        fig.colorbar(mesh, ax=ax, label="chlorophyll-a (mg m$^{-3}$)", shrink=0.8)
        ax.set_xlim(w, e)
        ax.set_ylim(s, n)
    if world.changes_in_time:  # a front that moves: where it is at the mission's end (dashed)
        end = world.copy()
        end.set_time(max(float(ds["time"].values[-1]) for ds in logs if ds.sizes["obs"]))
        draw_front_at_end(ax, [line.lonlat for line in end.front(cfg.control.delta_ref)])
    colours = plt.cm.tab10.colors
    for k, ds in enumerate(logs):
        c = colours[k % len(colours)]
        ax.plot(ds["lon"].values, ds["lat"].values, color=c, lw=1.2, label=f"vehicle {k}")
        ax.plot(ds["lon"].values[0], ds["lat"].values[0], marker="*", ms=12, color=c, mec="black", ls="none")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"fleet of {len(logs)}: tracks (start: star)")
    return save_figure(fig, out)
