import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from typer.testing import CliRunner

from bloomtrack.cli import app
from bloomtrack.logschema import COL, N_COLUMNS, NAMES, REASONS
from bloomtrack.metrics import compute_metrics
from bloomtrack.mission import MissionConfigError, load_config, run_pipeline
from bloomtrack.mission.report import write_report
from bloomtrack.missionlog import MissionLogWriter, export_log, log_events, read_log
from conftest import LOW_RES_KERNEL, REAL_DATA_DIR

ROOT = Path(__file__).resolve().parents[1]


def _write(tmp_path, text):
    p = tmp_path / "m.toml"
    p.write_text(textwrap.dedent(text))
    return p


def run_mission(cfg, logdir, data_dir=None, kernel=None):
    """A simulated mission into logdir (the pipeline without the report)."""
    out = Path(logdir).parent / (Path(logdir).name + "_out")
    res = run_pipeline(cfg, out, data_dir=data_dir, kernel=kernel, report=False)
    return res.mission


def test_the_paper_mission_config_holds_the_papers_settings():
    """configs/paper_mission.toml against the paper's own figures (../shared/data's README quotes them): sensor
    noise 1e-3, alpha_seek 10, alpha_follow 1, 1 m/s, n = 200, delta_ref 7.45, weights [0.2, 0.3, 0.5], 1 Hz,
    the 17 April 2021 mission day and the reference code's stop latitude; and where the library's own defaults
    differ from the paper's (the Matern 5/2, the Kalman filter), the paper's choice is one --set away."""
    cfg = load_config(ROOT / "configs" / "paper_mission.toml")
    assert cfg.control.delta_ref == 7.45 and cfg.control.alpha_seek == 10 and cfg.control.alpha_follow == 1
    assert cfg.vehicle.speed_m_s == 1.0 and cfg.estimator.window == 200 and cfg.sensor.noise_std == 1e-3
    assert cfg.control.measurement_weights == (0.2, 0.3, 0.5) and cfg.sensor.rate_hz == 1.0
    assert cfg.data.day == "2021-04-17" and cfg.limits.max_lat == 61.64 and cfg.data.days_before == 3
    assert cfg.control.gradient_alpha == 0.97  # the paper's low-pass alpha, when the low-pass is chosen
    paper = load_config(
        ROOT / "configs" / "paper_mission.toml", ["estimator.kernel_nu=1.5", "control.gradient_filter=lowpass"]
    )
    assert paper.estimator.kernel_nu == 1.5 and paper.control.gradient_filter == "lowpass"
    assert load_config().estimator.kernel_nu == 2.5  # the library's default (CHANGELOG: 3/2 -> 5/2)


@pytest.mark.parametrize(
    "text, message",
    [
        ("[control]\nalpha_seek = 'ten'\n", r"control\.alpha_seek = 'ten' has the wrong type; expected a number"),
        ("[control]\nalpha_sek = 10\n", r"unknown key control\.alpha_sek = 10 \(did you mean control\.alpha_seek\?\)"),
        ("[contrl]\nalpha_seek = 10\n", r"unknown section \[contrl\] \(did you mean control\?\)"),
        ("[data]\nday = '2021-13-45'\n", r"data\.day = '2021-13-45' is out of range; expected a date as YYYY-MM-DD"),
        ("[estimator]\nkind = 'kriging'\n", r"estimator\.kind = 'kriging' is out of range; expected 'gp' or 'lsq'"),
        ("[sensor]\nnoise_std = -1.0\n", r"sensor\.noise_std = -1\.0 is out of range"),
        ("[weather]\nwind = 3\n", r"unknown section \[weather\]"),
        ("[control\n", r"not valid TOML"),
        ("[stop]\nduration_s = 10\n", r"\[stop\] is no longer a section: the stop conditions are in \[limits\]"),
        ("[limits]\nmax_time_s = inf\n", r"limits\.max_time_s = inf is not a finite number"),
        (
            "[control]\nmeasurement_weights = [0.2, 'x']\n",
            r"control\.measurement_weights\[1\] = 'x' has the wrong type",
        ),
    ],
)
def test_config_errors_name_key_and_value(tmp_path, text, message):
    with pytest.raises(MissionConfigError, match=message):
        load_config(_write(tmp_path, text))


