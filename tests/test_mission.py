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
from bloomtrack.gp.training import KernelFit
from bloomtrack.metrics import compute_metrics
from bloomtrack.mission import MissionConfigError, load_config, run_mission
from bloomtrack.mission.report import write_report
from bloomtrack.missionlog import COLUMNS, MissionLogWriter, read_log

ROOT = Path(__file__).resolve().parents[1]
# What `bloomtrack train` finds on the low-res days before 17 April 2021 (see README); an input here.
LOW_RES_KERNEL = KernelFit(variance=54.009, lengthscales_m=(12_731.0, 12_156.0), lengthscales_deg=None,
                           nll=3241.22, noise_std=1e-3, n_points_per_day=[1000, 1000, 1000])


def _write(tmp_path, text):
    p = tmp_path / "m.toml"
    p.write_text(textwrap.dedent(text))
    return p


def test_config_defaults_are_the_papers():
    cfg = load_config()
    assert cfg["control"]["delta_ref"] == 7.45 and cfg["control"]["alpha_seek"] == 10
    assert cfg["control"]["alpha_follow"] == 1 and cfg["vehicle"]["speed_m_s"] == 1.0
    assert cfg["estimator"]["window"] == 200 and cfg["sensor"]["noise_std"] == 1e-3
    assert cfg["control"]["measurement_weights"] == [0.2, 0.3, 0.5] and cfg["control"]["gradient_alpha"] == 0.97
    assert cfg["sensor"]["rate_hz"] == 1.0


@pytest.mark.parametrize("text, message", [
    ("[control]\nalpha_seek = 'ten'\n", r"control\.alpha_seek = 'ten' has the wrong type; expected a number"),
    ("[control]\nalpha_sek = 10\n", r"unknown key control\.alpha_sek = 10"),
    ("[estimator]\nkind = 'kriging'\n", r"estimator\.kind = 'kriging' is out of range; expected 'gp' or 'lsq'"),
    ("[sensor]\nnoise_std = -1.0\n", r"sensor\.noise_std = -1\.0 is out of range"),
    ("[weather]\nwind = 3\n", r"unknown section \[weather\]"),
    ("[control\n", r"not valid TOML"),
])
def test_config_errors_name_key_and_value(tmp_path, text, message):
    with pytest.raises(MissionConfigError, match=message):
        load_config(_write(tmp_path, text))


def test_overrides():
    cfg = load_config(None, ["estimator.kind=lsq", "sensor.noise_std=0.01", "stop.max_lat=61.6"])
    assert cfg["estimator"]["kind"] == "lsq" and cfg["sensor"]["noise_std"] == 0.01
    with pytest.raises(MissionConfigError, match="SECTION.KEY=VALUE"):
        load_config(None, ["estimator"])
    with pytest.raises(MissionConfigError, match="vehicle.speed_m_s = 0"):
        load_config(None, ["vehicle.speed_m_s=0"])


def test_short_real_data_mission_reaches_and_keeps_the_front(real_files, tmp_path):
    model, olci = real_files
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["stop.duration_s=5000"])
    res = run_mission(cfg, tmp_path / "log", data_dir=olci.parent, kernel=LOW_RES_KERNEL)
    m = compute_metrics(read_log(res.logdir))
    assert res.steps == 5000 and m["reached_front"]
    assert m["tracking_steps"] > 2500
    assert m["tracking_p95"] < 0.1          # |chl - 7.45| while tracking
    assert m["gradient_median_rad"] < 0.25
    assert m["front_distance_mean_m"] < 50
    # config + seed reproduce the mission exactly
    again = run_mission(cfg, tmp_path / "log2", data_dir=olci.parent, kernel=LOW_RES_KERNEL)
    a, b = read_log(res.logdir), read_log(again.logdir)
    for name in ("x", "y", "chl_measured", "grad_est_x"):
        np.testing.assert_array_equal(a[name].values, b[name].values)


def test_lsq_mission_runs_side_by_side(real_files, tmp_path):
    _, olci = real_files
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["stop.duration_s=3000", "estimator.kind=lsq"])
    res = run_mission(cfg, tmp_path / "log", data_dir=olci.parent)
    m = compute_metrics(read_log(res.logdir))
    assert m["reached_front"] and np.isfinite(m["gradient_median_rad"])


