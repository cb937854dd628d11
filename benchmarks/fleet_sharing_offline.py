"""Why sharing samples in a close formation makes the gradient worse (prints its figures; not a test).

A level-set formation (one start, 200 m apart, delta_ref + 0, -0.5, +0.5) flown for 2 h with nothing
shared; then, offline on those same tracks and samples, vehicle 0's GP (the mission's kernel, noise
1e-3) with its own samples only, and with the other two vehicles' samples added every 10 s as the
fleet link would, for two window lengths.  The gradient error is against the true gradient at
vehicle 0, over the tracking part of the mission.

Run:  python benchmarks/fleet_sharing_offline.py [--data-dir DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np

from bloomtrack.gp import SlidingWindowGP
from bloomtrack.logschema import PHASE
from bloomtrack.metrics import angle_between
from bloomtrack.mission.config import load_config
from bloomtrack.mission.fleet import run_fleet
from bloomtrack.mission.pipeline import load_world
from bloomtrack.missionlog import read_log
from common import DEFAULT_DATA, OLCI_KERNEL, ROOT

# what `bloomtrack train` finds on the three OLCI days before the mission day (README)
FORMATION = [
    "limits.max_time_s=7200",
    "fleet.vehicles=3",
    "fleet.start_spacing_m=200.0",
    "fleet.delta_ref_offsets=[0.0, -0.5, 0.5]",
    "fleet.spacing_gain=0.0",
    "fleet.share_samples=false",
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    args = ap.parse_args()
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", FORMATION)
    world = load_world(cfg, args.data_dir)
    with TemporaryDirectory(prefix="bloomtrack-formation-") as tmp:
        r = run_fleet(cfg, Path(tmp), data_dir=args.data_dir, kernel=OLCI_KERNEL, world=world, report=False)
        logs = [read_log(d) for d in r.logdirs]
        n = min(ds.sizes["obs"] for ds in logs)
        pos = [np.column_stack([ds["nav_x"].values[:n], ds["nav_y"].values[:n]]) for ds in logs]
        val = [ds["chl_measured"].values[:n] for ds in logs]
        truth = np.column_stack([logs[0]["grad_true_x"].values[:n], logs[0]["grad_true_y"].values[:n]])
        tracking = logs[0]["phase"].values[:n] == PHASE.track
    for j in (1, 2):
        d = np.median(np.hypot(*(pos[0] - pos[j])[tracking].T))
        print(f"vehicle {j} from vehicle 0 (median over tracking): {d:.0f} m")
    for share, window in ((False, 200), (True, 200), (True, 600)):
        gp = SlidingWindowGP(OLCI_KERNEL.kernel, 1e-3, window=window)
        errs = []
        for k in range(n):
            if share and k and k % 10 == 0:
                for j in (1, 2):
                    for m in range(k - 10, k):
                        gp.push(pos[j][m], val[j][m])
            g = gp.push_gradient(pos[0][k, 0], pos[0][k, 1], val[0][k])
            if tracking[k] and gp.is_full:
                errs.append(angle_between(np.array([g]), truth[k : k + 1])[0])
        what = "own and shared samples" if share else "own samples only"
        print(f"vehicle 0's GP, window {window}, {what}: gradient error median {np.median(errs):.4f} rad")


if __name__ == "__main__":
    main()
