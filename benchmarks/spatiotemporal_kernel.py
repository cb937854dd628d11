"""A space-time kernel learned from the previous days, and what it changes in the tracker (prints its
figures; not a test).

1. The time length scale tau of a separable kernel k_s(x - x') k_t(t - t') (Matern 3/2 in time), by
   maximum likelihood over the three days before 17 April 2021 jointly, the spatial kernel held at
   what `bloomtrack train` finds per day (configs/kernels), on --cells cells seen on all three days:
   the 300 m OLCI product and the 2 km model.  Beside it, the likelihood of independent days (what
   the per-day training assumes) and of one persistent field.
2. Offline, on the windows of a paper mission (the GP, --hours, the frozen 17 April map and the same
   map drifting at 0.2 m/s): the GP mean gradient at the newest sample from the window's 200
   samples with the spatial kernel (the online GP's) and with the space-time kernel; the angle
   between the two, and each one's error against the true gradient.

Run:  python benchmarks/spatiotemporal_kernel.py [--cells 400] [--hours 2] [--data-dir DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from bloomtrack.data.loader import open_chlorophyll
from bloomtrack.geo import LocalFrame
from bloomtrack.gp.training import fit_time_scale, matern32_time, time_scale_cells
from bloomtrack.logschema import PHASE
from bloomtrack.metrics import angle_between
from bloomtrack.mission.config import load_config
from bloomtrack.mission.pipeline import run_pipeline
from bloomtrack.missionlog import read_log
from common import DEFAULT_DATA, LOW_RES_KERNEL, OLCI_KERNEL, ROOT


def learn(path: Path, kernel_fit, n_cells: int, seed: int = 0):
    """The time scale on the three days before 17 April of one file."""
    da = open_chlorophyll(path)
    frame = LocalFrame.centred_on(float(da.lon.min()), float(da.lon.max()), float(da.lat.min()), float(da.lat.max()))
    X, Y, t_s = time_scale_cells(da, "2021-04-17", n_cells=n_cells, frame=frame, seed=seed)
    return fit_time_scale(X, Y, t_s, kernel_fit.kernel, kernel_fit.noise_std)


def window_gradients(ds, kernel, tau_s: float, noise_std: float, window: int = 200, every: int = 60):
    """(spatial, space-time, true) gradients at every `every`-th tracking step from its last `window` samples."""
    x, y, t = ds["nav_x"].values, ds["nav_y"].values, ds["time"].values
    chl = ds["chl_measured"].values
    track = np.flatnonzero(ds["phase"].values == PHASE.track)
    out = []
    for k in track[track >= window][::every]:
        sl = slice(k - window + 1, k + 1)
        P, v, tt = np.column_stack([x[sl], y[sl]]), chl[sl], t[sl]
        ok = np.isfinite(v) & np.all(np.isfinite(P), axis=1)
        P, v, tt = P[ok], v[ok], tt[ok]
        Ks = kernel(P)
        dK = kernel.grad_first(P[-1:], P)[0]  # (n, 2)
        grads = []
        for Kt in (np.ones_like(Ks), matern32_time(np.subtract.outer(tt, tt), tau_s)):
            K = Ks * Kt
            K[np.diag_indices_from(K)] += noise_std**2
            alpha = cho_solve(cho_factor(K, lower=True), v)
            grads.append((dK * (Kt[-1][:, None] * alpha[:, None])).sum(axis=0))
        out.append((*grads, [ds["grad_true_x"].values[k], ds["grad_true_y"].values[k]]))
    a = np.array(out)
    return a[:, 0], a[:, 1], a[:, 2]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=400)
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    args = ap.parse_args()
    fits = {}
    print("| product | cells x days | tau (h) | corr. at 1 day | corr. at 200 s | NLL tau | NLL independent", end="")
    print(" | NLL one field |")
    print("|---|---|---|---|---|---|---|---|")
    for name, file, kf in (
        ("OLCI 300 m", "finland_ocean_color_14_04_17_04.nc", OLCI_KERNEL),
        ("model 2 km", "finland_forecast_14_04_17_04.nc", LOW_RES_KERNEL),
    ):
        f = fits[name] = learn(args.data_dir / file, kf, args.cells)
        print(
            f"| {name} | {f.n_cells} x {len(f.day_times_s)} | {f.tau_s / 3600:.1f} | {f.correlation(86_400.0):.3f} | "
            f"{1 - f.correlation(200.0):.1e} below 1 | {f.nll:.0f} | {f.nll_independent_days:.0f} | "
            f"{f.nll_persistent:.0f} |",
            flush=True,
        )
    tau = fits["OLCI 300 m"].tau_s
    print(f"\nthe online GP's window against the space-time kernel (tau {tau / 3600:.1f} h), paper mission, GP:")
    print("| world | windows | angle spatial vs space-time (rad), median / max | error spatial | error space-time |")
    print("|---|---|---|---|---|")
    drift = ["environment.field_drift_m_s=0.2", "environment.field_drift_bearing_deg=270"]
    with TemporaryDirectory(prefix="bloomtrack-st-") as tmp:
        for world, ov in (("frozen 17 April map", []), ("the map drifting 0.2 m/s west", drift)):
            cfg = load_config(ROOT / "configs" / "paper_mission.toml", [f"limits.max_time_s={args.hours * 3600}", *ov])
            r = run_pipeline(cfg, Path(tmp) / world[:6], data_dir=args.data_dir, kernel=OLCI_KERNEL, report=False)
            ds = read_log(r.mission.logdir)
            gs, gst, gt = window_gradients(ds, OLCI_KERNEL.kernel, tau, cfg.sensor.noise_std)
            between = angle_between(gs, gst)
            print(
                f"| {world} | {len(gs)} | {np.median(between):.2e} / {np.max(between):.2e} | "
                f"{np.median(angle_between(gs, gt)):.4f} | {np.median(angle_between(gst, gt)):.4f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
