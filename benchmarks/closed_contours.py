"""Closed contours on the paper's mission: how many missions end circling, and which way off a loop works best.

The paper's mission (17 April 2021, to the stop latitude, 24 h at most) at the sensitivity study's noise
levels 0.01-0.1 (GP and LSQ, --seeds seeds each).  A patchy bloom's level set has islands; following the
front onto one, the vehicle circles it and the no-progress check aborts.  Each variant is one column:
`loop_escapes = 0` (the abort at the first loop, as before 24 Dec 2026), then LeaveLoop with each course
(control.leave_loop: away from the loop's centre, along the prior front, the plan's bearing) and, for the
default course, other leave distances and more escapes.  Prints, per variant: missions that reached the stop latitude,
aborted circling, or ran out of time; loops left; median tracking RMS and path.

Run:  python benchmarks/closed_contours.py [--seeds 3] [--workers 2] [--data-dir DIR] [--variants "NAME; NAME"]
"""

from __future__ import annotations

import argparse
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from common import DEFAULT_DATA, ROOT

NOISE = (0.01, 0.02, 0.05, 0.1)
E3 = ["limits.loop_escapes=3"]
VARIANTS = {  # each with all its settings, so that a change of the defaults does not change a row
    "no escape (before)": ["limits.loop_escapes=0"],
    "away, 500 m, 3 escapes": ["control.leave_loop_m=500", *E3],
    "prior_front, 500 m, 3 escapes": ["control.leave_loop=prior_front", "control.leave_loop_m=500", *E3],
    "plan, 500 m, 3 escapes": ["control.leave_loop=plan", "control.leave_loop_m=500", *E3],
    "away, 250 m, 3 escapes": ["control.leave_loop_m=250", *E3],
    "away, 1000 m, 3 escapes": ["control.leave_loop_m=1000", *E3],
    "away, 500 m, 6 escapes": ["control.leave_loop_m=500", "limits.loop_escapes=6"],
    "away, 250 m, 6 escapes (default)": ["control.leave_loop_m=250", "limits.loop_escapes=6"],
}


def run(args) -> tuple:
    variant, kind, noise, seed, data_dir = args
    from bloomtrack.logschema import REASON
    from bloomtrack.metrics import compute_metrics
    from bloomtrack.mission import load_config, run_pipeline
    from bloomtrack.missionlog import log_events, read_log

    sets = [f"estimator.kind={kind}", f"sensor.noise_std={noise}", f"run.seed={seed}", "limits.max_time_s=86400"]
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", sets + VARIANTS[variant])
    with tempfile.TemporaryDirectory() as tmp:
        res = run_pipeline(cfg, Path(tmp) / "out", data_dir=data_dir, report=False, figures=False)
        ds = read_log(res.mission.logdir)
        m = compute_metrics(ds)
        leaves = sum(1 for e in log_events(ds) if e["code"] == REASON.leave_loop)
    end = res.mission.end_reason
    ended = "reached" if "max_lat" in end else "circling" if "circling" in end else "time" if "time" in end else end
    return variant, ended, leaves, m["tracking_rms"], m["path_length_m"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--variants", default="", help="variant names separated by ; (default: all)")
    args = ap.parse_args()
    names = [v.strip() for v in args.variants.split(";") if v.strip()] or list(VARIANTS)
    jobs = [
        (v, kind, noise, seed, args.data_dir)
        for v in names
        for kind in ("gp", "lsq")
        for noise in NOISE
        for seed in range(args.seeds)
    ]
    rows: dict[str, list] = {v: [] for v in names}
    with ProcessPoolExecutor(args.workers) as pool:
        for k, r in enumerate(pool.map(run, jobs), 1):
            rows[r[0]].append(r[1:])
            if k % 12 == 0:
                print(f"{k}/{len(jobs)} missions", flush=True)
    n = len(jobs) // len(names)
    noise = ", ".join(map(str, NOISE))
    print(f"\nthe paper's mission, noise {noise}, GP and LSQ, {args.seeds} seeds: {n} missions each")
    print(f"{'variant':33s} {'reached':>8s} {'circling':>9s} {'time out':>9s} {'loops left':>11s} "
          f"{'tracking RMS':>13s} {'path km':>8s}")  # fmt: skip
    for v, rs in rows.items():
        ends = [r[0] for r in rs]
        print(
            f"{v:33s} {ends.count('reached'):>8d} {ends.count('circling'):>9d} {ends.count('time'):>9d} "
            f"{sum(r[1] for r in rs):>11d} {np.median([r[2] for r in rs]):>13.4f} "
            f"{np.median([r[3] for r in rs]) / 1e3:>8.1f}"
        )


if __name__ == "__main__":
    main()
