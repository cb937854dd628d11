"""Benchmark of the whole mission engine (prints its figures; not a test).

The paper's real-data GP mission (17 April 2021, kinematic vehicle, about 43 700 steps to 61.64 N)
run by the tracker core through the simulation driver, side by side in one process with the same
engine driven by the naive estimator: scikit-learn's GaussianProcessRegressor refitted on the window
at every step, as the reference code does, over the first `--naive-steps` steps (the whole mission
with --naive-steps 0; about 2.5 minutes).  Ratios, not seconds, are the figures to compare: the
machine is shared and its speed varies by 2x.  Also: the log writer's share of the mission's wall
time (journal, truth columns, the NetCDF at the end), the median compute time of a tracking step
in the core, AUV3DOF and LSQ missions.

Run:  python benchmarks/bench_mission.py [--data-dir DIR] [--naive-steps 3000]
          [--repeats 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from bloomtrack.mission import build_estimator, load_config, load_world, simulate
from bloomtrack.missionlog import read_log
from common import DEFAULT_DATA, LOW_RES_KERNEL, ROOT


class SklearnRefitEstimator:
    """The reference's way: a fresh GaussianProcessRegressor on the window at every step (the Matern of the
    config's kernel_nu); its value at the vehicle (control.measurement = "estimate") is the fit's predictive mean
    there updated with the new sample, as the library's GP gives it."""

    def __init__(self, kernel, noise_std: float, window: int, nu: float = 1.5) -> None:
        from dataclasses import replace

        from sklearn.gaussian_process.kernels import ConstantKernel, Matern

        self.kernel = replace(kernel, nu=nu)
        self.noise_var, self.window = noise_std**2, window
        self.sk = ConstantKernel(kernel.variance, "fixed") * Matern(
            list(kernel.lengthscales), nu=nu, length_scale_bounds="fixed"
        )
        self.P, self.y, self._value = [], [], float("nan")

    def step(self, x, y, value):
        from sklearn.gaussian_process import GaussianProcessRegressor

        self.P.append(np.array([x, y]))
        self.y.append(float(value))
        self.P, self.y = self.P[-self.window :], self.y[-self.window :]
        if len(self.P) < self.window:
            return None
        P, yv = np.array(self.P[:-1]), np.array(self.y[:-1])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gpr = GaussianProcessRegressor(self.sk, alpha=self.noise_var, optimizer=None).fit(P, yv)
            mean, std = gpr.predict(self.P[-1][None], return_std=True)
        gain = std[0] ** 2 / (std[0] ** 2 + self.noise_var)
        self._value = float(mean[0] + gain * (self.y[-1] - mean[0]))
        g = (self.kernel.grad_first(self.P[-1][None], P)[0] * gpr.alpha_[:, None]).sum(axis=0)
        return float(g[0]), float(g[1])

    def value(self) -> float:
        return self._value


def median_tracking_compute(logdir: Path) -> float:
    ds = read_log(logdir)
    c = ds["compute_s"].values[ds["phase"].values == 1]
    return float(np.median(c)) if c.size else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--naive-steps", type=int, default=3000, help="steps of the naive run (0: the whole mission)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of the whole kinematic GP mission")
    args = ap.parse_args()
    cfg = load_config(ROOT / "configs" / "paper_mission.toml")
    world = load_world(cfg, args.data_dir)
    tmp = Path(tempfile.mkdtemp(prefix="bloomtrack-bench-"))
    runs = []
    for run in range(args.repeats):
        runs.append(
            simulate(cfg, world, build_estimator(cfg, LOW_RES_KERNEL, world), tmp / f"gp{run}", kernel=LOW_RES_KERNEL)
        )
    res = runs[-1]
    walls = [r.wall_time_s for r in runs]
    best = min(walls[1:]) if len(walls) > 1 else walls[0]
    print(
        f"GP mission, kinematic vehicle: {res.steps} steps ({res.end_reason}); wall time "
        + ", ".join(f"{w:.2f} s" for w in walls)
        + f" (the first in this process includes numba's start-up); "
        f"best {res.steps / best:.0f} steps/s"
    )
    logs = [r.extra["log_s"] / r.wall_time_s for r in runs[1:] or runs]
    print(
        f"  the log writer (journal, truth columns, NetCDF at the end): {100 * min(logs):.1f} %-"
        f"{100 * max(logs):.1f} % of the mission's wall time"
    )
    n = args.naive_steps
    # head to head, the estimator alone differs: the naive refit has no posterior covariance for the
    # Kalman gradient filter, so both run with the paper's low-pass filter
    lowpass = ["control.gradient_filter=lowpass"]
    limit = [f"limits.max_time_s={n - 1}"] if n else []
    short = load_config(ROOT / "configs" / "paper_mission.toml", lowpass + limit)
    ours = simulate(
        short, world, build_estimator(short, LOW_RES_KERNEL, world), tmp / "gp_short", kernel=LOW_RES_KERNEL
    )
    t0 = time.perf_counter()
    naive_estimator = SklearnRefitEstimator(LOW_RES_KERNEL.kernel, 1e-3, 200, short.estimator.kernel_nu)
    naive = simulate(short, world, naive_estimator, tmp / "naive", kernel=LOW_RES_KERNEL)
    t_naive = time.perf_counter() - t0
    per_step_naive = t_naive / naive.steps
    whole_naive = per_step_naive * res.steps if n else t_naive
    print(
        f"the same engine with the naive estimator (sklearn refit every step), {naive.steps} steps: {t_naive:.1f} s; "
        f"bloomtrack {ours.wall_time_s:.2f} s for the same steps -> {t_naive / ours.wall_time_s:.1f}x"
    )
    print(
        f"whole mission: naive {'measured' if n == 0 else 'estimated from those steps'} {whole_naive:.0f} s, "
        f"bloomtrack {best:.2f} s (best of the repeats) -> {whole_naive / best:.0f}x"
    )
    ours_c, naive_c = median_tracking_compute(ours.logdir), median_tracking_compute(naive.logdir)
    print(
        f"median compute time of a tracking step in the core (window full): bloomtrack {ours_c * 1e6:.0f} us, "
        f"naive {naive_c * 1e6:.0f} us -> {naive_c / ours_c:.0f}x"
    )
    auv = load_config(ROOT / "configs" / "paper_mission.toml", ["vehicle.kind=auv3dof"])
    r = simulate(auv, world, build_estimator(auv, LOW_RES_KERNEL, world), tmp / "auv", kernel=LOW_RES_KERNEL)
    print(
        f"GP mission, AUV3DOF (SAM-like, RK4 at {auv.vehicle.substep_hz:.0f} Hz): {r.steps} steps in "
        f"{r.wall_time_s:.2f} s = {r.steps / r.wall_time_s:.0f} steps/s ({r.end_reason})"
    )
    lsq = load_config(ROOT / "configs" / "paper_mission.toml", ["estimator.kind=lsq"])
    r = simulate(lsq, world, build_estimator(lsq, None, world), tmp / "lsq", kernel=LOW_RES_KERNEL)
    print(f"LSQ mission: {r.steps} steps in {r.wall_time_s:.2f} s = {r.steps / r.wall_time_s:.0f} steps/s")


if __name__ == "__main__":
    main()
