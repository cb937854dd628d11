"""The mission issue's acceptance table on the real data (prints it; takes a few minutes).

17 April 2021, the 300 m OLCI day as the world, start 61.492 N 20.925 E heading east, stop at
61.64 N, kinematic vehicle, seeds 0-2: GP with the paper's settings (alpha_seek 10, n = 200), GP with
the reference code's settings (alpha_seek 40, n = 150), LSQ (n = 20) with the paper's settings, and
GP with the paper's settings on the AUV3DOF SAM-like vehicle.
The kernel is trained once on the three low-res days before (bloomtrack train) and shared.  A last
case feeds the true gradient to the same loop: what the law and its filters do with a perfect
gradient.  `--bearings` adds a table of GP and oracle against the start bearing (seed 0): how much
of the plain RMS (measured from engagement at 0.95 delta_ref) is the approach the start sets.

Run:  python benchmarks/paper_acceptance.py [--data-dir ../shared/data/cmems_pori_2021-04]
          [--bearings 90 110 135 157]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from bloomtrack.logschema import PHASE
from bloomtrack.metrics import compute_metrics, settled
from bloomtrack.mission import build_estimator, load_config, load_world, prepare_kernel, simulate
from bloomtrack.missionlog import read_log

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "cmems_pori_2021-04"
CASES = {
    "GP, paper settings": [],
    "GP, reference settings": ["control.alpha_seek=40", "estimator.window=150"],
    "LSQ, paper settings": ["estimator.kind=lsq"],
    "GP, paper settings, AUV3DOF SAM-like": ["vehicle.kind=auv3dof", "vehicle.model=sam"],
    "true gradient (oracle), paper settings": [],
}
ORACLE = "true gradient (oracle), paper settings"


class TrueGradient:
    """A diagnostic estimator: the world's true gradient at the vehicle, once `window` samples are in.

    It shows the floor that the law and its filters set with perfect gradient information."""

    def __init__(self, world, window: int) -> None:
        self.world, self.window, self.n = world, window, 0

    def step(self, x, y, value):
        self.n += 1
        if self.n < self.window:
            return None
        g = self.world.gradient(np.array([x, y]))
        return float(g[0]), float(g[1])


KEYS = (
    "reached_front",
    "end_reason",
    "tracking_rms",
    "tracking_p95",
    "gradient_median_rad",
    "gradient_p95_rad",
    "front_distance_mean_m",
    "steps",
    "steps_per_second",
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument(
        "--bearings",
        type=float,
        nargs="*",
        default=[],
        help="start bearings (deg) for the GP-vs-oracle approach table; none skips it",
    )
    args = ap.parse_args()
    base = load_config(ROOT / "configs" / "paper_mission.toml", ["data.training_starts=10"])
    world = load_world(base, args.data_dir)
    kernel = prepare_kernel(base, args.data_dir, world)
    print(
        f"kernel: variance {kernel.variance:.3f}, "
        f"l = {kernel.lengthscales_m[0]:.0f} m, {kernel.lengthscales_m[1]:.0f} m"
    )
    tmp = Path(tempfile.mkdtemp(prefix="bloomtrack-accept-"))
    print(
        "| case | seed | reached | end | RMS | RMS settled | p95 | grad median (rad) | grad p95 (rad) |"
        " front dist mean (m) | steps | steps/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for case_no, (name, overrides) in enumerate(CASES.items() if args.seeds > 0 else ()):
        rows = []
        for seed in range(args.seeds):
            cfg = load_config(ROOT / "configs" / "paper_mission.toml", overrides + [f"run.seed={seed}"])
            est = TrueGradient(world, cfg.estimator.window) if name == ORACLE else build_estimator(cfg, kernel, world)
            res = simulate(cfg, world, est, tmp / f"case{case_no}_seed{seed}", kernel=kernel)
            m = compute_metrics(read_log(res.logdir))
            rows.append(m)
            print(
                f"| {name} | {seed} | {m['reached_front']} | {m['end_reason']} | {m['tracking_rms']:.4f} | "
                f"{m['tracking_rms_settled']:.4f} | {m['tracking_p95']:.4f} | {m['gradient_median_rad']:.3f} | "
                f"{m['gradient_p95_rad']:.3f} | "
                f"{m['front_distance_mean_m']:.1f} | {m['steps']} | {m['steps_per_second']:.0f} |",
                flush=True,
            )
        mean = {
            k: float(np.mean([r[k] for r in rows]))
            for k in ("tracking_rms", "tracking_rms_settled", "gradient_median_rad")
        }
        print(
            f"| {name} | mean | | | {mean['tracking_rms']:.4f} | {mean['tracking_rms_settled']:.4f} | | "
            f"{mean['gradient_median_rad']:.3f} | | | | |"
        )
    if args.bearings:
        bearing_table(args, world, kernel, tmp)


def bearing_table(args, world, kernel, tmp: Path) -> None:
    """GP (paper settings) and the oracle from the same start point on other start bearings, seed 0.

    The approach share is the part of the squared tracking error from engagement (0.95 delta_ref)
    to the first crossing of delta_ref, and how long that took."""
    print(
        "\n| start bearing (deg) | true gradient at engagement (deg from east) | GP RMS | GP settled |"
        " GP approach share | oracle RMS | oracle settled | oracle approach share |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for bearing in args.bearings:
        cells = []
        for kind in ("gp", "oracle"):
            cfg = load_config(ROOT / "configs" / "paper_mission.toml", [f"start.bearing_deg={bearing}"])
            est = TrueGradient(world, cfg.estimator.window) if kind == "oracle" else build_estimator(cfg, kernel, world)
            res = simulate(cfg, world, est, tmp / f"bearing{bearing:g}_{kind}", kernel=kernel)
            ds = read_log(res.logdir)
            m = compute_metrics(ds)
            track = ds["phase"].values == PHASE.track
            err = ds["chl_true"].values[track] - cfg.control.delta_ref
            on_front = settled(err)  # the same first crossing as tracking_rms_settled
            share = 1.0 - float(np.nansum(on_front**2) / np.nansum(err**2))
            engage = int(np.flatnonzero(track)[0])
            g = (float(ds["grad_true_x"].values[engage]), float(ds["grad_true_y"].values[engage]))
            seconds_before = (len(err) - len(on_front)) / cfg.sensor.rate_hz
            cells.append(
                (m["tracking_rms"], m["tracking_rms_settled"], f"{100 * share:.0f} % in {seconds_before:.0f} s")
            )
        print(
            f"| {bearing:g} | {np.degrees(np.arctan2(g[1], g[0])):.0f} | "
            + " | ".join(f"{r:.4f} | {s:.4f} | {n}" for r, s, n in cells)
            + " |",
            flush=True,
        )


if __name__ == "__main__":
    main()
