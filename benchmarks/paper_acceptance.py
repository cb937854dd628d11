"""The acceptance table of the mission and gradient issues on the real data (prints it; a few minutes).

17 April 2021, the 300 m OLCI day as the world, start 61.492 N 20.925 E heading east, stop at
61.64 N, seeds 0-2.  Rows: the GP with the library's defaults (kernel trained on the three previous
days of the 300 m product, learned noise, Kalman gradient filter, seek towards the previous days'
front); the GP with the paper's own settings (kernel of the low-res model days, noise 1e-3, the 0.97
low-pass, the straight seek east); the GP with the reference code's alpha_seek 40, n = 150; LSQ
(n = 20); the GP on the AUV3DOF SAM-like vehicle and on REMUS 100 at 2.5 m/s; and the true gradient
fed to the same loop (the oracle: exact, so the Kalman filter takes it as it is).  The last lines say
whether the oracle is a floor (RMS and settled RMS at most each row's).  `--bearings` adds a table of
GP and oracle against the start bearing (seed 0).

Run:  python benchmarks/paper_acceptance.py [--data-dir DIR]
          [--bearings 90 110 135 157] [--set SECTION.KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from bloomtrack.logschema import PHASE
from bloomtrack.metrics import compute_metrics, settled
from bloomtrack.mission import build_estimator, load_config, load_world, prepare_kernel, simulate
from bloomtrack.mission.pipeline import Prior, prior_front
from bloomtrack.missionlog import read_log
from common import DEFAULT_DATA, ROOT

PAPER = [
    "data.training=finland_forecast_14_04_17_04.nc",
    "estimator.noise_std=0.001",
    "control.gradient_filter=lowpass",
    "plan.seek=bearing",
    "estimator.kernel_nu=1.5",
    "control.measurement=average",
]
CASES = {
    "GP, library defaults": [],
    "GP, the paper's settings": PAPER,
    "GP, alpha_seek 40, n = 150": ["control.alpha_seek=40", "estimator.window=150"],
    "LSQ (n = 20)": ["estimator.kind=lsq"],
    "GP, AUV3DOF SAM-like": ["vehicle.kind=auv3dof", "vehicle.model=sam"],
    "GP, AUV3DOF REMUS 100 at 2.5 m/s": ["vehicle.kind=auv3dof", "vehicle.model=remus100", "vehicle.speed_m_s=2.5"],
    "true gradient (oracle)": [],
}
ORACLE = "true gradient (oracle)"


class TrueGradient:
    """A diagnostic estimator: the world's true gradient at the vehicle, once `window` samples are in.

    It shows the floor that the law sets with perfect gradient information; its covariance is zero
    (exact), so a Kalman gradient filter passes it through unchanged."""

    def __init__(self, world, window: int) -> None:
        self.world, self.window, self.n = world, window, 0

    def step(self, x, y, value):
        self.n += 1
        self._xy = (x, y)
        if self.n < self.window:
            return None
        g = self.world.gradient(np.array([x, y]))
        return float(g[0]), float(g[1])

    def covariance(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)

    def value(self) -> float:
        """The true chlorophyll at the last step's position (with control.measurement = "estimate")."""
        return float(self.world.value(np.array([self._xy]))[0])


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
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="a setting for every row")
    args = ap.parse_args()
    base = load_config(ROOT / "configs" / "paper_mission.toml", ["data.training_starts=10"])
    world = load_world(base, args.data_dir)
    prior = prior_front(base, args.data_dir, world)
    kernels = {}
    for training in ("", PAPER[0].split("=", 1)[1]):
        kernels[training] = k = prepare_kernel(base.set({"data.training": training}), args.data_dir, world)
        print(
            f"kernel trained on {training or base.data.world}: variance {k.variance:.3f}, "
            f"l = {k.lengthscales_m[0]:.0f} m, {k.lengthscales_m[1]:.0f} m"
        )
    kernel = kernels[""]
    tmp = Path(tempfile.mkdtemp(prefix="bloomtrack-accept-"))
    print(
        "| case | seed | reached | end | RMS | RMS settled | p95 | grad median (rad) | grad p95 (rad) |"
        " front dist mean (m) | steps | steps/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    means = {}
    for case_no, (name, overrides) in enumerate(CASES.items() if args.seeds > 0 else ()):
        rows = []
        for seed in range(args.seeds):
            cfg = load_config(ROOT / "configs" / "paper_mission.toml", overrides + [f"run.seed={seed}", *args.set])
            k = kernels[cfg.data.training]
            est = TrueGradient(world, cfg.estimator.window) if name == ORACLE else build_estimator(cfg, k, world)
            res = simulate(
                cfg,
                world,
                est,
                tmp / f"case{case_no}_seed{seed}",
                kernel=k,
                prior=Prior(front=prior) if cfg.plan.seek == "prior_front" else None,
            )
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
        means[name] = mean
    if ORACLE in means:
        floor = means[ORACLE]
        print("\nis the oracle a floor? (its mean RMS and settled RMS at most the row's)")
        for name, m in means.items():
            if name != ORACLE:
                ok = (
                    floor["tracking_rms"] <= m["tracking_rms"]
                    and floor["tracking_rms_settled"] <= m["tracking_rms_settled"]
                )
                print(
                    f"  {name}: {'yes' if ok else 'NO'} (RMS {floor['tracking_rms']:.4f} vs {m['tracking_rms']:.4f}, "
                    f"settled {floor['tracking_rms_settled']:.4f} vs {m['tracking_rms_settled']:.4f})"
                )
    if args.bearings:
        bearing_table(args, world, kernel, tmp, prior)


def bearing_table(args, world, kernel, tmp: Path, prior) -> None:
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
            res = simulate(cfg, world, est, tmp / f"bearing{bearing:g}_{kind}", kernel=kernel, prior=Prior(front=prior))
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
