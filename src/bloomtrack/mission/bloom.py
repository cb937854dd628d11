"""A mission log's bloom map: the previous days' mean conditioned on the log's samples (bloomtrack.bloommap),
and how far it and the prior alone are from the mission day's image near the track.

A field trial's (trial.enabled) is built on the map, where its virtual bloom is: each sample placed where the
virtual sensor read the map (the trial's coordinate chain, trial.ScaledMapWorld.real_to_map), the kernel of
the log (at the trial's scale) scaled back to the map's metres; the figure draws the track there too."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bloommap import BloomMap, BloomMapper, track_bounds
from ..gp.kernels import Matern
from ..missionlog import log_meta, read_log
from ..moving import drift_of
from .config import MissionConfigError, from_log_dict
from .worlds import load_world, prior_mean


@dataclass(frozen=True)
class BloomMapError:
    """RMS (mg m-3) of the posterior and of the prior alone against the truth, over the water cells with a
    truth value within within_m of the track."""

    rms_posterior: float
    rms_prior: float
    n_cells: int
    within_m: float


def mapper_for_log(
    logdir: str | Path, data_dir: Path | None = None, spacing_m: float = 100.0, margin_lengthscales: float = 2.0
):
    """(BloomMapper with the log's samples added, the log dataset, the truth (the world; a field trial's map), the
    samples' lon and lat on that map): the map covers the track's box padded by margin_lengthscales of the
    kernel."""
    ds = read_log(logdir)
    meta = log_meta(ds)
    cfg = from_log_dict(meta.get("config", {}), f"{logdir}: meta.json config")
    k = meta.get("kernel") or {}
    if "variance" not in k or "lengthscales_m" not in k:
        raise MissionConfigError(
            f"{logdir}: meta.json kernel: a bloom map needs the mission's kernel (variance, lengthscales_m)"
        )
    kernel = Matern(float(k["variance"]), tuple(k["lengthscales_m"]))
    world = load_world(cfg, data_dir)
    lon, lat, t_s = ds["lon"].values, ds["lat"].values, ds["time"].values
    truth = world
    if cfg.trial.enabled:  # on the map: where the virtual sensor read it, the kernel back at the map's scale
        from .simulate import senses_at_navigation

        xy = ("nav_x", "nav_y") if senses_at_navigation(cfg) else ("x", "y")
        lon, lat = world.real_to_map(*world.frame.to_lonlat(ds[xy[0]].values, ds[xy[1]].values))
        rx, ry = world.metres_ratio()  # metres at sea per map metre
        kernel = Matern(kernel.variance, (kernel.lengthscales[0] / rx, kernel.lengthscales[1] / ry))
        truth = world.source_map
    prior = prior_mean(cfg, data_dir, world)
    if prior is None:
        raise MissionConfigError(
            f"{cfg.data.world}: time: no day before data.day {cfg.data.day}: "
            "a bloom map needs the previous days as its prior"
        )
    bounds = track_bounds(lon, lat, margin_lengthscales * max(kernel.lengthscales), prior.frame)
    # the drift the vehicle was told of (estimator.field_drift_*): samples and prior carried to the log's end
    drift = drift_of(cfg.estimator)
    end_s = float(t_s[-1]) if t_s.size else 0.0
    prior_shift = (0.0, 0.0) if drift is None else tuple(drift.displacement(np.array([end_s]))[0])
    land = world.source_map
    mapper = BloomMapper(prior, kernel, cfg.sensor.noise_std, bounds, spacing_m, land=land, prior_shift_m=prior_shift)
    shift = None if drift is None else drift.displacement(np.full(t_s.size, end_s)) - drift.displacement(t_s)
    mapper.add(lon, lat, ds["chl_measured"].values, shift_m=shift)
    return mapper, ds, truth, lon, lat


def error_near_track(
    bmap: BloomMap, truth, track_lon, track_lat, within_m: float, time_s: float = 0.0
) -> BloomMapError:
    """The posterior's and the prior's RMS against truth (a Field, or a moving world at time_s) on the cells
    within within_m of the track."""
    from scipy.spatial import cKDTree

    frame = truth.frame
    lon2, lat2 = np.meshgrid(bmap.lon, bmap.lat)
    gx, gy = frame.to_xy(lon2.ravel(), lat2.ravel())
    ok = np.isfinite(track_lon) & np.isfinite(track_lat)
    tx, ty = frame.to_xy(np.asarray(track_lon)[ok], np.asarray(track_lat)[ok])
    dist, _ = cKDTree(np.column_stack([tx, ty])).query(np.column_stack([gx, gy]), distance_upper_bound=within_m)
    xy = np.column_stack([gx, gy])
    true = truth.value_at_times(xy, np.full(len(xy), float(time_s)))  # a moving field: as it is at time_s
    post, prior = bmap.mean.ravel(), bmap.prior.ravel()
    use = np.isfinite(dist) & np.isfinite(true) & np.isfinite(post) & np.isfinite(prior)
    if not use.any():
        return BloomMapError(float("nan"), float("nan"), 0, within_m)
    rms = lambda v: float(np.sqrt(np.mean((v[use] - true[use]) ** 2)))  # noqa: E731
    return BloomMapError(rms(post), rms(prior), int(use.sum()), within_m)


@dataclass(frozen=True)
class WrittenBloomMap:
    """What write_bloom_map wrote and measured."""

    bloom_map: BloomMap
    netcdf: Path
    figure: Path
    error: BloomMapError
    update_s: float  # the GP update's wall time
    bin_m: float  # the pseudo-samples' cell size


def write_bloom_map(
    logdir: str | Path, netcdf: str | Path, data_dir: Path | None = None, spacing_m: float = 100.0
) -> WrittenBloomMap:
    """A log's bloom map written as CF NetCDF (netcdf) and its figure beside it (.png), with its RMS and the
    prior's against the mission day's image within two length scales of the track."""
    import time

    from ..plots import plot_bloom_map

    mapper, ds, truth, lon, lat = mapper_for_log(logdir, data_dir, spacing_m)
    t0 = time.perf_counter()
    bmap = mapper.update()
    update_s = time.perf_counter() - t0
    level = float(ds.attrs.get("delta_ref", np.nan))
    level = level if np.isfinite(level) else None  # the log's delta_ref (its contour), if it has one
    path = bmap.write(netcdf, level)
    figure = plot_bloom_map(bmap.to_dataset(level), lon, lat, path.with_suffix(".png"))
    within_m = 2.0 * max(mapper.kernel.lengthscales)
    err = error_near_track(bmap, truth, lon, lat, within_m, float(ds["time"].values[-1]))
    return WrittenBloomMap(bmap, path, figure, err, update_s, mapper.bin_m)
