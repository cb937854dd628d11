import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from bloomtrack.analysis import sweep as sweep_mod
from bloomtrack.analysis.sweep import collect, grid, kernel_payload, run_sweep
from bloomtrack.analysis.sweep_report import compare_gp_lsq, summarise
from bloomtrack.cli import app
from bloomtrack.mission.scenario import synthetic_config
from conftest import SYNTHETIC_KERNEL, free_port

KERNEL = kernel_payload(SYNTHETIC_KERNEL)

BIN = Path(sys.executable).parent
# the synthetic scenario's start is about 4.3 km from the front; start closer so short runs track it
NEAR_FRONT = ["start.lon=21.04", "limits.max_time_s=1500"]
METRICS = ["tracking_rms", "gradient_median_rad", "front_distance_mean_m", "steps", "path_length_m"]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return synthetic_config(tmp_path_factory.mktemp("sweep-scenario"), overrides=NEAR_FRONT)


def test_parse_duration():
    assert sweep_mod.parse_duration("6h") == 21600 and sweep_mod.parse_duration("90min") == 5400
    assert sweep_mod.parse_duration("30s") == 30 and sweep_mod.parse_duration("120") == 120
    with pytest.raises(ValueError, match="expected a number"):
        sweep_mod.parse_duration("soon")


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_rows_as_one_by_one(base, tmp_path):
    from distributed import Client, LocalCluster

    specs = grid([0.001, 0.05], ["gp", "lsq"], 2)
    serial = run_sweep(base, specs, tmp_path / "serial", kernel=KERNEL, data_dir=None, duration_s=None)
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        dask = run_sweep(base, specs, tmp_path / "dask", kernel=KERNEL, data_dir=None, duration_s=None, client=client)
    assert len(serial) == len(dask) == 8
    assert set(dask["worker_pid"]) != {os.getpid()} and dask["worker_pid"].nunique() >= 1
    a = serial.sort_values("run_id").reset_index(drop=True)
    b = dask.sort_values("run_id").reset_index(drop=True)
    assert (a["status"] == "ok").all() and (b["status"] == "ok").all()
    pd.testing.assert_frame_equal(a[["run_id"] + METRICS], b[["run_id"] + METRICS])
    assert a["reached_front"].all()
    # the measurement filter is off in the study: filtered == measured in the configs that ran
    study = sweep_mod.study_config(base, None)
    assert sweep_mod.run_config(study, specs[0]).control.measurement_weights == ()