def test_overrides():
    cfg = load_config(None, ["estimator.kind=lsq", "sensor.noise_std=0.01", "limits.max_lat=61.6"])
    assert cfg.estimator.kind == "lsq" and cfg.sensor.noise_std == 0.01 and cfg.limits.max_lat == 61.6
    assert load_config(None, ["limits.max_lat=61.6", "limits.max_lat=none"]).limits.max_lat is None
    with pytest.raises(MissionConfigError, match="SECTION.KEY=VALUE"):
        load_config(None, ["estimator"])
    with pytest.raises(MissionConfigError, match="vehicle.speed_m_s = 0"):
        load_config(None, ["vehicle.speed_m_s=0"])


def test_short_real_data_mission_reaches_and_keeps_the_front(real_files, tmp_path):
    model, olci = real_files
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["limits.max_time_s=5000"])
    res = run_mission(cfg, tmp_path / "log", data_dir=olci.parent, kernel=LOW_RES_KERNEL)
    m = compute_metrics(read_log(res.logdir))
    assert res.steps == 5001 and m["reached_front"]  # t = 0 .. 5000 s, the last step ends it
    assert m["tracking_steps"] > 2500
    assert m["tracking_p95"] < 0.1  # |chl - 7.45| while tracking
    assert m["gradient_median_rad"] < 0.25
    assert m["front_distance_mean_m"] < 50
    # config + seed reproduce the mission exactly
    again = run_mission(cfg, tmp_path / "log2", data_dir=olci.parent, kernel=LOW_RES_KERNEL)
    a, b = read_log(res.logdir), read_log(again.logdir)
    for name in ("x", "y", "chl_measured", "grad_est_x"):
        np.testing.assert_array_equal(a[name].values, b[name].values)


@pytest.mark.slow
def test_the_prior_seeks_walk_out_of_the_bloom_to_the_front(real_files, tmp_path):
    """From inside the bloom, 3 km off the 17 April front: the straight seek on the start bearing circles in
    the bloom's local lows; plan.seek = "prior_gradient" goes down the previous days' smoothed log mean from
    the start, "prior_front" from the previous days' front point (500 m away, the front is not there); both
    engage only near delta_ref and are on the front within 80 minutes.  The replay of their logs rebuilds
    the same prior and reproduces every decision."""
    from bloomtrack.analysis.replay import replay
    from bloomtrack.logschema import PHASE
    from bloomtrack.mission.pipeline import load_world, smoothed_prior
    from conftest import OLCI_KERNEL

    inside = ["start.lon=21.22", "start.lat=61.55", "limits.max_time_s=4800", "limits.max_lat=none"]
    on_front = {}
    for seek in ("bearing", "prior_front", "prior_gradient"):
        cfg = load_config(ROOT / "configs" / "paper_mission.toml", [*inside, f"plan.seek={seek}"])
        r = run_pipeline(cfg, tmp_path / seek, data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, report=False)
        ds = read_log(r.mission.logdir)
        err = ds["chl_true"].values - 7.45
        on_front[seek] = bool(np.any(err < 0))  # it started above delta_ref: below it is across the front
        if seek != "bearing":
            track = np.flatnonzero(ds["phase"].values == PHASE.track)
            assert track.size > 0 and abs(ds["chl_filtered"].values[track[0]] - 7.45) <= 0.05 * 7.45 + 1e-9
            assert err[0] > 3.0  # started well inside the bloom, and did not engage there
            own = replay(r.mission.logdir, tmp_path / f"replay_{seek}", data_dir=REAL_DATA_DIR)
            assert own["decisions_reproduced"]
    assert on_front == {"bearing": False, "prior_front": True, "prior_gradient": True}
    # the prior: the previous days' log mean, a Gaussian average over the cells with a value (here at one
    # node, by brute force over scipy's 4-sigma window)
    from bloomtrack.data.loader import open_chlorophyll

    world = load_world(cfg, REAL_DATA_DIR)
    prior = smoothed_prior(cfg, REAL_DATA_DIR, world)
    da = open_chlorophyll(REAL_DATA_DIR / "finland_ocean_color_14_04_17_04.nc")
    with np.errstate(invalid="ignore"), pytest.warns(RuntimeWarning):
        logmean = np.log(np.nanmean(da.values[:3], axis=0))
    dx, dy = world.grid_spacing_m()
    sy, sx = 6000.0 / dy, 6000.0 / dx
    j, i = 140, 80
    ry, rx = int(4 * sy + 0.5), int(4 * sx + 0.5)
    jj, ii = np.mgrid[j - ry : j + ry + 1, i - rx : i + rx + 1]
    inside = (jj >= 0) & (jj < logmean.shape[0]) & (ii >= 0) & (ii < logmean.shape[1])
    w = np.exp(-0.5 * (((jj - j) / sy) ** 2 + ((ii - i) / sx) ** 2)) * inside
    v = logmean[np.clip(jj, 0, logmean.shape[0] - 1), np.clip(ii, 0, logmean.shape[1] - 1)]
    ok = inside & np.isfinite(v)
    assert prior.values[j, i] == pytest.approx(np.sum(w[ok] * v[ok]) / np.sum(w[ok]), rel=1e-4)


