"""Benchmark of the whole mission loop (prints its figures; not a test).

The paper's real-data GP mission (17 April 2021, kinematic vehicle, about 42 000 steps to 61.64 N):
whole-mission wall time and steps per second, side by side with the same loop driven by the
naive estimator (refit scikit-learn's GaussianProcessRegressor on the window every step, as the
reference code does) over the first `--naive-steps` steps; the ratio is per step.

Run:  python benchmarks/bench_mission.py [--data-dir ../shared/data/cmems_pori_2021-04] [--naive-steps 3000]
          [--repeats 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from bloomtrack.gp.training import KernelFit
from bloomtrack.mission import load_config, run_mission
from bloomtrack.mission.simulation import load_world
from bloomtrack.missionlog import read_log

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "cmems_pori_2021-04"
KERNEL = KernelFit(variance=54.009, lengthscales_m=(12_731.0, 12_156.0), lengthscales_deg=None, nll=0.0,
                   noise_std=1e-3, n_points_per_day=[])


class SklearnRefitEstimator:
    """The reference's way: a fresh GaussianProcessRegressor on the window at every step."""

    def __init__(self, kernel, noise_std: float, window: int) -> None:
        from sklearn.gaussian_process.kernels import ConstantKernel, Matern

        self.kernel, self.noise_var, self.window = kernel, noise_std ** 2, window
        self.sk = ConstantKernel(kernel.variance, "fixed") * Matern(list(kernel.lengthscales), nu=1.5,
                                                                    length_scale_bounds="fixed")
        self.P, self.y = [], []

    def update(self, xy, value):
        from sklearn.gaussian_process import GaussianProcessRegressor

        self.P.append(np.asarray(xy, dtype=float))
        self.y.append(float(value))
        self.P, self.y = self.P[-self.window:], self.y[-self.window:]
        if len(self.P) < self.window:
            return None
        P, y = np.array(self.P[:-1]), np.array(self.y[:-1])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gpr = GaussianProcessRegressor(self.sk, alpha=self.noise_var, optimizer=None).fit(P, y)
        return (self.kernel.grad_first(self.P[-1][None], P)[0] * gpr.alpha_[:, None]).sum(axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--naive-steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3, help="runs of the whole kinematic GP mission")
    args = ap.parse_args()
    cfg = load_config(ROOT / "configs" / "paper_mission.toml")
    world = load_world(cfg, args.data_dir)
    tmp = Path(tempfile.mkdtemp(prefix="bloomtrack-bench-"))
    walls = []
    for run in range(args.repeats):
        res = run_mission(cfg, tmp / f"gp{run}", data_dir=args.data_dir, world=world, kernel=KERNEL)
        walls.append(res.wall_time_s)
    print(f"GP mission, kinematic vehicle: {res.steps} steps in {walls[0]:.1f} s "
          f"= {res.steps / walls[0]:.0f} steps/s ({res.end_reason}); the first run in this process, which"
          f" includes numba's one-time start-up (about 0.5 s)")
    if len(walls) > 1:
        print(f"  the same mission again, {len(walls) - 1} more runs: "
              + ", ".join(f"{w:.1f} s" for w in walls[1:]) + f" (best {res.steps / min(walls[1:]):.0f} steps/s)")
    short = load_config(ROOT / "configs" / "paper_mission.toml", [f"stop.duration_s={args.naive_steps}"])
    ours = run_mission(short, tmp / "gp_short", data_dir=args.data_dir, world=world, kernel=KERNEL)
    t0 = time.perf_counter()
    naive = run_mission(short, tmp / "naive", data_dir=args.data_dir, world=world, kernel=KERNEL,
                        estimator=SklearnRefitEstimator(KERNEL.kernel, 1e-3, 200))
    t_naive = time.perf_counter() - t0
    print(f"first {args.naive_steps} steps: bloomtrack {ours.wall_time_s:.2f} s, sklearn-refit loop {t_naive:.2f} s"
          f" -> {t_naive / ours.wall_time_s:.1f}x per step (tracking starts at about step 1800)")
    print(f"whole-mission estimate for the naive loop: {t_naive / naive.steps * res.steps:.0f} s")
    per_step = {}
    for label, r in (("bloomtrack", ours), ("naive", naive)):
        ds = read_log(r.logdir)
        c = ds["compute_s"].values[ds["phase"].values == 1]
        per_step[label] = float(np.median(c)) if c.size else float("nan")
    print(f"median compute time of a tracking step (window full): bloomtrack {per_step['bloomtrack'] * 1e6:.0f} us, "
          f"naive {per_step['naive'] * 1e6:.0f} us -> {per_step['naive'] / per_step['bloomtrack']:.0f}x")
    auv = load_config(ROOT / "configs" / "paper_mission.toml", ["vehicle.kind=auv3dof"])
    r = run_mission(auv, tmp / "auv", data_dir=args.data_dir, world=world, kernel=KERNEL)
    print(f"GP mission, AUV3DOF (SAM-like, RK4 at {auv['vehicle']['substep_hz']:.0f} Hz): {r.steps} steps in "
          f"{r.wall_time_s:.1f} s = {r.steps / r.wall_time_s:.0f} steps/s ({r.end_reason})")
    lsq = load_config(ROOT / "configs" / "paper_mission.toml", ["estimator.kind=lsq"])
    r = run_mission(lsq, tmp / "lsq", data_dir=args.data_dir, world=world)
    print(f"LSQ mission: {r.steps} steps in {r.wall_time_s:.1f} s = {r.steps / r.wall_time_s:.0f} steps/s")


if __name__ == "__main__":
    main()
