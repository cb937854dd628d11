"""The simulated field trial (configs/field_trial.toml) over seeds, under both truths, beside the paper's sea figures.

Each seed is one 11-minute trial off Djuro (SAM-like AUV at 0.1 m/s, 1 m GPS noise, the 17 April 2021 300 m
map shrunk 100 times, read with the paper's linear look-up: trial.sensor_interpolation), with the kernel of
the three 300 m days before (configs/kernels).  Per seed, while tracking: the median gradient angle error and
the share of steps below 90 deg under each truth, the largest distance from the front (the overshoot), and how
far the vehicle got from where it met the front (net displacement: along the front when it tracks, small when
it circles one place).  Two truths (metrics.py): the world's (the exact derivative of the surface the sensor
reads) and the paper's (its figures' direction: the map nodes' central differences, normalised and bilinearly
blended, bloomtrack.field.PaperTruth).  Then a table per truth over the seeds, against the issue's targets
(median <= 0.35 rad, >= 99 % below 90 deg, overshoot <= 10 m) and what the paper reports at sea.

Run:  python benchmarks/field_trial.py [--seeds 10] [--data-dir DIR] [--set trial.sensor_interpolation=smooth]
      [--set trial.sensor_position=actual] [--set vehicle.kind=kinematic]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from common import DEFAULT_DATA, OLCI_KERNEL, ROOT

TRUTHS = {
    "world": ("gradient_median_rad", "gradient_below_90deg"),
    "paper": ("gradient_paper_median_rad", "gradient_paper_below_90deg"),
}


def one_trial(cfg, data_dir: Path, world, out: Path) -> dict:
    """The trial's metrics (metrics.compute_metrics) and its net displacement while tracking."""
    from bloomtrack.logschema import PHASE
    from bloomtrack.metrics import compute_metrics
    from bloomtrack.mission import run_pipeline
    from bloomtrack.missionlog import read_log

    res = run_pipeline(cfg, out, data_dir=data_dir, world=world, kernel=OLCI_KERNEL, report=False)
    ds = read_log(res.mission.logdir)
    m = compute_metrics(ds)
    on = ds["phase"].values == PHASE.track
    x, y = ds["x"].values[on], ds["y"].values[on]
    m["net_displacement_m"] = float(np.hypot(x[-1] - x[0], y[-1] - y[0])) if on.any() else float("nan")
    return m


def summary(rows: list[dict], key: str) -> tuple[float, float, float]:
    a = np.array([r[key] for r in rows], dtype=float)
    return float(np.median(a)), float(np.min(a)), float(np.max(a))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    args = ap.parse_args()
    from bloomtrack.mission import load_config, load_world

    base = load_config(ROOT / "configs" / "field_trial.toml", args.set)
    world = load_world(base, args.data_dir)
    print(
        f"field trial, {args.seeds} seeds; {' '.join(args.set) or 'configs/field_trial.toml as it is'} "
        f"(look-up: {base.trial.sensor_interpolation}, sensor at: {base.trial.sensor_position})"
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            m = one_trial(base.set({"run.seed": seed}, "benchmark"), args.data_dir, world, Path(tmp) / f"s{seed}")
            rows.append(m)
            print(
                f"  seed {seed}: gradient median {m['gradient_median_rad']:.3f} rad (world's truth), "
                f"{m['gradient_paper_median_rad']:.3f} (paper's); below 90 deg {m['gradient_below_90deg']:.1%}, "
                f"{m['gradient_paper_below_90deg']:.1%}; overshoot {m['front_distance_max_m']:.1f} m; "
                f"net displacement {m['net_displacement_m']:.1f} m"
            )
    over = summary(rows, "front_distance_max_m")
    n_over = sum(r["front_distance_max_m"] <= 10.0 for r in rows)
    print("\n| truth | gradient error median (median over seeds, range; <= 0.35 rad) | below 90 deg (>= 99 %) "
          "| overshoot (<= 10 m) |")  # fmt: skip
    print("|---|---|---|---|")
    for truth, (med_key, below_key) in TRUTHS.items():
        med, below = summary(rows, med_key), summary(rows, below_key)
        n_med = sum(r[med_key] <= 0.35 for r in rows)
        print(
            f"| {truth}'s | {med[0]:.3f} rad ({med[1]:.3f}-{med[2]:.3f}; <= 0.35 on {n_med} of {len(rows)}) "
            f"| {below[0]:.1%} ({below[1]:.1%}-{below[2]:.1%}) "
            f"| {over[0]:.1f} m ({over[1]:.1f}-{over[2]:.1f}; <= 10 m on {n_over} of {len(rows)}) |"
        )
    print('| the paper at sea (its figures\' truth) | not given | 100 % ("always below 90 deg") | about 10 m |')
    net = summary(rows, "net_displacement_m")
    print(f"\nnet displacement while tracking {net[0]:.1f} m (range {net[1]:.1f}-{net[2]:.1f})")


if __name__ == "__main__":
    main()