def test_lsq_mission_runs_side_by_side(real_files, tmp_path):
    _, olci = real_files
    cfg = load_config(
        ROOT / "configs" / "paper_mission.toml",
        ["limits.max_time_s=3000", "estimator.kind=lsq", "control.gradient_filter=lowpass"],
    )
    res = run_mission(cfg, tmp_path / "log", data_dir=olci.parent)
    m = compute_metrics(read_log(res.logdir))
    assert m["reached_front"] and np.isfinite(m["gradient_median_rad"])


def _hand_log(tmp_path):
    rows = np.full((10, N_COLUMNS), np.nan)
    for i in range(10):
        r = rows[i]
        r[COL.time] = float(i)
        r[COL.x] = float(i)  # 1 m a step east: path 9 m
        r[COL.y] = 0.0
        r[COL.lon] = 21.0 + 1e-5 * i
        r[COL.lat] = 61.5
        phase = 1 if i >= 4 else 0
        r[COL.phase] = phase
        r[COL.delta_ref] = 7.45
        r[COL.chl_true] = 7.45 + (0.1 if i % 2 else -0.1) if phase else 5.0
        r[COL.grad_true_x], r[COL.grad_true_y] = 1.0, 0.0
        ang = 0.2 if i < 9 else 1.0
        r[COL.grad_est_x], r[COL.grad_est_y] = np.cos(ang), np.sin(ang)
        r[COL.front_dist] = 2.0 * i
    w = MissionLogWriter(tmp_path / "hand", {"config": {"control": {"delta_ref": 7.45}, "data": {"day": "2021-04-17"}}})
    w.write(rows[:5])
    w.write(rows[5:])
    w.finish("hand-made", {"wall_time_s": 2.0})
    return tmp_path / "hand"


def test_metrics_on_a_hand_made_log(tmp_path):
    m = compute_metrics(read_log(_hand_log(tmp_path)))
    assert m["steps"] == 10 and m["tracking_steps"] == 6 and m["reached_front"]
    assert m["time_to_front_s"] == 4.0
    assert m["tracking_rms"] == pytest.approx(0.1)
    assert m["tracking_mean"] == pytest.approx(0.0, abs=1e-12)
    assert m["tracking_max"] == pytest.approx(0.1)
    assert m["tracking_rms_settled"] == pytest.approx(0.1)  # from the first sign change: all +-0.1
    assert m["gradient_median_rad"] == pytest.approx(0.2)
    assert m["gradient_max_rad"] == pytest.approx(1.0)
    assert m["front_distance_mean_m"] == pytest.approx(np.mean(2.0 * np.arange(4, 10)))
    assert m["path_length_m"] == pytest.approx(9.0)
    assert m["steps_per_second"] == pytest.approx(5.0)


def test_settled_errors_start_at_the_first_crossing_of_the_reference():
    from bloomtrack.metrics import settled

    np.testing.assert_array_equal(settled(np.array([-0.3, -0.2, np.nan, -0.1, 0.05, -0.05])), [0.05, -0.05])
    np.testing.assert_array_equal(settled(np.array([0.2, 0.1, 0.0, 0.1])), [0.0, 0.1])
    assert settled(np.array([-0.3, -0.2])).size == 0  # never reached the reference


