"""The simulated field trial (configs/field_trial.toml) over seeds: gradient error, share below 90 deg, overshoot.

Each seed is one 11-minute trial off Djuro (SAM-like AUV at 0.1 m/s, 1 m GPS noise, the 17 April 2021 300 m
map shrunk 100 times), with the kernel of the three 300 m days before (configs/kernels).  Per seed: the
median gradient angle error while tracking, the share of tracking steps below 90 deg, and the largest
distance from the front while tracking (the overshoot), and how far the vehicle got from where it met the
front (the net displacement: along the front when it tracks, small when it circles one place); then the
summary over seeds, against the issue's targets (median <= 0.35 rad, >= 99 % below 90 deg, overshoot <= 10 m).
The gradient figures are against the world's truth (the exact derivative of its C1 surface); the share below
90 deg is also given against the paper's reference code's truth: the grid's central differences at the
nodes, bilinearly interpolated (the two agree at the nodes; on this map they part within a cell).

Run:  python benchmarks/field_trial.py [--seeds 10] [--data-dir ../shared/data/cmems_pori_2021-04]
      [--set trial.sensor_position=actual] [--set vehicle.kind=kinematic]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from common import DEFAULT_DATA, OLCI_KERNEL, ROOT


def reference_gradient(world, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The reference code's true gradient at points of a trial world (mg m-3 per m, east and north): the
    map's central differences at the four nodes around each point (the exact derivative there), weighted
    bilinearly, scaled and chained to metres as ScaledMapWorld.gradient does."""
    from bloomtrack.geo import lonlat_jacobian

    grid = world.map
    mlon, mlat = world.real_to_map(*world.frame.to_lonlat(x, y))
    fi = np.interp(mlon, grid.lon, np.arange(grid.lon.size))
    fj = np.interp(mlat, grid.lat, np.arange(grid.lat.size))
    i0 = np.minimum(np.floor(fi).astype(int), grid.lon.size - 2)
    j0 = np.minimum(np.floor(fj).astype(int), grid.lat.size - 2)
    a, b = fi - i0, fj - j0
    d_lon, d_lat = np.zeros(len(x)), np.zeros(len(x))
    for di, dj, w in ((0, 0, (1 - a) * (1 - b)), (1, 0, a * (1 - b)), (0, 1, (1 - a) * b), (1, 1, a * b)):
        nlon, nlat = grid.lon[i0 + di], grid.lat[j0 + dj]
        g_lon, g_lat, _ = grid.gradient_lonlat(np.column_stack(grid.frame.to_xy(nlon, nlat)), (nlon, nlat))
        d_lon, d_lat = d_lon + w * g_lon, d_lat + w * g_lat
    d_lon, d_lat = d_lon * world.scale, d_lat * world.scale
    dlon_dx, dlon_dy, dlat_dx, dlat_dy = lonlat_jacobian(world.frame, x, y)
    return np.column_stack([d_lon * dlon_dx + d_lat * dlat_dx, d_lon * dlon_dy + d_lat * dlat_dy])


def one_trial(cfg, data_dir: Path, world, out: Path) -> tuple[float, float, float, float, float]:
    """(gradient median rad, share below 90 deg, front distance max m, net displacement m, share below 90 deg
    against the reference code's truth) while tracking."""
    from bloomtrack.metrics import angle_between, compute_metrics
    from bloomtrack.mission import run_pipeline
    from bloomtrack.mission.simulate import senses_at_navigation
    from bloomtrack.missionlog import read_log

    res = run_pipeline(cfg, out, data_dir=data_dir, world=world, kernel=OLCI_KERNEL, report=False)
    ds = read_log(res.mission.logdir)
    m = compute_metrics(ds)
    tracking = (ds["time"].values >= m["time_to_front_s"]) & np.isfinite(ds["grad_est_x"].values)
    est = np.column_stack([ds["grad_est_x"].values, ds["grad_est_y"].values])[tracking]
    true = np.column_stack([ds["grad_true_x"].values, ds["grad_true_y"].values])[tracking]
    angle = angle_between(est, true)
    below = float(np.mean(angle[np.isfinite(angle)] < np.pi / 2))
    x, y = ds["x"].values[tracking], ds["y"].values[tracking]
    # where the sensor read (trial.sensor_position): the navigation position, or the vehicle's
    at = ("nav_x", "nav_y") if senses_at_navigation(cfg) else ("x", "y")
    ref = reference_gradient(world, ds[at[0]].values[tracking], ds[at[1]].values[tracking])
    angle_ref = angle_between(est, ref)
    below_ref = float(np.mean(angle_ref[np.isfinite(angle_ref)] < np.pi / 2))
    net = float(np.hypot(x[-1] - x[0], y[-1] - y[0]))
    return m["gradient_median_rad"], below, m["front_distance_max_m"], net, below_ref


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    args = ap.parse_args()
    from bloomtrack.mission import load_config, load_world

    base = load_config(ROOT / "configs" / "field_trial.toml", args.set)
    world = load_world(base, args.data_dir)
    print(f"field trial, {args.seeds} seeds; {' '.join(args.set) or 'configs/field_trial.toml as it is'}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            cfg = base.set({"run.seed": seed}, "benchmark")
            rows.append(one_trial(cfg, args.data_dir, world, Path(tmp) / f"seed{seed}"))
            med, below, over, net, below_ref = rows[-1]
            print(
                f"  seed {seed}: gradient median {med:.3f} rad, below 90 deg {below:.1%} (reference truth "
                f"{below_ref:.1%}), overshoot {over:.1f} m, net displacement {net:.1f} m"
            )
    a = np.array(rows)
    print(
        f"gradient median {np.median(a[:, 0]):.3f} rad over seeds (range {a[:, 0].min():.3f}-{a[:, 0].max():.3f};"
        f" <= 0.35 in {int(np.sum(a[:, 0] <= 0.35))} of {len(a)})"
    )
    print(f"below 90 deg {np.median(a[:, 1]):.1%} (range {a[:, 1].min():.1%}-{a[:, 1].max():.1%})")
    print(
        f"below 90 deg against the reference code's truth (central differences, bilinearly interpolated) "
        f"{np.median(a[:, 4]):.1%} (range {a[:, 4].min():.1%}-{a[:, 4].max():.1%})"
    )
    print(
        f"overshoot {np.median(a[:, 2]):.1f} m (range {a[:, 2].min():.1f}-{a[:, 2].max():.1f};"
        f" <= 10 m in {int(np.sum(a[:, 2] <= 10.0))} of {len(a)})"
    )
    print(f"net displacement while tracking {np.median(a[:, 3]):.1f} m (range {a[:, 3].min():.1f}-{a[:, 3].max():.1f})")


if __name__ == "__main__":
    main()
