"""The bloom map (bloomtrack.bloommap): its update time as samples accrue, beside the naive exact GP on every
sample, and its error near the track against the mission day's image, beside the prior's alone.

Two missions on the paper's 300 m map (17 April 2021, the OLCI kernel of the three days before): the paper
mission (configs/paper_mission.toml, to its stop latitude) and the moving front (the same, 6 h, the field
drifting 0.1 m/s to the north-east and the tracker told so).  The map covers the track's box padded by two
length scales, on a 100 m grid; an update conditions the GP on every sample so far (averaged per cell of a
quarter length scale) and predicts mean and standard deviation on every water cell within four length
scales of a sample.  The naive method is the exact GP on the raw samples (GPRegressor, one row per sample):
it is timed on the first 1000 to 4000 samples (20 000 would need a 3.2 GB matrix), and its map compared with
the binned one from the same samples.

Run:  python benchmarks/bloom_map.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from common import DEFAULT_DATA, OLCI_KERNEL, ROOT

MOVING = [
    "limits.max_time_s=21600",
    "environment.field_drift_m_s=0.1",
    "environment.field_drift_bearing_deg=45",
    "estimator.field_drift_m_s=0.1",
    "estimator.field_drift_bearing_deg=45",
]


def best_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def fresh_mapper(logdir: Path, n: int | None):
    """The log's mapper holding only its first n samples (all: None)."""
    from bloomtrack.mission.bloom import mapper_for_log

    mapper, ds, world = mapper_for_log(logdir, DEFAULT_DATA)
    if n is not None:  # emptied, then given the first n
        mapper._sums[:] = 0.0
        mapper.n_samples = 0
        mapper.add(ds["lon"].values[:n], ds["lat"].values[:n], ds["chl_measured"].values[:n])
    return mapper, ds, world


def naive_map(mapper, ds, n: int):
    """The exact GP on the first n raw samples (no binning), on the same cells as the binned update."""
    from scipy.spatial import cKDTree

    from bloomtrack.gp.regression import GPRegressor

    lon, lat, chl = (ds[k].values[:n] for k in ("lon", "lat", "chl_measured"))
    ok = np.isfinite(chl)
    x, y = mapper.frame.to_xy(lon[ok], lat[ok])
    xy = np.column_stack([x, y])
    prior = mapper.prior_field.value(xy)
    resid = chl[ok] - np.where(np.isfinite(prior), prior, mapper._fill)
    gp = GPRegressor(mapper.kernel, mapper.noise_std).fit(xy, resid)
    dist, _ = cKDTree(xy).query(mapper._xy, distance_upper_bound=mapper.reach_m)
    near = np.flatnonzero(np.isfinite(dist) & mapper._water)
    mean = mapper._prior.copy()
    d_mean, _ = gp.predict(mapper._xy[near], return_std=True)
    mean[near] += d_mean
    return mean, near


def one_mission(name: str, overrides: list[str], out: Path, repeats: int) -> None:
    from bloomtrack.mission import load_config, run_pipeline
    from bloomtrack.mission.bloom import error_near_track

    cfg = load_config(ROOT / "configs" / "paper_mission.toml", overrides)
    res = run_pipeline(cfg, out, data_dir=DEFAULT_DATA, kernel=OLCI_KERNEL, report=False)
    logdir = res.mission.logdir
    mapper, ds, world = fresh_mapper(logdir, None)
    n_total = int(np.isfinite(ds["chl_measured"].values).sum())
    print(f"\n{name}: {n_total} samples, map {mapper.shape[1]} x {mapper.shape[0]} cells of 100 m")
    print("  samples   cells   update, mean + std (ms)   mean only (ms)")
    for n in (5000, 10000, 20000, None):
        if n is not None and n > n_total:
            continue
        m, _, _ = fresh_mapper(logdir, n)
        t_full = best_time(lambda m=m: m.update(with_std=True), repeats)
        t_mean = best_time(lambda m=m: m.update(with_std=False), repeats)
        print(
            f"  {m.n_samples:7d} {m.update(with_std=False).n_cells_sampled:7d} "
            f"{t_full * 1e3:15.0f} {t_mean * 1e3:18.0f}"
        )
    print("  naive exact GP on the raw samples, beside the binned map of the same samples:")
    print("  samples   naive (ms)   binned (ms)   ratio   RMS near the track (mg m-3): naive, binned, prior")
    within_m = 2.0 * max(mapper.kernel.lengthscales)
    end_s = float(ds["time"].values[-1])
    for n in (1000, 2000, 4000):
        m, _, _ = fresh_mapper(logdir, n)
        t_naive = best_time(lambda m=m, n=n: naive_map(m, ds, n), 1)
        t_binned = best_time(lambda m=m: m.update(with_std=True), repeats)
        naive_mean, _ = naive_map(m, ds, n)
        binned = m.update()
        lon, lat = ds["lon"].values[:n], ds["lat"].values[:n]
        e_b = error_near_track(binned, world, lon, lat, within_m, end_s)
        e_n = error_near_track(
            replace(binned, mean=naive_mean.reshape(binned.mean.shape)), world, lon, lat, within_m, end_s
        )
        print(
            f"  {n:7d} {t_naive * 1e3:12.0f} {t_binned * 1e3:13.0f} {t_naive / t_binned:7.0f}x   "
            f"{e_n.rms_posterior:.3f}, {e_b.rms_posterior:.3f}, {e_b.rms_prior:.3f}"
        )
    bmap = mapper.update()
    err = error_near_track(bmap, world, ds["lon"].values, ds["lat"].values, within_m, end_s)
    print(
        f"  RMS against the mission day's image{' drifted to the end' if 'environment' in ' '.join(overrides) else ''}"
        f" within {within_m:.0f} m of the track ({err.n_cells} cells): posterior {err.rms_posterior:.3f}, "
        f"prior alone {err.rms_prior:.3f} mg m-3 ({err.rms_posterior / err.rms_prior:.2f} of the prior's)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        one_mission("paper mission", [], Path(tmp) / "paper", args.repeats)
        one_mission("moving front (0.1 m/s NE, known to the tracker)", MOVING, Path(tmp) / "moving", args.repeats)


if __name__ == "__main__":
    main()
