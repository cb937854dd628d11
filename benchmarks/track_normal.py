"""How much of a tracking mission's gradient error is the vehicle's own track: per sensor noise level and
estimator, over the tracking steps of the paper mission (the library's defaults, 2 hours from the paper's
start), the median angle (rad) off the true gradient of

- the estimate that steers (grad_est, what metrics.json's gradient_median_rad is taken from) and the raw one;
- the normal to the vehicle's own track over its last k samples (the navigation positions k s apart, on the
  side of the estimate): a "gradient estimate" that reads no chlorophyll at all;

and the angle between the steering estimate and that normal.  In a closed loop the vehicle flies along the
contour its estimate gives, so an estimate can look good by pointing across the track it made itself.  Also the
std of the chlorophyll the law reads (chl_filtered) off the true chlorophyll; and, for the GP, its logged samples
replayed through the same estimator: the median predictive std at each new sample from the samples before it, and
the weight the posterior mean gives that sample (what limits its smoothing).

Run:  python benchmarks/track_normal.py [--seeds 3] [--noise 0.001,0.01,0.02] [--data-dir ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np

from bloomtrack.metrics import TRACK
from bloomtrack.mission import load_config, load_world
from bloomtrack.mission.pipeline import build_estimator, run_pipeline
from bloomtrack.missionlog import read_log
from common import DEFAULT_DATA, OLCI_KERNEL, ROOT

TRACK_SPANS = (5, 20, 60)  # samples (s at 1 Hz) over which the track's direction is taken


def wrapped(a: np.ndarray) -> np.ndarray:
    """|a| wrapped to [0, pi]."""
    return np.abs(np.angle(np.exp(1j * a)))


def track_normal_angles(ds, span: int) -> np.ndarray:
    """The bearing (rad, math convention) of the normal to the navigation track over the last `span` samples,
    on the side of the steering estimate; NaN for the first `span` rows."""
    x, y = ds["nav_x"].values, ds["nav_y"].values
    along = np.full(x.size, np.nan)
    along[span:] = np.arctan2(y[span:] - y[:-span], x[span:] - x[:-span])
    est = np.arctan2(ds["grad_est_y"].values, ds["grad_est_x"].values)
    left, right = along + np.pi / 2, along - np.pi / 2
    return np.where(wrapped(left - est) <= wrapped(right - est), left, right)


def closed_loop_figures(ds) -> dict:
    """Median angles (rad) over the tracking steps: steering and raw estimates and the track normals off the true
    gradient, and the steering estimate off each track normal."""
    tracking = ds["phase"].values == TRACK
    true = np.arctan2(ds["grad_true_y"].values, ds["grad_true_x"].values)
    est = np.arctan2(ds["grad_est_y"].values, ds["grad_est_x"].values)
    raw = np.arctan2(ds["grad_raw_y"].values, ds["grad_raw_x"].values)
    out = {"est": np.nanmedian(wrapped(est - true)[tracking]), "raw": np.nanmedian(wrapped(raw - true)[tracking])}
    for span in TRACK_SPANS:
        normal = track_normal_angles(ds, span)
        out[f"track{span}"] = np.nanmedian(wrapped(normal - true)[tracking])
        out[f"est~track{span}"] = np.nanmedian(wrapped(est - normal)[tracking])
    out["chl off"] = np.nanstd((ds["chl_filtered"].values - ds["chl_true"].values)[tracking])
    return out


def gp_prediction(ds, estimator) -> tuple[float, float]:
    """The logged samples (at the navigation positions, where the GP took them) through a fresh estimator of the
    same config: medians over the tracking steps of the predictive std at each sample from those before it, and
    of the weight var / (var + noise^2) the posterior mean gives the sample."""
    tracking = ds["phase"].values == TRACK
    x, y, v = ds["nav_x"].values, ds["nav_y"].values, ds["chl_measured"].values
    std, gain = [], []
    for i in range(v.size):
        if np.isfinite(v[i]) and estimator.step(float(x[i]), float(y[i]), float(v[i])) is not None and tracking[i]:
            # the posterior variance with the sample is (1 - w) var = w s^2, w = var / (var + s^2) its weight
            post, noise2 = estimator.gp.value_at_last()[1], estimator.gp.noise_std**2
            w = post / noise2
            std.append(np.sqrt(post / (1.0 - w)) if w < 1.0 else np.inf)
            gain.append(w)
    return float(np.median(std)), float(np.median(gain))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--noise", default="0.001,0.01,0.02")
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="a setting for every run")
    args = ap.parse_args()
    paper = ROOT / "configs" / "paper_mission.toml"
    world = load_world(load_config(paper), args.data_dir)
    cols = ["est", "raw", *[f"track{s}" for s in TRACK_SPANS], *[f"est~track{s}" for s in TRACK_SPANS], "chl off"]
    cols_gp = ["GP predictive std", "GP weight of the new sample"]
    print("| noise | estimator | " + " | ".join(cols + cols_gp) + " |")
    print("|---|---|" + "---|" * (len(cols) + len(cols_gp)))
    with TemporaryDirectory(prefix="bloomtrack-track-normal-") as tmp:
        for noise in [float(v) for v in args.noise.split(",")]:
            for kind in ("gp", "lsq"):
                runs = []
                for seed in range(args.seeds):
                    overrides = [f"estimator.kind={kind}", f"sensor.noise_std={noise}", f"run.seed={seed}",
                                 f"limits.max_time_s={args.hours * 3600.0}", *args.set]  # fmt: skip
                    cfg = load_config(paper, overrides)
                    r = run_pipeline(cfg, Path(tmp) / f"{kind}_{noise}_{seed}", data_dir=args.data_dir, world=world,
                                     kernel=OLCI_KERNEL, report=False)  # fmt: skip
                    ds = read_log(r.mission.logdir)
                    runs.append(closed_loop_figures(ds))
                    if kind == "gp":
                        runs[-1].update(zip(cols_gp, gp_prediction(ds, build_estimator(cfg, OLCI_KERNEL, world))))
                means = [np.mean([run[c] for run in runs]) for c in cols]
                means_gp = [f"{np.mean([run[c] for run in runs]):.4f}" if kind == "gp" else "-" for c in cols_gp]
                cells = [f"{m:.4f}" for m in means] + means_gp
                print(f"| {noise:g} | {kind} | " + " | ".join(cells) + " |", flush=True)
    print(f"\n(means over {args.seeds} seeds of each run's median; trackN: the normal to the last N s of track)")


if __name__ == "__main__":
    main()