def _hand_log(tmp_path):
    rows = []
    for i in range(10):
        r = np.full(len(COLUMNS), np.nan)
        r[list(COLUMNS).index("time")] = float(i)
        r[list(COLUMNS).index("x")] = float(i)          # 1 m a step east: path 9 m
        r[list(COLUMNS).index("y")] = 0.0
        r[list(COLUMNS).index("lon")] = 21.0 + 1e-5 * i
        r[list(COLUMNS).index("lat")] = 61.5
        phase = 1 if i >= 4 else 0
        r[list(COLUMNS).index("phase")] = phase
        r[list(COLUMNS).index("chl_true")] = 7.45 + (0.1 if i % 2 else -0.1) if phase else 5.0
        r[list(COLUMNS).index("grad_true_x")], r[list(COLUMNS).index("grad_true_y")] = 1.0, 0.0
        ang = 0.2 if i < 9 else 1.0
        r[list(COLUMNS).index("grad_est_x")], r[list(COLUMNS).index("grad_est_y")] = np.cos(ang), np.sin(ang)
        r[list(COLUMNS).index("front_dist")] = 2.0 * i
        rows.append(r)
    w = MissionLogWriter(tmp_path / "hand", {"config": {"control": {"delta_ref": 7.45}, "data": {"day": "2021-04-17"}}})
    for r in rows:
        w.append(r)
    w.finish("hand-made", {"wall_time_s": 2.0})
    return tmp_path / "hand"


def test_metrics_on_a_hand_made_log(tmp_path):
    m = compute_metrics(read_log(_hand_log(tmp_path)))
    assert m["steps"] == 10 and m["tracking_steps"] == 6 and m["reached_front"]
    assert m["time_to_front_s"] == 4.0
    assert m["tracking_rms"] == pytest.approx(0.1)
    assert m["tracking_mean"] == pytest.approx(0.0, abs=1e-12)
    assert m["tracking_max"] == pytest.approx(0.1)
    assert m["tracking_rms_settled"] == pytest.approx(0.1)     # from the first sign change: all +-0.1
    assert m["gradient_median_rad"] == pytest.approx(0.2)
    assert m["gradient_max_rad"] == pytest.approx(1.0)
    assert m["front_distance_mean_m"] == pytest.approx(np.mean(2.0 * np.arange(4, 10)))
    assert m["path_length_m"] == pytest.approx(9.0)
    assert m["steps_per_second"] == pytest.approx(5.0)


def test_settled_errors_start_at_the_first_crossing_of_the_reference():
    from bloomtrack.metrics import settled

    np.testing.assert_array_equal(settled(np.array([-0.3, -0.2, np.nan, -0.1, 0.05, -0.05])), [0.05, -0.05])
    np.testing.assert_array_equal(settled(np.array([0.2, 0.1, 0.0, 0.1])), [0.0, 0.1])
    assert settled(np.array([-0.3, -0.2])).size == 0                 # never reached the reference


def test_log_is_cf_trajectory_netcdf(tmp_path):
    import xarray as xr

    d = _hand_log(tmp_path)
    ds = xr.open_dataset(d / "trajectory.nc")     # plain xarray, CF time decoding on
    assert ds.attrs["featureType"] == "trajectory"
    assert ds["lat"].attrs["standard_name"] == "latitude"
    assert str(ds["time"].values[0]).startswith("2021-04-17T00:00:00")
    # the NetCDF (built from the rows in memory) holds exactly what the CSV holds
    from bloomtrack.missionlog import _read_csv

    csv_rows = _read_csv(d / "log.csv", list(COLUMNS))
    raw = xr.open_dataset(d / "trajectory.nc", decode_times=False)
    for i, name in enumerate(COLUMNS):
        np.testing.assert_array_equal(raw[name].values, csv_rows[:, i], err_msg=name)


CRASH_SCRIPT = """
import sys
from bloomtrack.mission.scenario import synthetic_config
from bloomtrack.mission.simulation import run_mission
cfg = synthetic_config(sys.argv[1], overrides=["estimator.kind=lsq", "run.flush_every_s=5", "stop.duration_s=200000"])
run_mission(cfg, sys.argv[1] + "/log")
"""


