"""The sensitivity study's report: mean and 95 % interval per noise level and estimator, the GP-vs-LSQ test,
the two figures; read from a sweep's folder (analysis.sweep.collect), so it can be made while the sweep runs
or long after."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .sweep import collect

# what each metric can take: an interval is clipped to it (a t-interval of few seeds can reach below zero)
METRIC_RANGE = {"tracking_rms": (0.0, np.inf), "gradient_median_rad": (0.0, np.pi)}
FEW_SEEDS = 3  # fewer runs than this behind an interval: the report says it is too wide to mean much


def summarise(df: pd.DataFrame, metrics=("tracking_rms", "gradient_median_rad")) -> pd.DataFrame:
    """Mean and 95 % t-interval over seeds, per noise level and estimator, of the successful runs; the interval
    is clipped to what the metric can take (METRIC_RANGE)."""
    from scipy import stats

    ok = df[df["status"] == "ok"]
    rows = []
    for (noise, est), g in ok.groupby(["noise_std", "estimator"]):
        row = {"noise_std": noise, "estimator": est, "runs": len(g)}
        for m in metrics:
            v = g[m].dropna().to_numpy(dtype=float)
            mean = float(np.mean(v)) if v.size else np.nan
            half = float(stats.t.ppf(0.975, v.size - 1) * np.std(v, ddof=1) / np.sqrt(v.size)) if v.size > 1 else np.nan
            lo, hi = METRIC_RANGE.get(m, (-np.inf, np.inf))
            row[f"{m}_mean"] = mean
            row[f"{m}_lo"], row[f"{m}_hi"] = max(mean - half, lo), min(mean + half, hi)
        rows.append(row)
    return pd.DataFrame(rows).sort_values(["noise_std", "estimator"]).reset_index(drop=True)


ENDS = ("planned end", "circling", "other abort", "left the data", "error")


def end_of_run(status: str, end_reason: str) -> str:
    """How a run ended (one of ENDS): its plan's end (a limit of time or latitude, the plan done), circling a
    closed contour (the no-progress abort), another abort, off the data, or an error of the run."""
    if status == "error":
        return "error"
    if status == "left_data" or end_reason.startswith("left the data"):
        return "left the data"
    if end_reason.startswith("abort: no progress"):
        return "circling"
    if end_reason.startswith("abort"):
        return "other abort"
    return "planned end"


def how_runs_ended(df: pd.DataFrame) -> pd.DataFrame:
    """Per noise level and estimator, how many runs ended in each of ENDS."""
    reasons = df["end_reason"].fillna("") if "end_reason" in df else pd.Series("", index=df.index)
    ends = [end_of_run(s, str(r)) for s, r in zip(df["status"], reasons)]
    counts = pd.crosstab([df["noise_std"], df["estimator"]], pd.Categorical(ends, categories=ENDS), dropna=False)
    counts = counts.reindex(columns=list(ENDS), fill_value=0)
    counts = counts[counts.sum(axis=1) > 0]  # the (noise, estimator) pairs the sweep ran
    counts.columns.name = None
    return counts.reset_index()


def compare_gp_lsq(df: pd.DataFrame, metric: str = "gradient_median_rad") -> pd.DataFrame:
    """Per noise level: is GP's metric lower than LSQ's with 95 % confidence (one-sided Welch t-test)?"""
    from scipy import stats

    ok = df[df["status"] == "ok"]
    rows = []
    for noise, g in ok.groupby("noise_std"):
        gp = g[g["estimator"] == "gp"][metric].dropna().to_numpy(dtype=float)
        lsq = g[g["estimator"] == "lsq"][metric].dropna().to_numpy(dtype=float)
        if len(gp) > 1 and len(lsq) > 1:
            p = float(stats.ttest_ind(gp, lsq, equal_var=False, alternative="less").pvalue)
        else:
            p = np.nan
        rows.append(
            {
                "noise_std": noise,
                "gp_mean": float(np.mean(gp)) if len(gp) else np.nan,
                "lsq_mean": float(np.mean(lsq)) if len(lsq) else np.nan,
                "p_value": p,
                "gp_lower_95": bool(p < 0.05) if np.isfinite(p) else False,
            }
        )
    return pd.DataFrame(rows)


def write_study_report(results: str | Path) -> dict:
    """summary.csv, gp_vs_lsq.csv, ends.csv and the two figures of a sweep folder; returns its tables as text
    ({"tables": [(title, header, rows)], "not_ok": [...], "warnings": [...], "written": [paths]})."""
    results = Path(results)
    df = collect(results)
    summary = summarise(df)
    summary.to_csv(results / "summary.csv", index=False)
    rows = [
        (
            f"{r['noise_std']:g}",
            r["estimator"],
            str(r["runs"]),
            f"{r['tracking_rms_mean']:.4f} [{r['tracking_rms_lo']:.4f}, {r['tracking_rms_hi']:.4f}]",
            f"{r['gradient_median_rad_mean']:.3f} "
            f"[{r['gradient_median_rad_lo']:.3f}, {r['gradient_median_rad_hi']:.3f}]",
        )
        for _, r in summary.iterrows()
    ]
    tables = [
        (
            f"sweep {results}: mean [95 % interval] over seeds, successful runs",
            ("noise", "estimator", "runs", "tracking RMS (mg m-3)", "gradient median (rad)"),
            rows,
        )
    ]
    written = [results / "summary.csv"]
    cmp = compare_gp_lsq(df)
    if not cmp.empty:
        cmp.to_csv(results / "gp_vs_lsq.csv", index=False)
        written.append(results / "gp_vs_lsq.csv")
        tables.append(
            (
                "is GP's gradient error lower than LSQ's? (one-sided Welch t-test, 95 %)",
                ("noise", "GP mean (rad)", "LSQ mean (rad)", "p", "GP lower"),
                [
                    (
                        f"{r['noise_std']:g}",
                        f"{r['gp_mean']:.3f}",
                        f"{r['lsq_mean']:.3f}",
                        f"{r['p_value']:.2g}",
                        "yes" if r["gp_lower_95"] else "no",
                    )
                    for _, r in cmp.iterrows()
                ],
            )
        )
    ended = how_runs_ended(df)
    ended.to_csv(results / "ends.csv", index=False)
    written.append(results / "ends.csv")
    tables.append(
        (
            "how the runs ended",
            ("noise", "estimator", *ENDS),
            [(f"{r['noise_std']:g}", r["estimator"], *(str(int(r[e])) for e in ENDS)) for _, r in ended.iterrows()],
        )
    )
    bad = df[df["status"] != "ok"]
    written += list(plot_sweep(summary, results).values())
    few = summary[summary["runs"] < FEW_SEEDS]
    warnings = [
        f"only {r['runs']} run(s) behind the {r['estimator']} interval at noise {r['noise_std']:g}: a 95 % interval "
        f"of so few seeds is too wide to compare (or none with one); use --seeds {FEW_SEEDS + 2} or more"
        for _, r in few.iterrows()
    ]
    circling = int(ended["circling"].sum())
    if circling:
        warnings.append(
            f"{circling} run(s) ended circling a closed contour (the no-progress abort, after limits.loop_escapes "
            "loops left): their metrics are of a mission cut short"
        )
    return {
        "tables": tables,
        "not_ok": [f"{r.run_id} ({r.status})" for r in bad.itertuples()],
        "warnings": warnings,
        "written": written,
    }


def plot_sweep(summary: pd.DataFrame, out: Path) -> dict[str, Path]:
    """The paper's two figures: tracking error and gradient error against noise, one line per estimator."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = {}
    for metric, ylabel, name in (
        ("tracking_rms", "tracking error RMS (mg m$^{-3}$)", "tracking_error_vs_noise.png"),
        ("gradient_median_rad", "gradient error, median (rad)", "gradient_error_vs_noise.png"),
    ):
        fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
        for est, colour in (("gp", "tab:blue"), ("lsq", "tab:orange")):
            g = summary[(summary["estimator"] == est) & np.isfinite(summary[f"{metric}_mean"])]
            if g.empty:
                continue
            ax.plot(g["noise_std"], g[f"{metric}_mean"], "o-", color=colour, label=est.upper())
            ax.fill_between(
                g["noise_std"],
                g[f"{metric}_lo"],
                g[f"{metric}_hi"],
                color=colour,
                alpha=0.25,
                label=f"{est.upper()} 95 % interval",
            )
        if ax.lines:
            ax.set_xscale("log")
        else:
            ax.text(0.5, 0.5, "no run reached the front: no tracking metrics", ha="center", transform=ax.transAxes)
        ax.set_xlabel("sensor noise std (mg m$^{-3}$)")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        if ax.lines:
            ax.legend()
        path = Path(out) / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        figures[metric] = path
    return figures
