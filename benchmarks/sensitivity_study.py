"""The paper's sensitivity study both ways: GP vs LSQ gradient error over sensor noise, on Dask.

Each variant is one sweep folder (resumable: a rerun skips what is done):
- default: the library's defaults for both estimators (Kalman gradient filter, the law reading each estimator's
  chlorophyll at the vehicle: the GP's posterior mean, the LSQ plane's value; GP: Matern 5/2, learned noise,
  kernel trained on the previous days of the 300 m product);
- average: the same, the law reading the paper's average of the last 3 samples (control.measurement =
  "average");
- matern32: the default GP as a Matern 3/2 (the paper's, estimator.kernel_nu = 1.5), and with the average too;
- gradient filter off (the raw estimates steer): LSQ, and the GP with its noise parameter learned /
  equal to the true sensor noise / fixed at 1e-3 (the reference code's convention), each with the
  high-res (300 m) and the low-res (model, 2 km) kernel.
Every GP variant is compared with the LSQ run under the same filter, per noise level, by the one-sided
Welch t-test on the per-run median gradient error (H1: GP lower), 95 %.

    python benchmarks/sensitivity_study.py [--data-dir DIR] -o out/study
        [--variants default/lsq,default/gp] [--noise 0.01,0.02] [--set estimator.window=400]

prints the table and writes OUT/study.csv and OUT/gradient_error_by_variant.png.  --quick runs
3 seeds x 3 noise levels x 1 h (for a look, not for figures).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from bloomtrack.analysis.sweep import Cluster, collect, grid, run_sweep, study_kernel
from bloomtrack.analysis.sweep_report import summarise
from bloomtrack.mission import load_config
from bloomtrack.mission.pipeline import load_world

ROOT = Path(__file__).resolve().parents[1]
OFF = {"control.gradient_filter": "lowpass", "control.gradient_alpha": 0.0}
LOW_RES = {"data.training": "finland_forecast_14_04_17_04.nc"}
# name: (estimator, overrides, gp_noise)
VARIANTS = {
    "default/lsq": ("lsq", {}, "config"),
    "default/gp": ("gp", {}, "config"),
    # the defaults, the law reading the paper's average of the last samples instead of the estimator's value
    "average/lsq": ("lsq", {"control.measurement": "average"}, "config"),
    "average/gp": ("gp", {"control.measurement": "average"}, "config"),
    # the GP as the paper's Matern 3/2 (compared with default/lsq), and with the average (with average/lsq)
    "matern32/gp": ("gp", {"estimator.kernel_nu": 1.5}, "config"),
    "matern32 average/gp": ("gp", {"estimator.kernel_nu": 1.5, "control.measurement": "average"}, "config"),
    "off/lsq": ("lsq", OFF, "config"),
    "off/gp high-res learned": ("gp", OFF, "config"),
    "off/gp high-res true": ("gp", OFF, "true"),
    "off/gp high-res 1e-3": ("gp", {**OFF, "estimator.noise_std": 1e-3}, "config"),
    "off/gp low-res learned": ("gp", {**OFF, **LOW_RES}, "config"),
    "off/gp low-res true": ("gp", {**OFF, **LOW_RES}, "true"),
    "off/gp low-res 1e-3": ("gp", {**OFF, **LOW_RES, "estimator.noise_std": 1e-3}, "config"),
}

# the LSQ variant a GP variant is compared with, where it is not the same group's
LSQ_OF = {"matern32": "default/lsq", "matern32 average": "average/lsq"}


def folder(out: Path, name: str) -> Path:
    return out / name.replace("/", "_").replace(" ", "_")


def welch(gp: np.ndarray, lsq: np.ndarray) -> float:
    if len(gp) < 2 or len(lsq) < 2:
        return float("nan")
    return float(stats.ttest_ind(gp, lsq, equal_var=False, alternative="less").pvalue)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-dir", type=Path, required=True)
    ap.add_argument("-o", "--out", type=Path, default=Path("out/study"))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--noise", default="0.001,0.005,0.01,0.02,0.05,0.1")
    ap.add_argument("--duration-s", type=float, default=7200.0)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--variants", default="", help="comma-separated names (default: all)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="a setting for every variant, as on the command line (give a new -o: the folders resume)",
    )
    a = ap.parse_args()
    seeds, noise, duration = a.seeds, [float(v) for v in a.noise.split(",")], a.duration_s
    if a.quick:
        seeds, noise, duration = 3, [0.001, 0.01, 0.1], 3600.0
    names = [v.strip() for v in a.variants.split(",") if v.strip()] or list(VARIANTS)
    base = load_config(ROOT / "configs" / "paper_mission.toml", a.set)
    world = load_world(base, a.data_dir)
    a.out.mkdir(parents=True, exist_ok=True)
    tables = {}
    t0 = time.perf_counter()
    with Cluster(None, a.workers) as cluster:
        for name in names:
            est, overrides, gp_noise = VARIANTS[name]
            cfg = base.set(overrides, name) if overrides else base
            out = folder(a.out, name)
            out.mkdir(parents=True, exist_ok=True)
            say = lambda s, name=name: print(f"{name}: {s}", flush=True)  # noqa: E731
            kernel = study_kernel(cfg, [est], out, a.data_dir, world, say)
            specs = grid(noise, [est], seeds)
            t = time.perf_counter()

            def progress(done, total, row, name=name, t=t):
                if row and (done % 10 == 0 or done == total):
                    print(f"{name}: {done}/{total} runs ({time.perf_counter() - t:.0f} s)", flush=True)

            run_sweep(
                cfg,
                specs,
                out,
                kernel=kernel,
                data_dir=str(a.data_dir),
                duration_s=duration,
                client=cluster.client,
                progress=progress,
                gp_noise=gp_noise,
            )
            df = collect(out)
            tables[name] = df[df["noise_std"].isin(noise) & df["seed"].lt(seeds)]
    rows = []
    for name in names:
        if "/lsq" in name:
            continue
        group = name.split("/")[0]
        lsq_name = LSQ_OF.get(group, group + "/lsq")
        gp, lsq = tables[name], tables.get(lsq_name)
        for n in noise:
            g = gp[(gp["noise_std"] == n) & (gp["status"] == "ok")]["gradient_median_rad"].dropna().to_numpy()
            row = {"variant": name, "noise_std": n, "gp_runs": len(g), "gp_mean": g.mean() if len(g) else np.nan}
            if len(g) > 1:
                row["gp_half95"] = stats.t.ppf(0.975, len(g) - 1) * g.std(ddof=1) / np.sqrt(len(g))
            if lsq is not None:
                m = lsq[(lsq["noise_std"] == n) & (lsq["status"] == "ok")]["gradient_median_rad"].dropna().to_numpy()
                row.update(lsq_runs=len(m), lsq_mean=m.mean() if len(m) else np.nan, p_gp_lower=welch(g, m))
                if len(m) > 1:
                    row["lsq_half95"] = stats.t.ppf(0.975, len(m) - 1) * m.std(ddof=1) / np.sqrt(len(m))
                # and the other way: is GP higher than LSQ with 95 % confidence ("no worse" fails)?
                row["p_gp_higher"] = welch(m, g)
            rows.append(row)
    res = pd.DataFrame(rows)
    res.to_csv(a.out / "study.csv", index=False)
    print(f"\n{seeds} seeds, {duration:.0f} s missions, gradient median error (rad), mean +- 95 % half-interval")
    print(f"{'variant':26s} {'noise':>6s} {'GP':>17s} {'LSQ':>17s} {'p(GP<LSQ)':>10s} {'p(GP>LSQ)':>10s}")
    for r in res.itertuples():
        print(
            f"{r.variant:26s} {r.noise_std:6g} {r.gp_mean:8.4f} +-{getattr(r, 'gp_half95', np.nan):6.4f}"
            f" {r.lsq_mean:8.4f} +-{getattr(r, 'lsq_half95', np.nan):6.4f} {r.p_gp_lower:10.2g} {r.p_gp_higher:10.2g}"
        )
    plot(tables, a.out / "gradient_error_by_variant.png")
    print(f"\nwrote {a.out}/study.csv and gradient_error_by_variant.png in {time.perf_counter() - t0:.0f} s")


def plot(tables: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharey=True, constrained_layout=True)
    panels = (("default", "average", "matern32", "matern32 average"), ("off",))
    for ax, groups in zip(axes, panels):
        for name, df in tables.items():
            group, rest = name.split("/", 1)
            if group not in groups:
                continue
            s = summarise(df)
            s = s[np.isfinite(s["gradient_median_rad_mean"])]
            style = ("k:" if group == "average" else "k--") if rest == "lsq" else ("o:" if "average" in group else "o-")
            label = rest if group in ("default", "off") else f"{rest}, {group}"
            line = ax.plot(s["noise_std"], s["gradient_median_rad_mean"], style, label=label)[0]
            ax.fill_between(
                s["noise_std"],
                s["gradient_median_rad_lo"],
                s["gradient_median_rad_hi"],
                color=line.get_color(),
                alpha=0.2,
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("sensor noise std (mg m$^{-3}$)")
        ax.set_title("library defaults (Kalman gradient filter)" if "default" in groups else "gradient filter off")
        ax.grid(True, which="both", alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8)
    axes[0].set_ylabel("gradient error, per-run median (rad); 95 % interval over seeds")
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