def test_sigkill_leaves_a_readable_log_up_to_the_last_flush(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", CRASH_SCRIPT, str(tmp_path)], env=dict(os.environ))
    csv = tmp_path / "log" / "log.csv"
    deadline = time.time() + 120
    while time.time() < deadline:
        if csv.exists() and csv.stat().st_size > 200_000:
            break
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (tmp_path / "log" / "trajectory.nc").exists()
    with pytest.warns(UserWarning, match="torn") if csv.read_text()[-1:] != "\n" else _nullcontext():
        ds = read_log(tmp_path / "log")
    n = ds.sizes["obs"]
    assert n > 500
    np.testing.assert_array_equal(ds["time"].values, np.arange(n, dtype=float))   # no gap, nothing lost
    assert "incomplete" in ds.attrs["end_reason"]
    metrics = compute_metrics(ds)
    assert metrics["steps"] == n


def test_a_line_cut_short_with_all_its_fields_is_dropped(tmp_path):
    """A crash mid-line can leave a last line with every comma but a truncated number: no newline."""
    d = _hand_log(tmp_path)
    (d / "trajectory.nc").unlink()
    csv = d / "log.csv"
    text = csv.read_text()
    last = text.rstrip("\n").rsplit("\n", 1)[1]
    csv.write_text(text + last[:-3])          # the same number of fields, the last value cut
    with pytest.warns(UserWarning, match="dropped 1 torn line"):
        ds = read_log(d)
    assert ds.sizes["obs"] == 10


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _not_blank(png):
    img = imread(png)
    return img[..., :3].std() > 0.05


def test_mission_cli_on_the_synthetic_scenario_and_report(tmp_path):
    runner = CliRunner()
    out = tmp_path / "run"
    r = runner.invoke(app, ["mission", "-o", str(out), "--set", "stop.duration_s=900",
                            "--set", "data.training_points=200", "--set", "data.training_starts=1"])
    assert r.exit_code == 0, r.output
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("tracking_rms", "tracking_p95", "gradient_median_rad", "gradient_p95_rad",
                "front_distance_mean_m", "reached_front", "steps", "steps_per_second"):
        assert key in metrics
    assert metrics["steps"] == 900
    for name in ("overview.png", "zooms.png", "timeseries.png"):
        assert _not_blank(out / name), name
    assert "| steps | 900 |" in (out / "report.md").read_text()
    again = tmp_path / "again"
    r = runner.invoke(app, ["report", str(out / "log"), "-o", str(again)])
    assert r.exit_code == 0, r.output
    assert json.loads((again / "metrics.json").read_text())["steps"] == 900
    r = runner.invoke(app, ["mission", str(tmp_path / "missing.toml")])
    assert r.exit_code == 2 and "no such mission config" in r.output


def test_report_of_a_real_mission_has_figures(real_files, tmp_path):
    _, olci = real_files
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["stop.duration_s=2500"])
    run_mission(cfg, tmp_path / "log", data_dir=olci.parent, kernel=LOW_RES_KERNEL)
    metrics = write_report(tmp_path / "log", tmp_path / "rep", data_dir=olci.parent)
    assert metrics["steps"] == 2500
    assert _not_blank(tmp_path / "rep" / "overview.png")


def test_auv3dof_sam_mission_on_real_data(real_files, tmp_path):
    _, olci = real_files
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["stop.duration_s=3000", "vehicle.kind=auv3dof"])
    res = run_mission(cfg, tmp_path / "log", data_dir=olci.parent, kernel=LOW_RES_KERNEL)
    ds = read_log(res.logdir)
    m = compute_metrics(ds)
    assert res.steps == 3000 and m["reached_front"]
    # sanity bounds (the dynamic vehicle weaves more than the point vehicle; figures in the README):
    # it stays in the frontal zone once tracking
    assert m["tracking_p95"] < 0.5 and m["front_distance_mean_m"] < 100
    speed = ds["speed"].values[100:]
    assert np.all(np.abs(speed - 1.0) < 0.1)            # the speed autopilot holds 1 m/s through turns


def test_a_start_on_land_ends_at_once_with_its_reason(real_files, tmp_path):
    _, olci = real_files
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ["start.lon=21.7", "start.lat=61.5"])
    res = run_mission(cfg, tmp_path / "log", data_dir=olci.parent, kernel=LOW_RES_KERNEL)
    assert res.steps == 0 and "left the data" in res.end_reason
    metrics = write_report(tmp_path / "log", tmp_path / "rep", data_dir=olci.parent)
    assert metrics["steps"] == 0 and not metrics["reached_front"]
    assert "No step was logged" in (tmp_path / "rep" / "report.md").read_text()


def test_stop_bounds_fire_on_the_right_side():
    from bloomtrack.mission.simulation import _bound_reached

    bounds = [("max_lat", 61.64, True, True), ("min_lon", 20.5, False, False)]
    assert _bound_reached(bounds, 21.0, 61.60) is None
    assert _bound_reached(bounds, 21.0, 61.64) == "max_lat"
    assert _bound_reached(bounds, 20.4, 61.60) == "min_lon"
    assert _bound_reached([], 0.0, 90.0) is None
