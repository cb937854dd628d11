"""Benchmark of the live bridges (prints its figures; not a test).

The paper's mission (17 April 2021, shortened to --mission-s of mission time) flown by the bridge and
the vehicle simulator on loopback, once per transport (Zenoh, rosbridge), at x--speedup real time; and,
side by side, the same mission in the pure simulation (no middleware).  Per transport: steps, steps
whose waypoint came too late for the vehicle, the largest distance between the bridge's track and the
simulation's, the latency from a sample's arrival at the bridge to its waypoint leaving (p50, p99), and
that latency over the tracker core's own step time (the log's compute_s), i.e. what the middleware
and the conversions add.

Run:  python benchmarks/bench_bridge.py [--mission-s 900] [--speedup 10] [--data-dir DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from bloomtrack.mission.config import load_config
from bloomtrack.mission.pipeline import run_pipeline
from bloomtrack.missionlog import read_log
from bloomtrack.ros.vehicle_sim import rehearse
from common import DEFAULT_DATA, OLCI_KERNEL, ROOT

# what `bloomtrack train` finds on the three OLCI days before the mission day (README)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission-s", type=float, default=900.0)
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--transports", default="zenoh,rosbridge")
    args = ap.parse_args()
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", [f"limits.max_time_s={args.mission_s}"])
    with tempfile.TemporaryDirectory(prefix="bloomtrack-bench-bridge-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        pure = run_pipeline(cfg, tmp / "pure", data_dir=args.data_dir, kernel=OLCI_KERNEL, report=False)
        sim = read_log(pure.mission.logdir)
        print(f"pure simulation: {sim.sizes['obs']} steps in {time.perf_counter() - t0:.1f} s (no middleware)")
        rows = []
        for kind in args.transports.split(","):
            t0 = time.perf_counter()
            live, link, vehicle = rehearse(
                cfg, kind, tmp / kind, data_dir=args.data_dir, kernel=OLCI_KERNEL, speedup=args.speedup
            )
            wall = time.perf_counter() - t0
            n = min(len(vehicle.track), sim.sizes["obs"])
            diff = np.hypot(
                vehicle.track["x"].values[:n] - sim["x"].values[:n], vehicle.track["y"].values[:n] - sim["y"].values[:n]
            )
            lat = 1e3 * np.asarray(link.stats.latency_s)
            compute = 1e3 * np.nanmedian(read_log(tmp / kind / "log")["compute_s"].values)
            rows.append(
                (kind, live.steps, vehicle.waited_steps, diff.max(), *np.percentile(lat, [50, 99]), compute, wall)
            )
            print(f"{kind}: {live.end_reason} ({wall:.0f} s)", flush=True)
    print()
    print(
        f"{'transport':<10} {'steps':>6} {'late':>5} {'max track diff m':>17} {'p50 ms':>7} {'p99 ms':>7} "
        f"{'core step ms':>13} {'p50 / core':>11}"
    )
    for kind, steps, late, diff, p50, p99, compute, _ in rows:
        print(
            f"{kind:<10} {steps:>6} {late:>5} {diff:>17.3f} {p50:>7.2f} {p99:>7.2f} {compute:>13.3f} "
            f"{p50 / compute:>10.1f}x"
        )


if __name__ == "__main__":
    main()
