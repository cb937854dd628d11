"""Where a fleet vehicle's step costs more than a single vehicle's, in three missions of three vehicles each:

1. "alone": the fleet's three vehicles (fleet_acceptance.py's starts along the 17 April 2021 front) flown one
   after another, each as a single mission (fleet.vehicle_config);
2. "in turns, no link": the same three missions taking turns in one process every 10 steps (greenlets, as the
   fleet's vehicles do), with no link at all: what taking turns costs by itself;
3. "fleet, no sharing": the fleet mission with its link but nothing shared and no spacing (the link still
   sends every batch, predicts the neighbours and checks separation at every step).

No stop latitude: every vehicle flies the full --hours, so all three fly the same steps.  Prints each run's
wall time, then the means as ratios to "alone", and the core's step time in each (the logs' compute_s over
all vehicles and runs: median, 90th percentile, mean).

Run:  python benchmarks/fleet_overhead.py [--runs 2] [--hours 6] [--data-dir DIR]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
from greenlet import getcurrent, greenlet

from bloomtrack.mission import fleet, load_config, load_world
from bloomtrack.mission.core import one_blas_thread
from bloomtrack.mission.pipeline import build_estimator, mission_kernel, prior_knowledge
from bloomtrack.mission.simulate import simulate
from bloomtrack.missionlog import read_log
from common import DEFAULT_DATA, OLCI_KERNEL, ROOT
from fleet_acceptance import starts_along_front

TURN_STEPS = 10  # the fleet's link period over dt: how many steps a vehicle runs in a turn


class _GiveUpTurn:
    """StepHooks: every TURN_STEPS steps, back to the scheduler (the next vehicle's turn)."""

    def __init__(self, scheduler) -> None:
        self.scheduler = scheduler

    def before_step(self, t: float, core) -> None:
        if int(round(t)) % TURN_STEPS == 0:
            self.scheduler.switch()

    def after_step(self, t: float, row: tuple, decision) -> None:
        pass


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--hours", type=float, default=6.0)
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    args = ap.parse_args()
    paper = ROOT / "configs" / "paper_mission.toml"
    world = load_world(load_config(paper), args.data_dir)
    starts = starts_along_front(world, load_config(paper), 3, 10000.0)
    cfg = load_config(
        paper,
        [f"limits.max_time_s={args.hours * 3600:g}", "limits.max_lat=none", "fleet.vehicles=3",
         f"fleet.starts={starts}", "fleet.spacing_m=3000.0", "fleet.share_samples=false", "fleet.spacing_gain=0.0"],
    )  # fmt: skip
    assert cfg.dt_s == 1.0 and cfg.fleet.link_period_s == TURN_STEPS
    prior = prior_knowledge(cfg, args.data_dir, world)
    xy = fleet.fleet_starts(cfg, world.frame)
    alone = [fleet.vehicle_config(cfg, k, xy[k]) for k in range(3)]

    def fly(k: int, logdir: Path, hooks=None) -> None:
        c = alone[k]
        estimator = build_estimator(c, OLCI_KERNEL, world)
        simulate(c, world, estimator, logdir, kernel=mission_kernel(c, OLCI_KERNEL, world), prior=prior, hooks=hooks)

    def in_turns(out: Path) -> None:
        scheduler = getcurrent()
        turns = [
            greenlet(lambda k=k: fly(k, out / str(k) / "log", _GiveUpTurn(scheduler)), parent=scheduler)
            for k in range(3)
        ]
        while turns:
            for g in list(turns):
                g.switch()
                if g.dead:
                    turns.remove(g)

    kinds = {
        "alone, one after another": lambda out: [fly(k, out / str(k) / "log") for k in range(3)],
        "in turns, no link": in_turns,
        "fleet, no sharing": lambda out: fleet.run_fleet(
            cfg, out, data_dir=args.data_dir, kernel=OLCI_KERNEL, world=world, report=False
        ),
    }
    wall: dict[str, list[float]] = {name: [] for name in kinds}
    compute_us: dict[str, list[np.ndarray]] = {name: [] for name in kinds}
    with TemporaryDirectory() as tmp, one_blas_thread():
        for run in range(args.runs):
            for j, (name, go) in enumerate(kinds.items()):
                t0 = time.perf_counter()
                out = Path(tmp) / f"{run}_{j}"
                go(out)
                wall[name].append(time.perf_counter() - t0)
                compute_us[name] += [1e6 * read_log(d)["compute_s"].values for d in sorted(out.glob("*/log"))]
                print(f"run {run}: {name}: {wall[name][-1]:.2f} s", flush=True)
    base = sum(wall["alone, one after another"]) / args.runs
    print(f"\nthree {args.hours:g}-hour missions, mean of {args.runs} runs:")
    for name, v in wall.items():
        c = np.concatenate(compute_us[name])
        print(
            f"  {name}: {sum(v) / args.runs:.2f} s = {sum(v) / args.runs / base:.2f}x alone; the core's step "
            f"median {np.median(c):.0f} us, 90th percentile {np.percentile(c, 90):.0f} us, mean {c.mean():.0f} us"
        )


if __name__ == "__main__":
    main()
