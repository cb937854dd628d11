"""The sensitivity study at scale: GP vs LSQ over sensor noise, one mission per (noise, estimator, seed), on Dask.

- Every run is the mission config with sensor.noise_std, estimator.kind and run.seed set, the
  measurement moving-average filter off (as the paper does for this study) and the duration capped.
- A config with fleet.vehicles > 1 makes every run a fleet mission (mission.fleet): its row holds the
  fleet's metrics (every vehicle's tracking and gradient errors pooled, front covered, minimum
  separation) and each vehicle's own in `per_vehicle` (JSON).
- The kernel is trained once, before any run is submitted, and shipped to the workers with the runs.
- Runs go to a Dask cluster: a LocalCluster sized to the machine by default, or any running
  scheduler.  A run that raises, or whose vehicle leaves the data before the end, is recorded with
  its status and error and does not stop the sweep.
- Each finished run is written at once as its own Parquet file (temporary file, then rename), so a
  sweep that is killed and started again skips what is done and completes the rest; `collect`
  reads them back as one table.
- A run's identity is its full config and kernel (a hash in its id and file name): a folder holds
  one study.  Starting a study with other settings in a folder that holds one is refused, with the
  settings that differ; `sweep.json` always describes the runs in the folder, and the code that flew
  them (code_identity): a folder whose runs other code flew is refused too, and so is a cluster whose
  workers run other code (check_workers_code), so a table never mixes runs of two versions of the code;
  each row says which code flew it (`code_source`).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..mission.config import MissionConfig, from_dict
from ..missionlog import dumps

RUNS_DIR = "runs"
SPEC_FILE = "sweep.json"


class SweepError(InputError):
    """A sweep that cannot start as asked; the message says why."""


@dataclass(frozen=True)
class RunSpec:
    noise_std: float
    estimator: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.estimator}_noise{self.noise_std:.6g}_seed{self.seed}"


def kernel_payload(fit) -> dict:
    """The parts of a KernelFit a worker needs (no per-start records), as plain data."""
    return {
        "variance": fit.variance,
        "lengthscales_m": tuple(fit.lengthscales_m),
        "lengthscales_deg": fit.lengthscales_deg,
        "nll": fit.nll,
        "noise_std": fit.noise_std,
        "n_points_per_day": list(fit.n_points_per_day),
    }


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
        raise InputError(f"duration {text!r}: expected a number with h, min, s or d, e.g. 6h") from None
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"duration {text!r} must be a positive finite time")
    return value


def grid(noise_levels, estimators, seeds: int) -> list[RunSpec]:
    return [RunSpec(float(n), str(e), int(s)) for n in noise_levels for e in estimators for s in range(seeds)]


def study_config(base: MissionConfig, duration_s: float | None) -> MissionConfig:
    """The study's common config: the measurement filter off, the duration capped."""
    values = {"control.measurement_weights": []}
    if duration_s is not None:
        values["limits.max_time_s"] = float(duration_s)
    return base.set(values, "sweep")


GP_NOISE = ("config", "true")  # the GP's noise parameter: as the config says (default: learned), or the sensor's


def run_config(study: MissionConfig, spec: RunSpec, gp_noise: str = "config") -> MissionConfig:
    """One run's config: the study's with noise, estimator and seed set (and with gp_noise "true", the
    GP's noise parameter equal to the run's sensor noise)."""
    values = {"sensor.noise_std": spec.noise_std, "estimator.kind": spec.estimator, "run.seed": spec.seed}
    if gp_noise == "true":
        values["estimator.noise_std"] = max(spec.noise_std, 1e-6)  # > 0: a noise-free sensor gets a jitter floor
    elif gp_noise != "config":
        raise SweepError(f"gp_noise must be one of {GP_NOISE}, got {gp_noise!r}")
    return study.set(values, "sweep")


