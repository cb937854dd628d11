"""Benchmark of the GP engine (prints its figures; not a test).

1. Online gradient: time per push + gradient of SlidingWindowGP at n = 150 and 200, against what the
   reference code does at every step (refit scikit-learn's GaussianProcessRegressor on the window and
   take the mean gradient), on the same track and samples, in one run; with the ratio.  Then the
   mission's estimator with a fixed noise against the default noise model (learned noise, position
   noise, posterior covariance every step); a received sample (a fleet's) pushed with and without the
   gradient at n = 200 and 600; with --rebuild-sweep, push + gradient by rebuild period.
2. Training: 3 days x 1000 points, 10 starts, analytic-gradient L-BFGS-B (1 and 2 workers) against
   L-BFGS-B with finite-difference gradients from the same starts; wall time and best NLL.

Run:  python benchmarks/bench_gp.py [--data-dir DIR] [--quick]
Without the real data it uses the synthetic scenario.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from bloomtrack.data import open_chlorophyll
from bloomtrack.field import Field
from bloomtrack.gp import Matern, SlidingWindowGP, train_kernel, training_days
from common import DEFAULT_DATA


def load(data_dir: Path):
    model, olci = data_dir / "finland_forecast_14_04_17_04.nc", data_dir / "finland_ocean_color_14_04_17_04.nc"
    if model.exists() and olci.exists():
        return open_chlorophyll(model), open_chlorophyll(olci), "2021-04-17", "real CMEMS (Pori, April 2021)"
    from bloomtrack.data.synthetic import generate

    scen = generate(tempfile.mkdtemp(prefix="bloomtrack-bench-"), seed=0)
    return open_chlorophyll(scen.model_path), open_chlorophyll(scen.l3_path), scen.mission_day, "synthetic scenario"


def vehicle_track(world: Field, n_steps: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """A 1 m/s track that meanders across the world, and noisy samples of it (noise 1e-3)."""
    gx, gy = world.grid_xy()
    valid = np.isfinite(world.values)
    start = np.array([np.median(gx[valid]), np.median(gy[valid])])
    heading = np.cumsum(rng.normal(0, 0.03, n_steps))
    P = start + np.cumsum(np.column_stack([np.cos(heading), np.sin(heading)]), axis=0)
    v = world.value(P)
    v = np.where(np.isfinite(v), v, 5.0) + rng.normal(0, 1e-3, n_steps)
    return P, v


def bench_online(kernel: Matern, P: np.ndarray, v: np.ndarray, n: int, ref_steps: int) -> None:
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern

    gp = SlidingWindowGP(kernel, 1e-3, window=n)
    gp.push(P[0], v[0])  # compile the numba loops (cached on disk) before timing
    gp.push(P[1], v[1])
    gp.reset()
    for i in range(n):  # fill the window first: steady state is what a mission sees
        gp.push(P[i], v[i])
    steps = len(P) - n
    t0 = time.perf_counter()
    ours = np.empty((steps, 2))
    for k, i in enumerate(range(n, len(P))):
        gp.push(P[i], v[i])
        ours[k] = gp.gradient(P[i])
    t_ours = (time.perf_counter() - t0) / steps

    sk_kernel = ConstantKernel(kernel.variance, "fixed") * Matern(
        list(kernel.lengthscales), nu=1.5, length_scale_bounds="fixed"
    )
    worst = 0.0
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, i in enumerate(range(n, n + ref_steps)):
            lo = i + 1 - n
            gpr = GaussianProcessRegressor(sk_kernel, alpha=1e-6, optimizer=None).fit(P[lo:i], v[lo:i])
            g = (kernel.grad_first(P[i][None], P[lo:i])[0] * gpr.alpha_[:, None]).sum(axis=0)
            worst = max(worst, abs(np.angle(complex(*ours[k]) / complex(*g))))
    t_ref = (time.perf_counter() - t0) / ref_steps
    print(
        f"  n = {n}: SlidingWindowGP {t_ours * 1e6:7.1f} us/step   sklearn refit {t_ref * 1e6:8.1f} us/step"
        f"   ratio {t_ref / t_ours:5.1f}x   (max angle difference {worst:.1e} rad over {ref_steps} steps;"
        f" {gp.rebuilds} rebuilds, {gp.jitter_events} jitter events)"
    )


def bench_noise_model(kernel: Matern, P: np.ndarray, v: np.ndarray, n: int) -> None:
    """The estimator a mission steps, per sample: the fixed-noise GP (push + gradient, the cost before
    the noise model) against the default (noise learned from the samples, position noise 1 m with the
    noisy-input correction, and the gradient's posterior covariance read every step, as the Kalman
    gradient filter does); interleaved passes, best of 5 each."""
    from bloomtrack.estimators import GPGradientEstimator

    def one_pass(make, with_cov: bool) -> float:
        est = make()
        for i in range(n):
            est.step(P[i, 0], P[i, 1], v[i])
        t0 = time.perf_counter()
        for i in range(n, len(P)):
            est.step(P[i, 0], P[i, 1], v[i])
            if with_cov:
                est.covariance()
        return (time.perf_counter() - t0) / (len(P) - n)

    fixed = lambda: GPGradientEstimator(kernel, 1e-3, window=n)  # noqa: E731
    learned = lambda: GPGradientEstimator(kernel, None, window=n, position_noise_m=1.0)  # noqa: E731
    best = {"fixed": np.inf, "learned": np.inf}
    for _ in range(5):
        best["fixed"] = min(best["fixed"], one_pass(fixed, False))
        best["learned"] = min(best["learned"], one_pass(learned, True))
    print(
        f"  n = {n}: fixed noise {best['fixed'] * 1e6:6.1f} us/step   learned noise + position noise + covariance "
        f"{best['learned'] * 1e6:6.1f} us/step   ratio {best['learned'] / best['fixed']:.2f}x"
    )


def bench_received(kernel: Matern, P: np.ndarray, v: np.ndarray, n: int) -> None:
    """Another vehicle's sample into the window: add (the kernel column alone) against push (the fused solve
    with the gradient), each over the same samples, alternating, best of 5 passes each."""
    best = {"push": np.inf, "add": np.inf}
    for _ in range(5):
        for how in best:
            gp = SlidingWindowGP(kernel, 1e-3, window=n)
            for i in range(n):
                gp.push(P[i], v[i])
            t0 = time.perf_counter()
            if how == "push":
                for i in range(n, len(P)):
                    gp.push(P[i], v[i])
            else:
                for i in range(n, len(P)):
                    gp.add(P[i, 0], P[i, 1], v[i])
            best[how] = min(best[how], (time.perf_counter() - t0) / (len(P) - n))
    print(
        f"  n = {n}: push {best['push'] * 1e6:6.1f} us   add {best['add'] * 1e6:6.1f} us   "
        f"ratio {best['push'] / best['add']:.2f}x"
    )


def bench_rebuild_period(kernel: Matern, P: np.ndarray, v: np.ndarray, n: int) -> None:
    """Time per push + gradient for several rebuild periods (best of 3 passes each)."""
    cells = []
    for period in sorted({16, 32, 50, 75, 100, 150, 200, SlidingWindowGP(kernel, 1e-3, window=n).rebuild_every}):
        if period >= n:
            continue
        gp = SlidingWindowGP(kernel, 1e-3, window=n, rebuild_every=period)
        for i in range(n):
            gp.push(P[i], v[i])
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for i in range(n, len(P)):
                gp.push(P[i], v[i])
                gp.gradient(P[i])
            best = min(best, (time.perf_counter() - t0) / (len(P) - n))
        cells.append(f"{period}: {best * 1e6:.1f}")
    print(f"  n = {n}, us/step by rebuild period  " + "   ".join(cells))


def bench_training(days, frame, n_starts: int) -> None:
    rows = []
    for label, kwargs in (
        ("analytic gradient, 1 worker", dict(workers=1)),
        ("analytic gradient, 2 workers", dict(workers=2)),
        ("finite differences, 2 workers", dict(workers=2, analytic_gradient=False)),
    ):
        fit = train_kernel(days, 1e-3, n_starts=n_starts, seed=0, frame=frame, **kwargs)
        evals = sum(s.evaluations for s in fit.starts)
        rows.append((label, fit))
        print(
            f"  {label:30s} {fit.wall_time_s:7.1f} s   best NLL {fit.nll:12.4f}   {evals:5d} evaluations"
            f"   variance {fit.variance:7.3f}  l = {fit.lengthscales_m[0]:7.0f} m, {fit.lengthscales_m[1]:7.0f} m"
        )
    a1, a2, fd = (f for _, f in rows)
    print(
        f"  speed-up 1 -> 2 workers {a1.wall_time_s / a2.wall_time_s:.2f}x; analytic vs finite differences "
        f"(2 workers each) {fd.wall_time_s / a2.wall_time_s:.2f}x; NLL analytic - FD = {a2.nll - fd.nll:+.2e}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--quick", action="store_true", help="fewer steps and starts")
    ap.add_argument("--online-only", action="store_true", help="skip the training benchmark")
    ap.add_argument("--rebuild-sweep", action="store_true", help="also time the online GP over rebuild periods")
    args = ap.parse_args()
    low, high, day, what = load(args.data_dir)
    print(f"data: {what}")
    rng = np.random.default_rng(0)
    world = Field.from_dataarray(high, day=day)
    P, v = vehicle_track(world, 1200 if args.quick else 3000, rng)
    kernel = Matern(54.0, (12_700.0, 12_200.0))  # about what training finds on the low-res set
    print("online gradient (push + gradient per step, steady state):")
    for n in (150, 200):
        bench_online(kernel, P, v, n, ref_steps=100 if args.quick else 300)
    print("the mission's estimator (GPGradientEstimator.step), with and without the noise model:")
    for n in (150, 200):
        bench_noise_model(kernel, P, v, n)
    print("a received sample (another vehicle's) into the window, with and without the gradient there:")
    for n in (200, 600):
        bench_received(kernel, P, v, n)
    if args.rebuild_sweep:
        print("push + gradient by rebuild period (the default: n / 4, at least 50):")
        for n in (150, 200, 600):
            bench_rebuild_period(kernel, P, v, n)
    if args.online_only:
        return
    days, frame, labels = training_days(low, day, days_before=3, n_points=1000, seed=0)
    n_starts = 4 if args.quick else 10
    print(f"training: {len(days)} days ({', '.join(labels)}) x 1000 points, {n_starts} starts:")
    bench_training(days, frame, n_starts)


if __name__ == "__main__":
    main()