def test_log_is_cf_trajectory_netcdf(tmp_path):
    import xarray as xr

    d = _hand_log(tmp_path)
    ds = xr.open_dataset(d / "trajectory.nc")  # plain xarray, CF time decoding on
    assert ds.attrs["featureType"] == "trajectory"
    assert ds["lat"].attrs["standard_name"] == "latitude"
    assert str(ds["time"].values[0]).startswith("2021-04-17T00:00:00")
    assert ds["branch"].attrs["flag_meanings"].split()[:4] == ["plan", "track", "abort", "end"]
    assert list(ds["reason_code"].attrs["flag_values"])[:2] == [0, 1] and ds.attrs["delta_ref"] == 7.45
    # the NetCDF (built from the rows in memory) holds exactly what the journal holds
    journal = np.fromfile(d / "log.f64", dtype="<f8").reshape(-1, N_COLUMNS)
    assert journal.shape == (10, N_COLUMNS)
    raw = xr.open_dataset(d / "trajectory.nc", decode_times=False)
    for i, name in enumerate(NAMES):
        np.testing.assert_array_equal(raw[name].values, journal[:, i], err_msg=name)
    # exports for other tools, every double round-tripped
    import pyarrow as pa
    import pyarrow.parquet as pq

    back = np.loadtxt(export_log(d, tmp_path / "log.csv"), delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back, journal)
    table = pq.read_table(export_log(d, tmp_path / "log.parquet"))
    assert table.schema.names == list(NAMES) and table.schema.field("x").metadata[b"units"] == b'"m"'
    np.testing.assert_array_equal(table["front_dist"].to_numpy(), journal[:, COL.front_dist])
    with pa.ipc.open_file(export_log(d, tmp_path / "log.arrow")) as f:
        np.testing.assert_array_equal(f.read_all()["x"].to_numpy(), journal[:, COL.x])


CRASH_SCRIPT = """
import sys
from bloomtrack.mission import build_estimator, load_world, simulate
from bloomtrack.mission.scenario import synthetic_config
cfg = synthetic_config(sys.argv[1], overrides=["estimator.kind=lsq", "control.gradient_filter=lowpass",
                                               "run.flush_every_s=5", "limits.max_time_s=200000"])
world = load_world(cfg)
simulate(cfg, world, build_estimator(cfg, None, world), sys.argv[1] + "/log")
"""