def identity(cfg: MissionConfig, kernel: dict | None) -> str:
    """A short hash of everything a run depends on: its config and (for GP) its kernel."""
    text = dumps({"config": cfg.to_dict(), "kernel": kernel}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def uses_kernel(study: MissionConfig, estimator: str) -> bool:
    """Whether a run needs the kernel: a GP, or any estimator under the Kalman gradient filter (its increments)."""
    return study.needs_kernel(estimator)


def run_id(study: MissionConfig, spec: RunSpec, kernel: dict | None, gp_noise: str = "config") -> str:
    cfg = run_config(study, spec, gp_noise)
    return f"{spec.name}_{identity(cfg, kernel if uses_kernel(study, spec.estimator) else None)}"


@lru_cache(maxsize=4)
def _world(key: str, data_dir: str | None):
    """One world per worker process and world config: loading it is most of a short run's set-up."""
    from ..mission.pipeline import load_world

    return load_world(from_dict(json.loads(key)), Path(data_dir) if data_dir else None)


@lru_cache(maxsize=4)
def _prior(key: str, data_dir: str | None):
    """The prior front for a world config, once per worker process."""
    from ..mission.pipeline import prior_knowledge

    cfg = from_dict(json.loads(key))
    return prior_knowledge(cfg, Path(data_dir) if data_dir else None, _world(key, data_dir))


def run_one(
    cfg: MissionConfig, spec: RunSpec, rid: str, kernel: dict | None, data_dir: str | None, keep_log: str | None
) -> dict:
    """One mission; returns its result row (never raises: failures are rows with status 'error')."""
    from ..gp.training import KernelFit
    from ..metrics import compute_metrics
    from ..mission.assembly import assemble
    from ..mission.worlds import world_settings
    from ..missionlog import read_log

    row = {
        "run_id": rid,
        "noise_std": spec.noise_std,
        "estimator": spec.estimator,
        "seed": spec.seed,
        "duration_s": cfg.limits.max_time_s,
        "worker_pid": os.getpid(),
        "code_source": code_identity()["source_sha256"],  # the code that flew it (run_sweep checks the workers')
    }
    t0 = time.perf_counter()
    logdir = Path(keep_log) / rid if keep_log else Path(tempfile.mkdtemp(prefix="bloomtrack-run-"))
    try:
        key = json.dumps(world_settings(cfg), sort_keys=True)  # a drift or interpolated images included
        world = _world(key, data_dir)
        world = world.copy()  # a world with a time: this run's own view of the cached one
        fit = KernelFit(**kernel) if kernel is not None else None
        if cfg.fleet.vehicles > 1:  # a fleet run: its metrics over all vehicles, each vehicle's beside them
            from ..mission.fleet import run_fleet
            from ..mission.fleet_metrics import fleet_metrics

            fr = run_fleet(cfg, logdir, data_dir=Path(data_dir) if data_dir else None, kernel=fit, world=world,
                           report=False)  # fmt: skip
            fm = fleet_metrics(fr.logdirs, world, cfg.control.delta_ref)
            row.update({k: v for k, v in fm.items() if k != "reached_front"})
            row["reached_front"] = all(fm["reached_front"])
            ends = fr.end_reasons
        else:
            res = assemble(cfg, world=world, kernel=fit, prior=_prior(key, data_dir), needed=False).simulate(logdir)
            row.update(compute_metrics(read_log(logdir)))
            ends = [res.end_reason]
        left = [e for e in ends if e.startswith("left the data")]
        row["status"] = "left_data" if left else "ok"
        row["error"] = "; ".join(left)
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
    df = pd.DataFrame([{k: (dumps(v) if isinstance(v, (dict, list)) else v) for k, v in row.items()}])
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


def _differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _differences(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k} {json.dumps(vb)} here vs {json.dumps(va)} asked")
    return out


@lru_cache(maxsize=1)
def code_identity() -> dict:
    """The code that flies a run: bloomtrack's version and a hash of its package's Python source (any edit to
    it, an upgrade or a checkout of another commit changes the hash)."""
    from .. import __version__

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return {"version": __version__, "source_sha256": h.hexdigest()[:12]}


def _code_text(code: dict | None) -> str:
    return (
        f"bloomtrack {code['version']}, source {code['source_sha256']}" if code else "code that did not record itself"
    )


def check_workers_code(client) -> None:
    """Refuse a cluster whose workers run other code than this process (another version or checkout of bloomtrack
    on a remote machine): their rows would not be this study's."""
    ours = code_identity()
    other = {w: c for w, c in client.run(code_identity).items() if c != ours}
    if other:
        raise SweepError(
            f"{len(other)} Dask worker(s) run other code than this process ({_code_text(ours)}): "
            + "; ".join(f"{w}: {_code_text(c)}" for w, c in sorted(other.items())[:4])
            + ". Install the same bloomtrack on the workers."
        )


def check_folder(out: Path, record: dict) -> None:
    """Refuse a study in a folder that holds another (different config or kernel), or runs that other code flew,
    saying what differs."""
    spec = out / SPEC_FILE
    if not spec.exists():
        stray = done_run_ids(out)
        if stray:
            raise SweepError(f"{out}: holds {len(stray)} run(s) but no {SPEC_FILE}; use another -o")
        return
    old = json.loads(spec.read_text())
    held = done_run_ids(out)
    if held and old.get("code") != code_identity():
        raise SweepError(
            f"{out}: its {len(held)} run(s) were flown by other code ({_code_text(old.get('code'))}) than this "
            f"({_code_text(code_identity())}): use another -o, or delete the folder to start again"
        )
    if old.get("study_id") == record["study_id"]:
        return
    asked = {"config": record["config"], "kernel": record["kernel"], "gp_noise": record.get("gp_noise", "config")}
    diff = _differences(
        json.loads(json.dumps(asked)),  # as the folder's JSON holds it (tuples are lists there)
        {"config": old.get("config"), "kernel": old.get("kernel"), "gp_noise": old.get("gp_noise", "config")},
    )
    raise SweepError(
        f"{out}: holds a study with other settings ({'; '.join(diff[:6]) or 'unknown'}): "
        "use another -o, or delete the folder to start again"
    )


def run_sweep(
    base: MissionConfig,
    specs: list[RunSpec],
    out: str | Path,
    *,
    kernel: dict | None,
    data_dir: str | None,
    duration_s: float | None,
    client=None,
    keep_logs: bool = False,
    progress: Callable[[int, int, dict], None] | None = None,
    gp_noise: str = "config",
) -> pd.DataFrame:
    """Run every spec not already done in out, on the Dask client (or in this process if None).

    gp_noise: "config" (the GP's noise parameter as configured; by default learned from the samples)
    or "true" (each run's GP told its sensor's noise std)."""
    if client is not None:
        check_workers_code(client)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    study = study_config(base, duration_s)
    ids = {s: run_id(study, s, kernel, gp_noise) for s in specs}
    record = {
        "study_id": identity(study, kernel) + ("" if gp_noise == "config" else f"-gpnoise-{gp_noise}"),
        "config": study.to_dict(),
        "kernel": kernel,
        "gp_noise": gp_noise,
        "duration_s": duration_s,
        "runs": sorted(ids.values()),
        "code": code_identity(),
    }
    check_folder(out, record)
    old = json.loads((out / SPEC_FILE).read_text()) if (out / SPEC_FILE).exists() else {}
    record["runs"] = sorted(set(old.get("runs", [])) | set(ids.values()))
    (out / SPEC_FILE).write_text(dumps(record, indent=2))
    for stale in (out / RUNS_DIR).glob(".*.parquet.part"):  # a row being written when a start was killed
        stale.unlink(missing_ok=True)
    done = done_run_ids(out)
    todo = [s for s in specs if ids[s] not in done]
    keep = str(out / "logs") if keep_logs else None
    total, finished = len(specs), len(specs) - len(todo)
    if progress:
        progress(finished, total, {})

    def job(s: RunSpec):
        return run_config(study, s, gp_noise), s, ids[s]

    if client is None:
        for s in todo:
            cfg, s, rid = job(s)
            row = run_one(cfg, s, rid, kernel if uses_kernel(study, s.estimator) else None, data_dir, keep)
            _write_row(out, row)
            finished += 1
            if progress:
                progress(finished, total, row)
    else:
        from distributed import as_completed

        kernel_future = client.scatter(kernel, broadcast=True) if kernel is not None else None
        futures = {}
        for s in todo:
            cfg, s, rid = job(s)
            fut = client.submit(
                run_one,
                cfg,
                s,
                rid,
                kernel_future if uses_kernel(study, s.estimator) else None,
                data_dir,
                keep,
                key=f"bloomtrack-{rid}-{time.time_ns()}",
                pure=False,
            )
            futures[fut] = (s, rid)
        for fut in as_completed(list(futures)):
            s, rid = futures[fut]
            try:
                row = fut.result()
            except Exception as exc:  # the worker itself failed (killed, out of memory): record it, carry on
                row = {
                    "run_id": rid,
                    "noise_std": s.noise_std,
                    "estimator": s.estimator,
                    "seed": s.seed,
                    "status": "error",
                    "error": f"worker failure: {type(exc).__name__}: {exc}",
                }
            _write_row(out, row)
            finished += 1
            if progress:
                progress(finished, total, row)
    return collect(out)


def already_done(
    base: MissionConfig,
    specs: list[RunSpec],
    out: Path,
    kernel: dict | None,
    duration_s: float | None,
    gp_noise: str = "config",
) -> int:
    """How many of the specs have a finished run in out (with these exact settings); refuses (SweepError) a
    folder that holds a study with other settings."""
    study = study_config(base, duration_s)
    if Path(out).exists():
        sid = identity(study, kernel) + ("" if gp_noise == "config" else f"-gpnoise-{gp_noise}")
        check_folder(Path(out), {"study_id": sid, "config": study.to_dict(), "kernel": kernel, "gp_noise": gp_noise})
    return len(done_run_ids(out) & {run_id(study, s, kernel, gp_noise) for s in specs})


def study_kernel(
    cfg: MissionConfig, estimators: list[str], out: Path, data_dir: Path | None, world, say: Callable[[str], None]
) -> dict | None:
    """The study's kernel, if any of its estimators needs one (mission.assembly.kernel_for): out/kernel.json
    from an earlier start, else the config's kernel or one trained once (saved there); else None."""
    from ..gp.training import KernelFit
    from ..mission.assembly import kernel_for

    needed = any(cfg.needs_kernel(k) for k in estimators)
    kernel_file = out / "kernel.json"
    if needed and kernel_file.exists():
        say(f"kernel: {kernel_file} (from an earlier start of this sweep)")
        return kernel_payload(KernelFit.load(kernel_file))
    if needed:
        say("kernel: " + (cfg.data.kernel or "training on the days before the mission day, once for the whole sweep"))
    fit = kernel_for(cfg, data_dir, world, needed=needed, save_to=kernel_file)
    return kernel_payload(fit) if fit is not None else None


class Cluster:
    """A Dask client: on a running scheduler, or on a LocalCluster of one worker process per core."""

    def __init__(self, scheduler: str | None = None, workers: int = 0) -> None:
        from distributed import Client, LocalCluster

        self.cluster = None
        if scheduler:
            self.client = Client(scheduler, timeout="20s")
            self.where = f"scheduler {scheduler} ({len(self.client.scheduler_info()['workers'])} workers)"
        else:
            n = workers or os.cpu_count() or 1
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
            self.client = Client(self.cluster)
            self.where = f"a LocalCluster of {n} worker processes"

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()
