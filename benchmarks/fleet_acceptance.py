"""A fleet against one vehicle (prints its figures; not a test).

The paper's mission on the 17 April 2021 map: three vehicles for --hours each (vehicle 0 at the
paper's start; the others deployed 500 m on the low side of the day's front, --spacing m and twice
that further along it, the way the single vehicle follows it), against one vehicle for three times as long
(equal vehicle-hours), over --seeds seeds.  Fleet variants: sharing samples and positions (the
default), three independent vehicles (nothing shared, no spacing control), and sharing over a bad
link (50 % of the batches lost, 30 s delay); the sharing fleet again with its vehicles in forked
processes, one per core, instead of in turns in one process (fleet.parallel: the same tracks); a level-set
formation (one start, the vehicles on delta_ref and 0.5 below and above it), and a tighter one (0.15 below
and above) whose GPs re-fit their kernel online on the pooled samples, each against the same formation
sharing nothing; three vehicles deployed together (200 m apart at the paper's start), with one follow side
or each following the front away from its nearest neighbour (fleet.follow_away); and a pair deployed
together following away from each other with the third vehicle twice --spacing along the front (sharing,
sharing nothing, over the bad link).  Per variant:
gradient error median (all vehicles' tracking steps), front length within 500 m of a track per hour,
its share of the front in the region, minimum separation, wall time; then the Welch tests and ratios
the issue asks for.

Run:  python benchmarks/fleet_acceptance.py [--seeds 10] [--hours 2] [--spacing 3000] [--noise 0.001]
      [--data-dir DIR] [--cases NAME] [--set SECTION.KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
from scipy import stats

from bloomtrack.mission.config import load_config
from bloomtrack.mission.fleet import fleet_parallelism, fleet_starts, run_fleet
from bloomtrack.mission.fleet_metrics import fleet_metrics
from bloomtrack.mission.pipeline import load_world, run_pipeline
from common import DEFAULT_DATA, OLCI_KERNEL, ROOT

# what `bloomtrack train` finds on the three OLCI days before the mission day (README)


def starts_along_front(world, cfg, n: int, spacing_m: float, offset_m: float = 500.0) -> str:
    """The paper's start, then n - 1 points spacing_m apart along the day's front (the way the paper's
    vehicle follows it), each offset_m towards lower chlorophyll: a TOML list of [lon, lat]."""
    sx, sy = world.frame.to_xy_scalar(cfg.start.lon, cfg.start.lat)
    line = min(world.front(cfg.control.delta_ref), key=lambda f: np.hypot(*(f.xy - [sx, sy]).T).min())
    xy = line.xy
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    k = int(np.argmin(np.hypot(*(xy - [sx, sy]).T)))
    out = [[cfg.start.lon, cfg.start.lat]]
    for m in range(1, n):
        p = xy[int(np.clip(np.searchsorted(s, s[k] - m * spacing_m), 0, len(xy) - 1))]
        g = world.gradient(p)
        q = p - offset_m * g / np.hypot(*g)
        out.append([round(float(v), 6) for v in world.frame.to_lonlat_scalar(*q)])
    return "[" + ", ".join(f"[{a}, {b}]" for a, b in out) + "]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--spacing", type=float, default=10000.0, help="m along the front between deployments")
    ap.add_argument("--noise", type=float, default=1e-3, help="sensor noise std (mg m-3; the paper's 1e-3)")
    ap.add_argument("--data-dir", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--cases", default="", help="only the fleet cases whose name contains this (and one vehicle)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="a setting for every run")
    args = ap.parse_args()
    T = args.hours * 3600.0
    noise = [f"sensor.noise_std={args.noise}", *args.set]  # with the --set settings: for every run
    paper = ROOT / "configs" / "paper_mission.toml"
    world = load_world(load_config(paper), args.data_dir)
    starts = starts_along_front(world, load_config(paper), 3, args.spacing)
    fleet = ["fleet.vehicles=3", f"fleet.starts={starts}", f"fleet.spacing_m={min(args.spacing, 3000.0)}"]
    formation = ["fleet.vehicles=3", "fleet.start_spacing_m=200.0", "fleet.delta_ref_offsets=[0.0, -0.5, 0.5]",
                 "fleet.spacing_gain=0.0"]  # fmt: skip
    # a tighter formation (contours delta_ref -+ 0.15, about 100 m apart) whose GPs re-fit their kernel on the
    # pooled samples every minute, with room in the window for the others' samples (600: own 200 and theirs)
    tight = ["fleet.vehicles=3", "fleet.start_spacing_m=60.0", "fleet.delta_ref_offsets=[0.0, -0.15, 0.15]",
             "fleet.spacing_gain=0.0"]  # fmt: skip
    together = ["fleet.vehicles=3", "fleet.start_spacing_m=200.0"]
    refit = ["estimator.refit_kernel_s=60.0", "estimator.window=600"]
    # a pair deployed together at the paper's start that follows the front both ways, and the third vehicle
    # where the others' starts put their furthest: each stretch of front its own, the pair sharing at first
    pair = fleet_starts(load_config(paper, ["fleet.vehicles=2", "fleet.start_spacing_m=200.0"]), world.frame)
    pair_and_one = [f"fleet.starts={json.dumps([list(pair[0]), list(pair[1]), json.loads(starts)[2]])}",
                    "fleet.vehicles=3", "fleet.follow_away=true"]  # fmt: skip
    lossy = ["fleet.link_loss=0.5", "fleet.link_delay_s=30.0"]
    variants = {
        "fleet of 3, sharing": fleet,
        # the same missions with the vehicles in forked processes, one per core (the default: in turns), for the cost
        "fleet of 3, sharing, in processes": fleet + ["fleet.parallel=processes"],
        "3 independent vehicles": fleet + ["fleet.share_samples=false", "fleet.spacing_gain=0.0"],
        "fleet of 3, 50 % loss, 30 s delay": fleet + lossy,
        # a level-set formation: one start, 200 m apart, tracking delta_ref - 0.5, delta_ref, delta_ref + 0.5
        "formation across the front": formation,
        "formation, 50 % loss, 30 s delay": formation + lossy,
        "formation, nothing shared": formation + ["fleet.share_samples=false"],
        "tight formation, kernel re-fitted online": tight + refit,
        "tight formation, re-fitted, 50 % loss, 30 s delay": tight + refit + lossy,
        "tight formation, nothing shared": tight + ["fleet.share_samples=false"],
        # deployed together at the paper's start, 200 m apart: one follow side for all, or at the first
        # engagement the side that leads away from the nearest vehicle (fleet.follow_away)
        "deployed together": together,
        "deployed together, following away from each other": together + ["fleet.follow_away=true"],
        "a pair following away, one further along": pair_and_one,
        "a pair following away, one further along, nothing shared": pair_and_one + ["fleet.share_samples=false"],
        "a pair following away, one further along, 50 % loss, 30 s delay": pair_and_one + lossy,
    }
    variants = {name: ov for name, ov in variants.items() if args.cases in name}
    rows = {name: [] for name in ["one vehicle, 3x as long", "one vehicle, as long", *variants]}
    with TemporaryDirectory(prefix="bloomtrack-fleet-") as tmp:
        for seed in range(args.seeds):
            for name, hours in (("one vehicle, 3x as long", 3 * T), ("one vehicle, as long", T)):
                cfg = load_config(paper, [f"limits.max_time_s={hours}", f"run.seed={seed}", *noise])
                t0 = time.perf_counter()
                r = run_pipeline(cfg, Path(tmp) / f"{name}_{seed}", data_dir=args.data_dir, world=world,
                                 kernel=OLCI_KERNEL, report=False)  # fmt: skip
                wall = time.perf_counter() - t0
                m = fleet_metrics([r.mission.logdir], world, cfg.control.delta_ref)
                rows[name].append((m, wall))
            for name, ov in variants.items():
                cfg = load_config(paper, ov + [f"limits.max_time_s={T}", f"run.seed={seed}", *noise])
                t0 = time.perf_counter()
                r = run_fleet(cfg, Path(tmp) / f"{name}_{seed}".replace(" ", "_"), data_dir=args.data_dir,
                              kernel=OLCI_KERNEL, world=world, report=False)  # fmt: skip
                wall = time.perf_counter() - t0  # the simulation alone, as for the single vehicle
                rows[name].append((fleet_metrics(r.logdirs, world, cfg.control.delta_ref), wall))
            print(f"seed {seed} done", flush=True)
    print()
    print("| case | gradient median (rad) | front covered per hour (m) | share of the front | min separation (m) | "
          "vehicles reaching the front | wall (s) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    summary = {}
    for name, runs in rows.items():
        g = np.array([m["gradient_median_rad"] for m, _ in runs], dtype=float)
        c = np.array([m["front_covered_m_per_h"] for m, _ in runs])
        sh = np.array([m["front_share_covered"] for m, _ in runs])
        sep = [m["min_separation_m"] for m, _ in runs]
        reached = np.mean([sum(bool(p["reached_front"]) for p in m["per_vehicle"]) for m, _ in runs])
        wall = np.mean([w for _, w in runs])
        summary[name] = (g, c, sep, wall)
        sep_text = "-" if sep[0] is None else f"{min(sep):.0f}"
        print(f"| {name} | {g.mean():.4f} +- {g.std(ddof=1) if len(g) > 1 else 0:.4f} | {c.mean():.0f} | "
              f"{sh.mean():.2f} | {sep_text} | {reached:.1f} | {wall:.1f} |")  # fmt: skip
    one_g, one_c, _, _ = summary["one vehicle, 3x as long"]
    if "deployed together" in summary and "deployed together, following away from each other" in summary:
        tg_g, tg_c, _, _ = summary["deployed together"]
        aw_g, aw_c, aw_sep, _ = summary["deployed together, following away from each other"]
        pv = stats.ttest_ind(aw_g, tg_g, equal_var=False, alternative="less").pvalue if len(aw_g) > 1 else np.nan
        print(f"\ndeployed together: front per hour against one vehicle {tg_c.mean() / one_c.mean():.2f}x, following "
              f"away {aw_c.mean() / one_c.mean():.2f}x ({aw_c.mean() / tg_c.mean():.2f}x the one-side fleet); gradient "
              f"{aw_g.mean():.4f} against {tg_g.mean():.4f}, p = {pv:.3g}; "
              f"minimum separation {min(aw_sep):.0f} m")  # fmt: skip
    pa = "a pair following away, one further along"
    if all(name in summary for name in (pa, f"{pa}, nothing shared", f"{pa}, 50 % loss, 30 s delay")):
        pa_g, pa_c, pa_sep, _ = summary[pa]
        tests = (("below one vehicle's", pa_g, one_g),
                 ("below the same vehicles sharing nothing", pa_g, summary[f"{pa}, nothing shared"][0]),
                 ("over the bad link, below the same sharing nothing", summary[f"{pa}, 50 % loss, 30 s delay"][0],
                  summary[f"{pa}, nothing shared"][0]))  # fmt: skip
        print(f"\n{pa}: front per hour against one vehicle {pa_c.mean() / one_c.mean():.2f}x; minimum separation "
              f"{min(pa_sep):.0f} m")  # fmt: skip
        for text, a, b in tests:
            pv = stats.ttest_ind(a, b, equal_var=False, alternative="less").pvalue if len(a) > 1 else np.nan
            print(f"  gradient error {text}: {a.mean():.4f} against {b.mean():.4f}, p = {pv:.3g}")
    if args.cases:
        return
    fl_g, fl_c, fl_sep, fl_wall = summary["fleet of 3, sharing"]
    lossy_g = summary["fleet of 3, 50 % loss, 30 s delay"][0]
    ind_g = summary["3 independent vehicles"][0]
    print()
    p = stats.ttest_ind(fl_g, one_g, equal_var=False, alternative="less").pvalue if len(fl_g) > 1 else np.nan
    print(f"fleet gradient error below one vehicle's (equal vehicle-hours): p = {p:.3g}")
    print(f"front length per hour, fleet / one vehicle: {fl_c.mean() / one_c.mean():.2f}x (target >= 2.5x)")
    limit = load_config(paper, variants["fleet of 3, sharing"]).fleet.min_separation_m
    print(f"minimum separation {min(fl_sep):.0f} m against the limit {limit:g} m")
    p2 = stats.ttest_ind(lossy_g, ind_g, equal_var=False, alternative="less").pvalue if len(lossy_g) > 1 else np.nan
    print(f"lossy fleet gradient error below three independent vehicles': p = {p2:.3g}")
    one_wall = summary["one vehicle, as long"][3]
    parallel = fleet_parallelism(load_config(paper, variants["fleet of 3, sharing"]))
    print(f"cost: fleet {fl_wall:.1f} s against one vehicle for as long {one_wall:.1f} s = {fl_wall / one_wall:.2f}x "
          f"(the vehicles as {parallel}, {os.cpu_count()} cores)")  # fmt: skip
    th_g, _, _, th_wall = summary["fleet of 3, sharing, in processes"]
    print(f"cost with the vehicles in processes, one per core: {th_wall:.1f} s = {th_wall / one_wall:.2f}x; "
          f"same gradient errors as in turns: {bool(np.array_equal(th_g, fl_g))}")  # fmt: skip
    fm_g = summary["formation across the front"][0]
    p3 = stats.ttest_ind(fm_g, one_g, equal_var=False, alternative="less").pvalue if len(fm_g) > 1 else np.nan
    print(f"formation gradient error below one vehicle's: p = {p3:.3g}")
    lossy_fm = summary["formation, 50 % loss, 30 s delay"][0]
    alone_fm = summary["formation, nothing shared"][0]
    p4 = stats.ttest_ind(lossy_fm, alone_fm, equal_var=False, alternative="less").pvalue if len(fm_g) > 1 else np.nan
    print(f"lossy formation gradient error below the same formation sharing nothing: p = {p4:.3g}")
    rf_g, _, rf_sep, rf_wall = summary["tight formation, kernel re-fitted online"]
    rf_lossy = summary["tight formation, re-fitted, 50 % loss, 30 s delay"][0]
    rf_alone, _, _, alone_wall = summary["tight formation, nothing shared"]
    tests = (("re-fitting tight formation below one vehicle's", rf_g, one_g),
             ("re-fitting tight formation below the same formation sharing nothing", rf_g, rf_alone),
             ("lossy re-fitting tight formation below the same sharing nothing", rf_lossy, rf_alone))  # fmt: skip
    for text, a, b in tests:
        pv = stats.ttest_ind(a, b, equal_var=False, alternative="less").pvalue if len(a) > 1 else np.nan
        print(f"{text}: {a.mean():.4f} against {b.mean():.4f}, p = {pv:.3g}")
    print(f"tight formation: minimum separation {min(rf_sep):.0f} m; cost {rf_wall:.1f} s re-fitting against "
          f"{alone_wall:.1f} s sharing nothing ({rf_wall / one_wall:.2f}x one vehicle)")  # fmt: skip


if __name__ == "__main__":
    main()