def test_sigkill_leaves_a_readable_log_up_to_the_last_flush(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", CRASH_SCRIPT, str(tmp_path)], env=dict(os.environ))
    stream = tmp_path / "log" / "log.f64"
    deadline = time.time() + 120
    while time.time() < deadline:
        if stream.exists() and stream.stat().st_size > 400_000:
            break
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (tmp_path / "log" / "trajectory.nc").exists()
    ds = read_log(tmp_path / "log")
    n = ds.sizes["obs"]
    assert n > 500
    np.testing.assert_array_equal(ds["time"].values, np.arange(n, dtype=float))  # no gap, nothing lost
    assert "incomplete" in ds.attrs["end_reason"]
    metrics = compute_metrics(ds)
    assert metrics["steps"] == n


def test_a_row_cut_short_is_dropped(tmp_path):
    """A crash mid-write leaves a last row cut short: it is dropped, the rest reads."""
    d = _hand_log(tmp_path)
    (d / "trajectory.nc").unlink()
    stream = d / "log.f64"
    data = stream.read_bytes()
    stream.write_bytes(data[: len(data) - 100])  # into the last row
    with pytest.warns(UserWarning, match="dropped a row cut short"):
        ds = read_log(d)
    assert ds.sizes["obs"] == 9
    np.testing.assert_array_equal(ds["x"].values, np.arange(9.0))


def _not_blank(png):
    img = imread(png)
    return img[..., :3].std() > 0.05


def test_mission_cli_on_the_synthetic_scenario_and_report(tmp_path):
    runner = CliRunner()
    out = tmp_path / "run"
    r = runner.invoke(
        app,
        [
            "mission",
            "-o",
            str(out),
            "--set",
            "limits.max_time_s=900",
            "--set",
            "data.training_points=200",
            "--set",
            "data.training_starts=1",
        ],
    )
    assert r.exit_code == 0, r.output
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (
        "tracking_rms",
        "tracking_p95",
        "gradient_median_rad",
        "gradient_p95_rad",
        "front_distance_mean_m",
        "reached_front",
        "steps",
        "steps_per_second",
    ):
        assert key in metrics
    assert metrics["steps"] == 901 and metrics["end_reason"] == "time limit reached (limits.max_time_s = 900)"
    for name in ("overview.png", "zooms.png", "timeseries.png", "branches.png"):
        assert _not_blank(out / name), name
        assert name in r.output
    assert "| steps | 901 |" in (out / "report.md").read_text()
    # the report's table renders: a Markdown parser (markdown-it, with tables) finds every metric in a row of
    # three cells (an unescaped "|" in a label would split its row)
    from markdown_it import MarkdownIt

    from bloomtrack.mission.report import METRIC_LABELS

    tokens = MarkdownIt("commonmark").enable("table").parse((out / "report.md").read_text())
    rows, cells = [], 0
    for tok in tokens:
        if tok.type == "tr_open":
            cells = 0
        elif tok.type in ("td_open", "th_open"):
            cells += 1
        elif tok.type == "tr_close":
            rows.append(cells)
    assert rows == [3] * (1 + len(METRIC_LABELS)), rows
    again = tmp_path / "again"
    r = runner.invoke(app, ["report", str(out / "log"), "-o", str(again)])
    assert r.exit_code == 0, r.output
    assert json.loads((again / "metrics.json").read_text())["steps"] == 901
    r = runner.invoke(app, ["mission", str(tmp_path / "missing.toml")])
    assert r.exit_code == 2 and "no such mission config" in r.output


def test_report_of_a_real_mission_has_figures(real_files, tmp_path):
    _, olci = real_files
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["limits.max_time_s=2500"])
    res = run_mission(cfg, tmp_path / "log", data_dir=olci.parent, kernel=LOW_RES_KERNEL)
    metrics, figures = write_report(res.logdir, tmp_path / "rep", data_dir=olci.parent)
    assert metrics["steps"] == 2501 and set(figures) == {
        "overview",
        "zooms",
        "timeseries",
        "branch timeline",
        "bloom map",
    }
    assert _not_blank(tmp_path / "rep" / "overview.png")
    assert _not_blank(tmp_path / "rep" / "bloom_map.png") and (tmp_path / "rep" / "bloom_map.nc").exists()


def test_auv3dof_sam_mission_on_real_data(real_files, tmp_path):
    _, olci = real_files
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["limits.max_time_s=3000", "vehicle.kind=auv3dof"])
    res = run_mission(cfg, tmp_path / "log", data_dir=olci.parent, kernel=LOW_RES_KERNEL)
    ds = read_log(res.logdir)
    m = compute_metrics(ds)
    assert res.steps == 3001 and m["reached_front"]
    # sanity bounds (the dynamic vehicle weaves more than the point vehicle; figures in the README):
    # it stays in the frontal zone once tracking
    assert m["tracking_p95"] < 0.5 and m["front_distance_mean_m"] < 100
    speed = ds["speed"].values[100:]
    assert np.all(np.abs(speed - 1.0) < 0.1)  # the speed autopilot holds 1 m/s through turns


def test_a_start_on_land_is_refused_before_training_and_a_simulation_there_ends_at_once(real_files, tmp_path):
    from bloomtrack.mission import build_estimator, load_world, simulate
    from bloomtrack.mission.plan import PlanError

    _, olci = real_files
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["start.lon=21.7", "start.lat=61.5"])
    with pytest.raises(PlanError, match=r"plan\.start = \[21\.7, 61\.5\] is on land"):
        run_pipeline(cfg, tmp_path / "refused", data_dir=olci.parent)  # no kernel given: it would train
    assert not (tmp_path / "refused" / "kernel.json").exists()
    world = load_world(cfg, olci.parent)  # the simulation alone ends at once: no truth on land
    res = simulate(cfg, world, build_estimator(cfg, LOW_RES_KERNEL, world), tmp_path / "log", kernel=LOW_RES_KERNEL)
    assert res.steps == 0 and "left the data" in res.end_reason
    metrics, figures = write_report(tmp_path / "log", tmp_path / "rep", data_dir=olci.parent)
    assert metrics["steps"] == 0 and not metrics["reached_front"] and figures == {}
    assert "No step was logged" in (tmp_path / "rep" / "report.md").read_text()


