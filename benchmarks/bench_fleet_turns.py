"""How a three-vehicle fleet mission runs, against one vehicle: its vehicles taking turns in one process
(fleet.parallel = "turns"), in one forked process per core each taking its vehicles in turns ("processes",
the default where forking is safe), and in one forked process per vehicle (how "processes" ran until
2026-12-14: more processes than cores, in lock step at every link boundary).

The fleet is fleet_acceptance.py's (three vehicles 10 km apart along the 17 April 2021 front, sharing samples
and positions); each mission is --hours long; the kinds alternate over --runs seeds, so a busy spell of the
shared machine falls on all of them.  Prints each run's wall time, then the means, each as a ratio to the
single vehicle's (the issue's target: under 3x) and the fleet kinds' ratios to one another, and how many
steps the fleet's vehicles flew against the single vehicle's: with the paper's stop latitude (61.64 N) a
vehicle deployed further north ends sooner, so on long missions the fleet flies fewer than three missions'
steps; --no-stop-lat lets every vehicle fly the full --hours (three missions' steps exactly).  The tracks are
the same bit for bit in every kind (tests/test_fleet.py).

Run:  python benchmarks/bench_fleet_turns.py [--runs 4] [--hours 2] [--no-stop-lat]
                                             [--data-dir DIR]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from tempfile import TemporaryDirectory

from bloomtrack.mission import fleet, load_config, load_world, run_pipeline
from bloomtrack.missionlog import read_log
from common import DEFAULT_DATA, OLCI_KERNEL, ROOT
from fleet_acceptance import starts_along_front


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4, help="seeds; every kind flies each")
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--no-stop-lat", action="store_true", help="no stop latitude: every vehicle flies --hours")
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    args = ap.parse_args()
    paper = ROOT / "configs" / "paper_mission.toml"
    world = load_world(load_config(paper), args.data_dir)
    starts = starts_along_front(world, load_config(paper), 3, 10000.0)
    mission = [f"limits.max_time_s={args.hours * 3600:g}", *(["limits.max_lat=none"] if args.no_stop_lat else [])]
    flock = [*mission, "fleet.vehicles=3", f"fleet.starts={starts}", "fleet.spacing_m=3000.0"]
    cores = fleet.usable_cores()
    kinds = {  # name: (overrides, the cores the fleet may take; None: one vehicle)
        "one vehicle": (mission, None),
        "fleet, in turns in one process": ([*flock, "fleet.parallel=turns"], cores),
        f"fleet, {min(3, cores)} processes (one per core)": ([*flock, "fleet.parallel=processes"], cores),
        "fleet, one process per vehicle": ([*flock, "fleet.parallel=processes"], 3),
    }
    if cores < 2:
        print(f"this process may use {cores} core: 'processes' has nothing to spread over")
    wall: dict[str, list[float]] = {name: [] for name in kinds}
    steps: dict[str, list[int]] = {name: [] for name in kinds}
    with TemporaryDirectory() as tmp:
        for seed in range(args.runs):
            for j, (name, (overrides, may_use)) in enumerate(kinds.items()):
                cfg = load_config(paper, [*overrides, f"run.seed={seed}"])
                out = Path(tmp) / f"{seed}_{j}"
                t0 = time.perf_counter()
                if may_use is None:
                    r = run_pipeline(cfg, out, data_dir=args.data_dir, kernel=OLCI_KERNEL, world=world, report=False)
                    logdirs = [r.mission.logdir]
                else:
                    fleet.usable_cores = lambda n=may_use: n  # how many processes "processes" forks
                    r = fleet.run_fleet(cfg, out, data_dir=args.data_dir, kernel=OLCI_KERNEL, world=world, report=False)
                    logdirs = r.logdirs
                wall[name].append(time.perf_counter() - t0)
                steps[name].append(sum(read_log(d).sizes["obs"] for d in logdirs))
                print(f"seed {seed}: {name}: {wall[name][-1]:.2f} s", flush=True)
    mean = {name: sum(v) / len(v) for name, v in wall.items()}
    one = mean["one vehicle"]
    print(f"\n{args.hours:g}-hour mission, {cores} cores, mean of {args.runs} seeds:")
    names = list(mean)
    for name, m in mean.items():
        print(f"  {name}: {m:.2f} s = {m / one:.2f}x one vehicle")
    flown = sum(steps[names[1]]) / sum(steps[names[0]])
    print(
        f"  the fleet's vehicles flew {flown:.2f}x the single vehicle's steps; wall per vehicle-step (setup "
        f"included) in turns {mean[names[1]] / one / flown:.2f}x one vehicle's"
    )
    print(f"  one process per core is {mean[names[3]] / mean[names[2]]:.2f}x faster than one per vehicle, "
          f"{mean[names[1]] / mean[names[2]]:.2f}x faster than turns in one process")  # fmt: skip


if __name__ == "__main__":
    main()
