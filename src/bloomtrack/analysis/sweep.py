"""The sensitivity study at scale: GP vs LSQ over sensor noise, one mission per (noise, estimator, seed), on Dask.

- Every run is the mission config with sensor.noise_std, estimator.kind and run.seed set, the
  measurement moving-average filter off (as the paper does for this study) and the duration capped.
- The kernel is trained once, before any run is submitted, and shipped to the workers with the runs.
- Runs go to a Dask cluster: a LocalCluster sized to the machine by default, or any running
  scheduler.  A run that raises, or whose vehicle leaves the data before the end, is recorded with
  its status and error and does not stop the sweep.
- Each finished run is written at once as its own Parquet file (temporary file, then rename), so a
  sweep that is killed and started again skips what is done and completes the rest; `collect`
  reads them back as one table.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import traceback
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

RUNS_DIR = "runs"
SPEC_FILE = "sweep.json"


@dataclass(frozen=True)
class RunSpec:
    noise_std: float
    estimator: str
    seed: int

    @property
    def run_id(self) -> str:
        return f"{self.estimator}_noise{self.noise_std:.6g}_seed{self.seed}"


def kernel_payload(fit) -> dict:
    """The parts of a KernelFit a worker needs (no per-start records), as plain data."""
    return {"variance": fit.variance, "lengthscales_m": tuple(fit.lengthscales_m),
            "lengthscales_deg": fit.lengthscales_deg, "nll": fit.nll, "noise_std": fit.noise_std,
            "n_points_per_day": list(fit.n_points_per_day)}


def parse_duration(text: str) -> float:
    """'6h', '30min', '90s', '3600' -> seconds."""
    t = text.strip().lower()
    for suffix, factor in (("min", 60.0), ("h", 3600.0), ("s", 1.0), ("d", 86400.0)):
        if t.endswith(suffix):
            t, scale = t[: -len(suffix)], factor
            break
    else:
        scale = 1.0
    try:
        value = float(t) * scale
    except ValueError:
        raise ValueError(f"duration {text!r}: expected a number with h, min, s or d, e.g. 6h") from None
    if value <= 0:
        raise ValueError(f"duration {text!r} must be positive")
    return value


def grid(noise_levels, estimators, seeds: int) -> list[RunSpec]:
    return [RunSpec(float(n), str(e), int(s)) for n in noise_levels for e in estimators for s in range(seeds)]


def run_config(base: dict, spec: RunSpec, duration_s: float | None) -> dict:
    """The mission config of one run: noise, estimator and seed set, the measurement filter off."""
    cfg = json.loads(json.dumps(base))
    cfg["sensor"]["noise_std"] = spec.noise_std
    cfg["estimator"]["kind"] = spec.estimator
    cfg["run"]["seed"] = spec.seed
    cfg["control"]["measurement_weights"] = []
    if duration_s is not None:
        cfg["stop"]["duration_s"] = float(duration_s)
    return cfg


@lru_cache(maxsize=4)
def _world(world_path: str, day: str):
    """One Field per worker process and world file: loading it is most of a short run's set-up."""
    from ..data.loader import open_chlorophyll
    from ..field import Field

    return Field.from_dataarray(open_chlorophyll(world_path), day=day)


def run_one(cfg: dict, spec: RunSpec, kernel: dict | None, data_dir: str | None, keep_log: str | None) -> dict:
    """One mission; returns its result row (never raises: failures are rows with status 'error')."""
    from ..gp.training import KernelFit
    from ..metrics import compute_metrics
    from ..missionlog import read_log
    from ..mission.simulation import resolve, run_mission

    row = {"run_id": spec.run_id, "noise_std": spec.noise_std, "estimator": spec.estimator, "seed": spec.seed,
           "duration_s": cfg["stop"]["duration_s"], "worker_pid": os.getpid()}
    t0 = time.perf_counter()
    logdir = Path(keep_log) / spec.run_id if keep_log else Path(tempfile.mkdtemp(prefix="bloomtrack-run-"))
    try:
        world = _world(str(resolve(cfg["data"]["world"], Path(data_dir) if data_dir else None)), cfg["data"]["day"])
        fit = KernelFit(**kernel) if kernel is not None else None
        res = run_mission(cfg, logdir, world=world, kernel=fit)
        metrics = compute_metrics(read_log(logdir))
        row.update(metrics)
        left_early = res.end_reason.startswith("left the data")
        row["status"] = "left_data" if left_early else "ok"
        row["error"] = res.end_reason if left_early else ""
    except Exception as exc:  # a failing run is a result, not the end of the sweep
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
    finally:
        if not keep_log:
            shutil.rmtree(logdir, ignore_errors=True)
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def _write_row(out: Path, row: dict) -> None:
    runs = out / RUNS_DIR
    runs.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame([{k: (json.dumps(v) if isinstance(v, (dict, list)) else v) for k, v in row.items()}])
    tmp = runs / f".{row['run_id']}.parquet.part"
    df.to_parquet(tmp, index=False)
    os.replace(tmp, runs / f"{row['run_id']}.parquet")