def test_stop_bounds_fire_on_the_right_side():
    from bloomtrack.mission.core import Safety

    cfg = load_config(None, ["limits.max_lat=61.64", "limits.min_lon=20.5", "start.lat=61.5", "start.lon=21.0"])
    safety = Safety(cfg, None, (0.0, 0.0))
    assert safety.end(0.0, 21.0, 61.60) == (0, "")
    assert safety.end(0.0, 21.0, 61.64)[1] == "reached limits.max_lat = 61.64"
    assert safety.end(0.0, 20.4, 61.60)[1] == "reached limits.min_lon = 20.5"
    assert safety.end(86_400.0, 21.0, 61.60)[1] == "time limit reached (limits.max_time_s = 86400)"
    assert Safety(load_config(), None, (0.0, 0.0)).end(10.0, 0.0, 90.0) == (0, "")


@pytest.mark.slow
def test_a_seek_that_has_not_found_the_front_turns_to_the_prior_gradient(real_files, tmp_path):
    """plan.seek_prior_gradient_after_s (1800 s by default): from 21.10 E 62.05 N the previous days' nearest
    front point leads the seek without the switch (none) away from today's front for the 3 hours; switched
    to the smoothed prior's gradient after 30 minutes without a front, the vehicle is on the front within
    them (logged as seek_prior_gradient at 1800 s).  The paper's mission, which engages at 1610 s, is the
    same bit for bit with and without the switch.  The replay reproduces the switched mission's decisions."""
    from bloomtrack.analysis.replay import replay
    from bloomtrack.logschema import REASON
    from conftest import OLCI_KERNEL

    far = ["start.lon=21.10", "start.lat=62.05", "limits.max_time_s=10800", "limits.max_lat=none"]
    switch, no_switch = "plan.seek_prior_gradient_after_s=1800", "plan.seek_prior_gradient_after_s=none"
    assert load_config(ROOT / "configs" / "paper_mission.toml").plan.seek_prior_gradient_after_s == 1800.0
    on_front, logdirs = {}, {}
    for name, ov in (("no switch", [*far, no_switch]), ("switched", [*far, switch])):
        cfg = load_config(ROOT / "configs" / "paper_mission.toml", ov)
        r = run_pipeline(cfg, tmp_path / name, data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, report=False)
        logdirs[name] = r.mission.logdir
        ds = read_log(r.mission.logdir)
        err = ds["chl_true"].values - 7.45
        on_front[name] = bool(np.any(np.sign(err[np.isfinite(err)]) != np.sign(err[0])))
        codes = ds["reason_code"].values
        switched = ds["time"].values[codes == REASON.seek_prior_gradient]
        assert switched.tolist() == ([1800.0] if name == "switched" else [])
    assert on_front == {"no switch": False, "switched": True}
    assert replay(logdirs["switched"], tmp_path / "replay", data_dir=REAL_DATA_DIR)["decisions_reproduced"]
    # a log written before the setting existed (its config without the key) was flown without the switch, and
    # replays so (config.from_log_dict), not with today's default; read from its stream and meta.json
    (logdirs["no switch"] / "trajectory.nc").unlink()
    meta_path = logdirs["no switch"] / "meta.json"
    meta = json.loads(meta_path.read_text())
    del meta["config"]["plan"]["seek_prior_gradient_after_s"]
    meta_path.write_text(json.dumps(meta))
    assert replay(logdirs["no switch"], tmp_path / "replay_old", data_dir=REAL_DATA_DIR)["decisions_reproduced"]
    paper = {}
    for name, ov in (("paper", [no_switch]), ("paper_switched", [switch])):
        cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["limits.max_time_s=2400", *ov])
        r = run_pipeline(cfg, tmp_path / name, data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, report=False)
        paper[name] = read_log(r.mission.logdir)
    for col in ("x", "y", "course", "grad_est_x"):
        np.testing.assert_array_equal(paper["paper"][col].values, paper["paper_switched"][col].values, err_msg=col)