@pytest.mark.slow
def test_fleet_missions_run_in_the_dask_sweep_like_single_ones(base, tmp_path):
    """A config with fleet.vehicles = 2: every run is a fleet mission; Dask gives the rows one by one gives,
    and a row is the fleet's metrics of that mission flown directly (all vehicles pooled)."""
    import json

    from distributed import Client, LocalCluster

    from bloomtrack.gp.training import KernelFit
    from bloomtrack.mission.fleet import run_fleet

    fleet = base.set({"fleet.vehicles": 2, "fleet.start_spacing_m": 800.0})
    specs = grid([0.01], ["gp", "lsq"], 1)
    serial = run_sweep(fleet, specs, tmp_path / "serial", kernel=KERNEL, data_dir=None, duration_s=None)
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        dask = run_sweep(fleet, specs, tmp_path / "dask", kernel=KERNEL, data_dir=None, duration_s=None, client=client)
    a = serial.sort_values("run_id").reset_index(drop=True)
    b = dask.sort_values("run_id").reset_index(drop=True)
    assert (a["status"] == "ok").all() and (b["status"] == "ok").all() and (a["vehicles"] == 2).all()
    cols = ["run_id", "tracking_rms", "gradient_median_rad", "front_covered_m_per_h", "min_separation_m"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert a["reached_front"].all() and np.isfinite(a["tracking_rms"].astype(float)).all()

    def vehicles(text):  # each vehicle's metrics, but the wall time
        return [{k: v for k, v in m.items() if k not in ("wall_time_s", "steps_per_second")} for m in json.loads(text)]

    assert [vehicles(t) for t in a["per_vehicle"]] == [vehicles(t) for t in b["per_vehicle"]]
    gp = a[a["estimator"] == "gp"].iloc[0]
    cfg = sweep_mod.run_config(sweep_mod.study_config(fleet, None), specs[0])
    direct = run_fleet(cfg, tmp_path / "direct", kernel=KernelFit(**KERNEL))
    for key in ("gradient_median_rad", "tracking_rms", "front_covered_m", "min_separation_m"):
        assert gp[key] == pytest.approx(direct.metrics[key], rel=1e-12), key
    assert len(json.loads(gp["per_vehicle"])) == 2
    summary = summarise(a)
    assert list(summary["runs"]) == [1, 1] and np.isfinite(summary["gradient_median_rad_mean"]).all()


def test_a_sweep_of_a_moving_world_runs_on_the_moving_world(base, tmp_path):
    """The world a run flies is the one its environment describes (a drifting field here): the row is the
    mission flown directly with the drift, not the frozen map of a world cached for another config."""
    from bloomtrack.gp.training import KernelFit
    from bloomtrack.metrics import compute_metrics
    from bloomtrack.mission.pipeline import run_pipeline
    from bloomtrack.missionlog import read_log

    specs = grid([0.01], ["lsq"], 1)
    frozen = run_sweep(base, specs, tmp_path / "frozen", kernel=KERNEL, data_dir=None, duration_s=None)
    drift = base.set({"environment.field_drift_m_s": 0.1, "environment.field_drift_bearing_deg": 270.0})
    moving = run_sweep(drift, specs, tmp_path / "moving", kernel=KERNEL, data_dir=None, duration_s=None)
    cfg = sweep_mod.run_config(sweep_mod.study_config(drift, None), specs[0])
    direct = run_pipeline(cfg, tmp_path / "direct", kernel=KernelFit(**KERNEL), report=False)
    m = compute_metrics(read_log(direct.mission.logdir))
    row = moving.iloc[0]
    assert row["status"] == "ok"
    for key in ("gradient_median_rad", "tracking_rms", "front_distance_mean_m"):
        assert row[key] == pytest.approx(m[key], rel=1e-12), key
    assert row["gradient_median_rad"] != pytest.approx(frozen.iloc[0]["gradient_median_rad"], rel=1e-3)


def test_a_failing_run_is_recorded_and_the_others_complete(base, tmp_path, monkeypatch):
    real = sweep_mod.run_one

    def flaky(cfg, spec, rid, kernel, data_dir, keep_log):
        if spec.seed == 1 and spec.noise_std == 0.05:
            cfg = cfg.set({"data.world": "/nonexistent/world.nc"})
        return real(cfg, spec, rid, kernel, data_dir, keep_log)

    monkeypatch.setattr(sweep_mod, "run_one", flaky)
    df = run_sweep(
        base, grid([0.001, 0.05], ["lsq"], 2), tmp_path / "out", kernel=KERNEL, data_dir=None, duration_s=300
    )
    bad = df[df["status"] == "error"]
    assert len(bad) == 1 and bad["run_id"].iloc[0].startswith("lsq_noise0.05_seed1_")
    assert "no such data file" in bad["error"].iloc[0] and "world.nc" in bad["error"].iloc[0]
    assert (df[df["status"] != "error"]["status"] == "ok").all() and len(df) == 4


def test_a_folder_whose_runs_other_code_flew_is_refused(base, tmp_path, monkeypatch):
    """A rerun skips the runs a folder holds, so a folder whose runs another version of the code flew is refused
    (a table would mix them); the same code resumes it, and a folder with no runs yet takes any code."""
    import json

    out, specs = tmp_path / "out", grid([0.001], ["lsq"], 2)
    run_sweep(base, specs[:1], out, kernel=KERNEL, data_dir=None, duration_s=300)
    record = json.loads((out / "sweep.json").read_text())
    assert record["code"] == sweep_mod.code_identity() and len(record["code"]["source_sha256"]) == 12
    assert (collect(out)["code_source"] == record["code"]["source_sha256"]).all()
    assert len(run_sweep(base, specs, out, kernel=KERNEL, data_dir=None, duration_s=300)) == 2  # the same code
    edited = {**sweep_mod.code_identity(), "source_sha256": "0123456789ab"}
    monkeypatch.setattr(sweep_mod, "code_identity", lambda: edited)  # as after an edit of the package
    with pytest.raises(sweep_mod.SweepError, match=r"its 2 run\(s\) were flown by other code \(bloomtrack .*, source"):
        run_sweep(base, grid([0.001], ["lsq"], 3), out, kernel=KERNEL, data_dir=None, duration_s=300)
    assert len(list((out / "runs").glob("*.parquet"))) == 2  # nothing touched
    for p in (out / "runs").glob("*.parquet"):
        p.unlink()
    assert len(run_sweep(base, specs[:1], out, kernel=KERNEL, data_dir=None, duration_s=300)) == 1


def test_a_cluster_whose_workers_run_other_code_is_refused_before_any_run(base, tmp_path):
    """Workers with another bloomtrack (a remote machine's) would fly other code: refused up front, naming them."""

    class Cluster:  # what run_sweep asks of a Dask client before it submits anything
        def run(self, fn):
            return {"tcp://127.0.0.1:1": fn(), "tcp://127.0.0.1:2": {"version": "0.0.9", "source_sha256": "abc"}}

        def submit(self, *args, **kwargs):  # pragma: no cover - must not be reached
            raise AssertionError("a run was submitted to a cluster with other code")

    with pytest.raises(
        sweep_mod.SweepError, match=r"1 Dask worker\(s\) run other code .*127.0.0.1:2: bloomtrack 0.0.9"
    ):
        run_sweep(base, grid([0.001], ["lsq"], 1), tmp_path / "out", kernel=KERNEL, data_dir=None, duration_s=300,
                  client=Cluster())  # fmt: skip
    assert not (tmp_path / "out").exists()  # the folder untouched


def test_leaving_the_data_early_is_its_own_status(base, tmp_path):
    cfg = base.set({"start.bearing_deg": 270.0, "start.lon": 20.45, "plan.seek": "bearing"})  # west, off the grid soon
    df = run_sweep(cfg, grid([0.001], ["lsq"], 1), tmp_path / "out", kernel=KERNEL, data_dir=None, duration_s=8000)
    assert df["status"].iloc[0] == "left_data" and "left the data" in df["error"].iloc[0]


def test_summary_and_comparison_on_known_rows():
    rows = []
    for noise in (0.001, 0.1):
        for est, level in (("gp", 0.1), ("lsq", 0.3)):
            for seed, jitter in enumerate((-0.01, 0.0, 0.01)):
                rows.append(
                    {
                        "run_id": f"{est}{noise}{seed}",
                        "noise_std": noise,
                        "estimator": est,
                        "seed": seed,
                        "status": "ok",
                        "tracking_rms": 0.02,
                        "gradient_median_rad": level + jitter,
                    }
                )
    df = pd.DataFrame(rows)
    s = summarise(df)
    gp = s[(s["estimator"] == "gp") & (s["noise_std"] == 0.001)].iloc[0]
    assert gp["gradient_median_rad_mean"] == pytest.approx(0.1)
    half = 4.302652729911275 * 0.01 / np.sqrt(3)  # t(0.975, 2) * sd / sqrt(n)
    assert gp["gradient_median_rad_hi"] - 0.1 == pytest.approx(half)
    cmp = compare_gp_lsq(df)
    assert cmp["gp_lower_95"].all() and (cmp["p_value"] < 0.01).all()
    # two seeds far apart: the t-interval (1 degree of freedom) would reach below zero; it stops at zero
    two = pd.DataFrame(
        [
            dict(rows[0], seed=k, run_id=f"t{k}", tracking_rms=v, gradient_median_rad=v)
            for k, v in enumerate((0.01, 0.2))
        ]
    )
    t = summarise(two).iloc[0]
    assert t["tracking_rms_mean"] == pytest.approx(0.105) and t["tracking_rms_lo"] == 0.0
    assert t["gradient_median_rad_lo"] == 0.0 and t["gradient_median_rad_hi"] <= np.pi


SWEEP_CMD = [
    "sweep",
    "--estimators",
    "lsq",
    "--noise",
    "0.001,0.002,0.005,0.01,0.02,0.05",
    "--seeds",
    "2",
    "--duration",
    "2000s",
    "--workers",
    "1",
    "--set",
    "start.lon=21.04",
]


@pytest.mark.slow
def test_kill_and_resume_does_every_run_once(tmp_path):
    out = tmp_path / "res"
    cmd = [str(BIN / "bloomtrack"), *SWEEP_CMD, "-o", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    runs = out / "runs"
    deadline = time.time() + 300  # a busy machine: the cluster and the first runs take a while
    while time.time() < deadline and len(list(runs.glob("*.parquet")) if runs.exists() else []) < 3:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its Dask workers, at once
    proc.wait()
    first = {p.name: p.stat().st_mtime_ns for p in runs.glob("*.parquet")}
    assert 3 <= len(first) < 12, "the sweep should have been killed part-way"
    r = CliRunner().invoke(app, [*SWEEP_CMD, "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert f"{len(first)} already done" in r.output
    after = {p.name: p.stat().st_mtime_ns for p in runs.glob("*.parquet")}
    assert len(after) == 12
    assert all(after[name] == mtime for name, mtime in first.items())  # finished runs were not redone
    df = collect(out)
    assert df["run_id"].is_unique and len(df) == 12 and (df["status"] == "ok").all()
    assert not list(runs.glob(".*.part"))  # a half-written row of the killed start is cleared
    # the same folder with other settings: refused up front, saying what differs; nothing is touched
    for other, differs in (
        (["--duration", "1000s"], "limits.max_time_s 2000.0 here vs 1000.0 asked"),
        (["--set", "control.alpha_seek=40"], "control.alpha_seek 10.0 here vs 40.0 asked"),
    ):
        args = [*SWEEP_CMD, "-o", str(out)]
        if other[0] == "--duration":
            args[args.index("--duration") + 1] = other[1]
        else:
            args += other
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 2 and "holds a study with other settings" in r.output, r.output
        assert differs in " ".join(r.output.split())
        assert (
            "kernel.lengthscales" not in r.output
        )  # the same kernel (lists in the folder's JSON, tuples asked) is no difference
    assert {p.name: p.stat().st_mtime_ns for p in runs.glob("*.parquet")} == after
    import json

    record = json.loads((out / "sweep.json").read_text())
    assert sorted(record["runs"]) == sorted(df["run_id"]) and record["config"]["limits"]["max_time_s"] == 2000.0


@pytest.mark.slow
def test_remote_scheduler_on_localhost(tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    sched = subprocess.Popen(
        [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    worker = subprocess.Popen(
        [str(BIN / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        from distributed import Client

        deadline = time.time() + 60
        while time.time() < deadline:
            try:
                with Client(address, timeout="2s") as c:
                    if c.scheduler_info()["workers"]:
                        break
            except OSError:
                pass
            time.sleep(0.5)
        out = tmp_path / "remote"
        r = CliRunner().invoke(
            app,
            [
                "sweep",
                "--estimators",
                "lsq",
                "--noise",
                "0.001,0.05",
                "--seeds",
                "1",
                "--duration",
                "600s",
                "--scheduler",
                address,
                "-o",
                str(out),
            ],
        )
        assert r.exit_code == 0, r.output
        assert f"scheduler {address} (1 workers)" in " ".join(r.output.split())
        df = collect(out)
        assert len(df) == 2 and (df["status"] == "ok").all()
        assert os.getpid() not in set(df["worker_pid"])
        r = CliRunner().invoke(app, ["sweep-report", str(out)])
        assert r.exit_code == 0, r.output
        assert (out / "gradient_error_vs_noise.png").exists() and (out / "summary.csv").exists()
        assert "warning: only 1 run(s) behind the" in " ".join(r.output.split())  # one seed: no interval at all
        assert "how the runs ended" in r.output and (out / "ends.csv").exists()
    finally:
        for p in (worker, sched):
            p.terminate()
        for p in (worker, sched):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_the_report_counts_how_the_runs_ended():
    """sweep_report.how_runs_ended: per noise level and estimator, the runs that reached their plan's end, that
    circled a closed contour (the no-progress abort), aborted otherwise, left the data or failed."""
    import pandas as pd

    from bloomtrack.analysis.sweep_report import ENDS, how_runs_ended

    df = pd.DataFrame(
        {
            "noise_std": [0.01, 0.01, 0.05, 0.05, 0.05, 0.05],
            "estimator": ["gp", "gp", "gp", "lsq", "lsq", "lsq"],
            "status": ["ok", "ok", "error", "ok", "left_data", "ok"],
            "end_reason": [
                "reached limits.max_lat = 61.64",
                "abort: no progress: back at the same spot for the 3rd time in 1800 s (circling)",
                None,
                "abort: energy budget spent",
                "left the data (land or off the grid)",
                "time limit reached (limits.max_time_s = 86400)",
            ],
        }
    )
    got = how_runs_ended(df)
    assert list(got.columns) == ["noise_std", "estimator", *ENDS]
    table = {(r.noise_std, r.estimator): tuple(int(r[e]) for e in ENDS) for _, r in got.iterrows()}
    assert table == {(0.01, "gp"): (1, 1, 0, 0, 0), (0.05, "gp"): (0, 0, 0, 0, 1), (0.05, "lsq"): (1, 0, 1, 1, 0)}