def done_run_ids(out: Path) -> set[str]:
    runs = Path(out) / RUNS_DIR
    return {p.name[: -len(".parquet")] for p in runs.glob("*.parquet")} if runs.exists() else set()


def collect(out: str | Path) -> pd.DataFrame:
    """Every finished run of a sweep directory as one table (one row per run)."""
    runs = Path(out) / RUNS_DIR
    files = sorted(runs.glob("*.parquet")) if runs.exists() else []
    if not files:
        raise FileNotFoundError(f"{out}: no finished runs (expected {runs}/*.parquet)")
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)


def run_sweep(base: dict, specs: list[RunSpec], out: str | Path, *, kernel: dict | None, data_dir: str | None,
              duration_s: float | None, client=None, keep_logs: bool = False,
              progress: Callable[[int, int, dict], None] | None = None) -> pd.DataFrame:
    """Run every spec not already done in out, on the Dask client (or in this process if None)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec_record = {"base": base, "runs": [s.run_id for s in specs], "duration_s": duration_s}
    (out / SPEC_FILE).write_text(json.dumps(spec_record, indent=2, default=str))
    for stale in (out / RUNS_DIR).glob(".*.parquet.part"):    # a row being written when a start was killed
        stale.unlink(missing_ok=True)
    done = done_run_ids(out)
    todo = [s for s in specs if s.run_id not in done]
    keep = str(out / "logs") if keep_logs else None
    total, finished = len(specs), len(specs) - len(todo)
    if progress:
        progress(finished, total, {})
    needs = {s.run_id: (run_config(base, s, duration_s), s) for s in todo}
    if client is None:
        for cfg, s in needs.values():
            row = run_one(cfg, s, kernel if s.estimator == "gp" else None, data_dir, keep)
            _write_row(out, row)
            finished += 1
            if progress:
                progress(finished, total, row)
    else:
        from distributed import as_completed

        kernel_future = client.scatter(kernel, broadcast=True) if kernel is not None else None
        futures = {client.submit(run_one, cfg, s, kernel_future if s.estimator == "gp" else None, data_dir, keep,
                                 key=f"bloomtrack-{s.run_id}-{time.time_ns()}", pure=False): s
                   for cfg, s in needs.values()}
        for fut in as_completed(list(futures)):
            s = futures[fut]
            try:
                row = fut.result()
            except Exception as exc:    # the worker itself failed (killed, out of memory): record it, carry on
                row = {"run_id": s.run_id, "noise_std": s.noise_std, "estimator": s.estimator, "seed": s.seed,
                       "status": "error", "error": f"worker failure: {type(exc).__name__}: {exc}"}
            _write_row(out, row)
            finished += 1
            if progress:
                progress(finished, total, row)
    return collect(out)


# ---------------------------------------------------------------------------------- the report
def summarise(df: pd.DataFrame, metrics=("tracking_rms", "gradient_median_rad")) -> pd.DataFrame:
    """Mean and 95 % t-interval over seeds, per noise level and estimator, of the successful runs."""
    from scipy import stats

    ok = df[df["status"] == "ok"]
    rows = []
    for (noise, est), g in ok.groupby(["noise_std", "estimator"]):
        row = {"noise_std": noise, "estimator": est, "runs": len(g)}
        for m in metrics:
            v = g[m].dropna().to_numpy(dtype=float)
            mean = float(np.mean(v)) if v.size else np.nan
            half = float(stats.t.ppf(0.975, v.size - 1) * np.std(v, ddof=1) / np.sqrt(v.size)) if v.size > 1 else np.nan
            row[f"{m}_mean"], row[f"{m}_lo"], row[f"{m}_hi"] = mean, mean - half, mean + half
        rows.append(row)
    return pd.DataFrame(rows).sort_values(["noise_std", "estimator"]).reset_index(drop=True)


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
        rows.append({"noise_std": noise, "gp_mean": float(np.mean(gp)) if len(gp) else np.nan,
                     "lsq_mean": float(np.mean(lsq)) if len(lsq) else np.nan, "p_value": p,
                     "gp_lower_95": bool(p < 0.05) if np.isfinite(p) else False})
    return pd.DataFrame(rows)


def plot_sweep(summary: pd.DataFrame, out: Path) -> dict[str, Path]:
    """The paper's two figures: tracking error and gradient error against noise, one line per estimator."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = {}
    for metric, ylabel, name in (("tracking_rms", "tracking error RMS (mg m$^{-3}$)", "tracking_error_vs_noise.png"),
                                 ("gradient_median_rad", "gradient error, median (rad)", "gradient_error_vs_noise.png")):
        fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
        for est, colour in (("gp", "tab:blue"), ("lsq", "tab:orange")):
            g = summary[(summary["estimator"] == est) & np.isfinite(summary[f"{metric}_mean"])]
            if g.empty:
                continue
            ax.plot(g["noise_std"], g[f"{metric}_mean"], "o-", color=colour, label=est.upper())
            ax.fill_between(g["noise_std"], g[f"{metric}_lo"], g[f"{metric}_hi"], color=colour, alpha=0.25,
                            label=f"{est.upper()} 95 % interval")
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
