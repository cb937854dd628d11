"""Would a smoother kernel serve the vehicle better?  Offline, on the windows of one closed-loop mission.

The paper mission (2 hours from the paper's start, seed 0; the online GP a Matern 3/2 and the law reading the
three-sample average, the library's defaults until the study that this benchmark led to made them Matern 5/2 and
the posterior mean) is flown at each noise level; then,
at every 20th tracking step after the first 600 s, the window of the last 200 samples (navigation positions,
measured values, the newest included) is fitted by scikit-learn's GaussianProcessRegressor with the mission's
kernel hyperparameters (configs/kernels, the 300 m days before) as Matern nu = 1.5 (the paper's)
and as nu = 2.5 (the same variance and length scales), the noise std the true one.  Printed per noise level and
estimator: the median and mean angle (rad) between the posterior mean's gradient at the vehicle (central
differences, 5 cm) and the true gradient, the std of the posterior mean off the true chlorophyll there, and a
plane through the last 20 samples (LSQ) for reference.  The track is the nu = 1.5 closed loop's, so this says
what each model reads from the same samples, not how a mission with it would fly.

Run:  python benchmarks/kernel_smoothness.py [--noise 0.001,0.01] [--data-dir ...]
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern

from bloomtrack.estimators import LSQGradientEstimator
from bloomtrack.metrics import TRACK
from bloomtrack.mission import load_config, load_world
from bloomtrack.mission.pipeline import run_pipeline
from bloomtrack.missionlog import read_log
from common import DEFAULT_DATA, OLCI_KERNEL, ROOT

# the closed loop whose windows the table was measured on (15 Dec 2026, README)
NU15_AVERAGE = ["estimator.kernel_nu=1.5", "control.measurement=average"]
STEP_H_M = 0.05  # central-difference step for the posterior mean's gradient


def gp_at(kernel, P: np.ndarray, v: np.ndarray, x: np.ndarray, noise_std: float) -> tuple[np.ndarray, float]:
    """(gradient, value) of the posterior mean at x, the window's mean removed and put back."""
    gp = GaussianProcessRegressor(kernel, alpha=noise_std**2, optimizer=None).fit(P, v - v.mean())
    h = STEP_H_M
    m = gp.predict(np.array([x + [h, 0.0], x - [h, 0.0], x + [0.0, h], x - [0.0, h], x])) + v.mean()
    return np.array([(m[0] - m[1]) / (2 * h), (m[2] - m[3]) / (2 * h)]), float(m[4])


def plane_at(P: np.ndarray, v: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, float]:
    """(gradient, value) of the library's LSQ plane through the window, at its last sample (x)."""
    lsq = LSQGradientEstimator(window=len(P))
    for (px, py), value in zip(P, v):
        g = lsq.step(float(px), float(py), float(value))
    return np.array(g), lsq.value()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--noise", default="0.001,0.01")
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    args = ap.parse_args()
    paper = ROOT / "configs" / "paper_mission.toml"
    world = load_world(load_config(paper), args.data_dir)
    k = OLCI_KERNEL
    kernels = {
        f"GP, Matern nu = {nu}": ConstantKernel(k.variance, "fixed")
        * Matern(list(k.lengthscales_m), nu=nu, length_scale_bounds="fixed")
        for nu in (1.5, 2.5)
    }
    print("| noise | estimator | gradient median (rad) | gradient mean (rad) | value off the truth (std) |")
    print("|---|---|---|---|---|")
    with TemporaryDirectory(prefix="bloomtrack-kernel-") as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # sklearn's convergence chatter: nothing is optimised here
        for noise in [float(s) for s in args.noise.split(",")]:
            overrides = [f"sensor.noise_std={noise}", "limits.max_time_s=7200", "run.seed=0", *NU15_AVERAGE]
            cfg = load_config(paper, overrides)
            r = run_pipeline(cfg, Path(tmp) / f"n{noise}", data_dir=args.data_dir, world=world, kernel=k, report=False)
            ds = read_log(r.mission.logdir)
            X = np.column_stack([ds["nav_x"].values, ds["nav_y"].values])
            v, true_v = ds["chl_measured"].values, ds["chl_true"].values
            true_g = np.column_stack([ds["grad_true_x"].values, ds["grad_true_y"].values])
            steps = [i for i in np.flatnonzero(ds["phase"].values == TRACK)[::20] if i >= 600]
            estimators = {
                **{
                    name: (lambda P, y, x, kern=kern, s=noise: gp_at(kern, P, y, x, s), 200)
                    for name, kern in kernels.items()
                },
                "LSQ, 20 samples": (plane_at, 20),
            }
            for name, (fn, n) in estimators.items():
                ang, off = [], []
                for i in steps:
                    P, y = X[i - n + 1 : i + 1], v[i - n + 1 : i + 1]
                    ok = np.isfinite(y)
                    g, value = fn(P[ok], y[ok], X[i])
                    ang.append(abs(np.angle(complex(*g) / complex(*true_g[i]))))
                    off.append(value - true_v[i])
                print(
                    f"| {noise:g} | {name} | {np.median(ang):.4f} | {np.mean(ang):.4f} | {np.std(off):.5f} |",
                    flush=True,
                )
    print(f"\n({len(steps)} windows per noise level, the last one's)")


if __name__ == "__main__":
    main()