def test_ctrl_c_ends_a_mission_with_the_metrics_and_report_of_what_was_flown(tmp_path):
    """SIGINT (Ctrl-C) in the middle of `bloomtrack mission`: the mission ends at once, the log is complete
    (trajectory.nc, an `interrupted` event), metrics.json and report.md are written, one line says so, exit 130."""
    import signal
    import subprocess
    import sys
    import time

    from conftest import SYNTHETIC_KERNEL

    kernel = tmp_path / "kernel.json"
    SYNTHETIC_KERNEL.save(kernel)
    out = tmp_path / "m"
    cmd = [sys.executable, "-c", "from bloomtrack.cli import app; app()", "mission", "-o", str(out), "--no-figures"]
    cmd += ["--set", f'data.kernel="{kernel}"', "--set", "limits.max_time_s=86400"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        lines.append(line)
        if not line or "mission 0 %" in line:
            break
    time.sleep(1.0)  # some steps flown
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=60)
    text = "".join(lines) + rest
    assert proc.returncode == 130, text
    assert "interrupted: the log, metrics and report above are of the" in text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["end_reason"].startswith("interrupted (Ctrl-C)") and 10 < metrics["steps"] < 86400
    assert (out / "report.md").exists() and (out / "log" / "trajectory.nc").exists()
    events = [json.loads(x) for x in (out / "log" / "events.jsonl").read_text().splitlines()]
    assert events[-1]["code"] == REASONS.index("interrupted")


@pytest.mark.slow
def test_ctrl_c_while_a_mission_trains_its_kernel_stops_at_once_and_leaves_no_folder(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "m"
    cfg = str(ROOT / "configs" / "paper_mission.toml")
    cmd = [sys.executable, "-c", "from bloomtrack.cli import app; app()", "mission", cfg,
           "--set", "data.kernel=none", "--set", "data.training_points=3000", "-o", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    first = proc.stdout.readline()
    assert first.startswith("kernel: training on"), first
    time.sleep(1.5)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130 and time.monotonic() - t0 < 3.0, first + rest
    assert "interrupted: `bloomtrack mission` stopped (nothing was written" in rest and not out.exists()


@pytest.mark.slow
def test_the_paper_mission_at_noise_0_05_leaves_the_islands_it_circled(tmp_path):
    """The paper's mission at sensor noise 0.05 (inside its sensitivity range), seed 0: tracking, the vehicle
    closes on an island of the 7.45 level set 10.5 h in, and without limits.loop_escapes the no-progress check
    aborts there.  With them (the default) it leaves each loop away from its centre and reaches the stop
    latitude; each leave is an event, a `leave` stretch of control.leave_loop_m, and TrackFront after it."""
    from bloomtrack.logschema import BRANCH

    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["sensor.noise_std=0.05", "run.seed=0"])
    before = run_mission(cfg.set({"limits.loop_escapes": 0}), tmp_path / "before")
    assert before.end_reason.startswith("abort: no progress") and "(circling)" in before.end_reason
    assert 9 * 3600 < before.steps < 12 * 3600
    now = run_mission(cfg, tmp_path / "now")
    assert now.end_reason == "reached limits.max_lat = 61.64"
    ds = read_log(now.logdir)
    leave = ds["branch"].values == BRANCH.leave
    began = np.flatnonzero(leave & ~np.r_[False, leave[:-1]])
    ended = np.flatnonzero(leave & ~np.r_[leave[1:], False])
    events = [e for e in log_events(ds) if e["code"] == REASONS.index("leave_loop")]
    assert 1 <= len(events) <= cfg.limits.loop_escapes and len(began) == len(events)
    assert [e["t"] for e in events] == list(ds["time"].values[began])
    x, y = ds["x"].values, ds["y"].values
    flown = np.hypot(x[ended] - x[began], y[ended] - y[began])
    assert np.all((flown > 0.8 * cfg.control.leave_loop_m) & (flown < cfg.control.leave_loop_m + 5))
    assert np.all(ds["branch"].values[ended + 1] == BRANCH.track)  # back on the front at once (still engaged)
    write_report(now.logdir, tmp_path / "report")
    assert imread(tmp_path / "report" / "overview.png").shape[0] > 0
