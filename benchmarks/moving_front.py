"""The moving front (prints its figures; not a test).

The 17 April 2021 OLCI map advected at --drift m/s (towards each of --bearings), a 3-hour paper
mission from the paper's start: the GP that knows the drift (samples in the drifting frame, the
course crabbed against the drift: estimator.field_drift_*) against the GP that assumes a frozen field
and against LSQ, with the frozen map as the reference; per seed, then the mean.  With --tide A, also
the map moved by an M2 tidal current of amplitude A m/s along each bearing (no mean drift): the GP
assuming a frozen field, the GP knowing the tide (estimator.field_tide_*, a tide prediction),
and LSQ.

With --images: instead, a field that changes between the daily images.  Missions on 16 April 2021 from
00:00 UTC (the 16th and 17th OLCI images are 24 h apart), straight east from the paper's start
(plan.seek = bearing; the prior front of the 14th-15th is elsewhere): the frozen 16 April map against
the images interpolated in time (environment.field_images = interpolated), GP and LSQ, and the
interpolated images drifting too.

Run:  python benchmarks/moving_front.py [--drift 0.2] [--bearings 270,0,90] [--seeds 3] [--tide 0.3] [--data-dir DIR]
      python benchmarks/moving_front.py --images [--duration-s 21600] [--seeds 3]   (--set SECTION.KEY=VALUE: every run)
"""

from __future__ import annotations

import argparse
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np

from bloomtrack.metrics import compute_metrics
from bloomtrack.mission.config import load_config
from bloomtrack.mission.pipeline import run_pipeline
from bloomtrack.missionlog import read_log
from common import DEFAULT_DATA, OLCI_KERNEL, ROOT

# what `bloomtrack train` finds on the three OLCI days before the mission day (README)
KEYS = ("tracking_rms_settled", "gradient_median_rad", "front_distance_mean_m")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drift", type=float, default=0.2)
    ap.add_argument("--bearings", default="270,0,90")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--tide", type=float, default=0.0, help="m/s amplitude of an M2 tide moving the map (0: none)")
    ap.add_argument("--images", action="store_true", help="the field interpolated between the daily images")
    ap.add_argument("--duration-s", type=float, default=None, help="s (default 10800; 21600 with --images)")
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="a setting for every run")
    args = ap.parse_args()
    duration = args.duration_s or (21600.0 if args.images else 10800.0)
    base = [f"limits.max_time_s={duration}"]
    print(f"| drift towards | case | end | {' | '.join(KEYS)} | settled vs frozen map | mission wall (s) |")
    print("|---|---|---|---|---|---|---|---|")
    with TemporaryDirectory(prefix="bloomtrack-moving-") as tmp:
        if args.images:
            day16 = base + ["data.day=2021-04-16", "data.days_before=2", "plan.seek=bearing"]
            images = day16 + ["environment.field_images=interpolated"]
            drift = [f"environment.field_drift_m_s={args.drift}", "environment.field_drift_bearing_deg=270"]
            know = [f"estimator.field_drift_m_s={args.drift}", "estimator.field_drift_bearing_deg=270"]
            cases = {
                "frozen 16 April map, GP": day16,
                "images 16-17 April interpolated, GP": images,
                "images interpolated, LSQ": images + ["estimator.kind='lsq'"],
                f"images interpolated and drifting {args.drift:g} m/s, GP knowing the drift": images + drift + know,
            }
            run_cases(cases, "-", args, tmp)
            return
        for bearing in [float(b) for b in args.bearings.split(",")]:
            drift = [f"environment.field_drift_m_s={args.drift}", f"environment.field_drift_bearing_deg={bearing}"]
            know = [f"estimator.field_drift_m_s={args.drift}", f"estimator.field_drift_bearing_deg={bearing}"]
            cases = {
                "frozen map, GP": base,
                "moving, GP assuming a frozen field": base + drift,
                "moving, GP knowing the drift": base + drift + know,
                "moving, LSQ": base + drift + ["estimator.kind='lsq'"],
            }
            if args.tide > 0:
                tide = [f"environment.field_tide_m_s={args.tide}", f"environment.field_tide_bearing_deg={bearing}"]
                knows = [f"estimator.field_tide_m_s={args.tide}", f"estimator.field_tide_bearing_deg={bearing}"]
                cases[f"tide {args.tide:g} m/s, GP"] = base + tide
                cases[f"tide {args.tide:g} m/s, GP knowing the tide"] = base + tide + knows
                cases[f"tide {args.tide:g} m/s, LSQ"] = base + tide + ["estimator.kind='lsq'"]
            run_cases(cases, f"{bearing:g}", args, tmp)


def run_cases(cases: dict, label: str, args, tmp: str) -> None:
    """Each case over the seeds; one table row of means per case, the first case the reference."""
    ref = None
    for name, ov in cases.items():
        vals, ends, wall = [], set(), 0.0
        for seed in range(args.seeds):
            cfg = load_config(ROOT / "configs" / "paper_mission.toml", ov + [f"run.seed={seed}", *args.set])
            out = Path(tmp) / f"{label}_{name.replace(' ', '_')}_{seed}"
            r = run_pipeline(cfg, out, data_dir=args.data_dir, kernel=OLCI_KERNEL, report=False)
            m = compute_metrics(read_log(r.mission.logdir))
            vals.append([m[k] if m[k] is not None else np.nan for k in KEYS])
            ends.add(r.mission.end_reason.split(" (")[0])
            wall += r.mission.wall_time_s
        mean = np.nanmean(np.array(vals, dtype=float), axis=0)
        ref = mean[0] if ref is None else ref
        cells = " | ".join(f"{v:.4f}" if k != "front_distance_mean_m" else f"{v:.1f}" for k, v in zip(KEYS, mean))
        ended = ", ".join(sorted(ends))
        print(f"| {label} | {name} | {ended} | {cells} | {mean[0] / ref:.2f}x | {wall / args.seeds:.1f} |", flush=True)


if __name__ == "__main__":
    main()
