"""Field-trial mode (the scaled map placed at the vehicle's start) and the replay of recorded missions."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from bloomtrack.analysis.replay import ReplayError, export_rostopics, replay
from bloomtrack.cli import app
from bloomtrack.data import open_chlorophyll
from bloomtrack.field import Field
from bloomtrack.metrics import compute_metrics
from bloomtrack.mission import load_config, load_world, run_pipeline
from bloomtrack.missionlog import read_log
from bloomtrack.trial import ScaledMapWorld
from conftest import LOW_RES_KERNEL, OLCI_KERNEL, return_courses_checked

ROOT = Path(__file__).resolve().parents[1]
ORIGIN = (20.789894104, 61.418712616)
ANCHOR = (20.7921, 61.4207)
START = (18.72, 59.31)


@pytest.fixture(scope="module")
def map_field(real_files):
    _, olci = real_files
    return Field.from_dataarray(open_chlorophyll(olci), day="2021-04-17")


def test_coordinate_chain_on_hand_computed_points(map_field):
    w = ScaledMapWorld(map_field, 100.0, ORIGIN, ANCHOR, START)
    # the start maps to the anchor, the anchor to origin + (anchor - origin) * 100 on the map
    vlon, vlat = w.real_to_virtual(*START)
    assert (vlon, vlat) == pytest.approx(ANCHOR, abs=1e-12)
    mlon, mlat = w.real_to_map(*START)
    assert mlon == pytest.approx(20.789894104 + 0.002205896 * 100, abs=1e-9)  # 21.0104837
    assert mlat == pytest.approx(61.418712616 + 0.001987384 * 100, abs=1e-9)  # 61.6174510
    # 0.0001 deg east of the start at sea is 0.01 deg east on the map
    mlon2, mlat2 = w.real_to_map(START[0] + 1e-4, START[1])
    assert mlon2 - mlon == pytest.approx(0.01, rel=1e-9) and mlat2 == pytest.approx(mlat, abs=1e-12)
    # a metre at sea is about 100 map metres (times the ratio of the latitudes' metres per degree)
    rx, ry = w.metres_ratio()
    assert 0.0105 < rx < 0.0109 and 0.0099 < ry < 0.0101
    # the local metres chain: x, y at sea -> the same value as the map at the mapped point
    x, y = w.frame.to_xy(START[0] + 2e-4, START[1] + 1e-4)
    p = w.real_to_map(START[0] + 2e-4, START[1] + 1e-4)
    mx, my = map_field.frame.to_xy(*p)
    assert w.value_at(float(x), float(y)) == pytest.approx(float(map_field.value([mx, my])), rel=1e-9)


def test_trial_gradient_matches_finite_differences(map_field):
    w = ScaledMapWorld(map_field, 100.0, ORIGIN, ANCHOR, START)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-80, 80, (200, 2))
    h = 1e-3
    fd = np.stack(
        [
            (w.value(pts + [h, 0]) - w.value(pts - [h, 0])) / (2 * h),
            (w.value(pts + [0, h]) - w.value(pts - [0, h])) / (2 * h),
        ],
        axis=-1,
    )
    g = w.gradient(pts)
    ok = np.all(np.isfinite(fd), axis=1) & np.all(np.isfinite(g), axis=1)
    close = np.abs(fd[ok] - g[ok]).max(axis=1) < 1e-3 * np.abs(g[ok]).max()
    assert ok.sum() > 150 and close.mean() > 0.95


@pytest.fixture(scope="module")
def trial_log(real_files, tmp_path_factory):
    _, olci = real_files
    cfg = load_config(ROOT / "configs" / "field_trial.toml")
    out = tmp_path_factory.mktemp("trial")
    res = run_pipeline(cfg, out, data_dir=olci.parent, kernel=LOW_RES_KERNEL, report=False).mission
    return res, res.logdir, olci.parent


def test_field_trial_under_the_papers_conditions(trial_log):
    res, logdir, _ = trial_log
    assert res.steps == 661 and res.end_reason == "time limit reached (limits.max_time_s = 660)"  # 11 min at 1 Hz
    ds = read_log(logdir)
    m = compute_metrics(ds)
    assert m["reached_front"]
    assert 40 < m["path_length_m"] < 90  # 0.1 m/s with a 0.02 m/s current
    assert np.isfinite(m["front_distance_max_m"]) and np.isfinite(m["gradient_median_rad"])
    gps_err = np.hypot(ds["fix_x"].values - ds["x"].values, ds["fix_y"].values - ds["y"].values)
    nav_err = np.hypot(ds["nav_x"].values - ds["x"].values, ds["nav_y"].values - ds["y"].values)
    assert 0.8 < np.sqrt(np.nanmean(gps_err**2)) / np.sqrt(2) < 1.2  # GPS noise 1 m per axis
    assert np.sqrt(np.nanmean(nav_err[120:] ** 2)) < 0.6 * np.sqrt(np.nanmean(gps_err**2))  # the navigation filter


def test_the_navigation_filter_peeks_without_moving(map_field):
    from bloomtrack.mission.core import Navigator

    nav = Navigator((0.0, 0.0), gps_jump_m=50.0, gps_std_m=1.0)
    nav.update(0.0, (0.0, 0.0), 0.0, 0.1)
    for t, fix in ((1.0, (0.3, -0.2)), (2.0, None), (3.0, (0.1, 0.4))):
        before = (nav.x, nav.y, nav.cx, nav.cy, list(nav._P), nav.fix_age, nav.last_t)
        peeked = nav.peek(t, fix, 0.5, 0.1)
        assert (nav.x, nav.y, nav.cx, nav.cy, list(nav._P), nav.fix_age, nav.last_t) == before
        nav.update(t, fix, 0.5, 0.1)
        assert peeked == (nav.x, nav.y)


def test_the_virtual_sensor_reads_the_map_where_the_navigation_puts_the_vehicle(trial_log, real_files, tmp_path):
    """As on SAM at sea, whose look-up-table sensor knew only its navigation position: the truth columns
    are the map there; with trial.sensor_position = "actual" they are the map at the simulated vehicle."""
    _, _, data_dir = trial_log
    cfg = load_config(ROOT / "configs" / "field_trial.toml")
    assert cfg.trial.sensor_position == "navigation"
    world = load_world(cfg, data_dir)
    assert cfg.trial.sensor_interpolation == "linear"
    logs = {}
    for interp in ("linear", "smooth"):
        for where in ("navigation", "actual"):  # with the kernel the mission trains (the 300 m days')
            run = run_pipeline(
                cfg.set({"trial.sensor_position": where, "trial.sensor_interpolation": interp}, "test"),
                tmp_path / f"{where}_{interp}",
                data_dir=data_dir,
                kernel=OLCI_KERNEL,
                report=False,
            )
            logs[where, interp] = read_log(run.mission.logdir)
    for where, cols in (("navigation", ("nav_x", "nav_y")), ("actual", ("x", "y"))):
        ds = logs[where, "linear"]
        xy = np.column_stack([ds[c].values for c in cols])
        wet = np.isfinite(ds["chl_true"].values)
        assert wet.sum() > 600
        np.testing.assert_allclose(ds["chl_true"].values[wet], world.value(xy[wet]), rtol=1e-12)
        g = world.gradient(xy[wet])
        np.testing.assert_allclose(ds["grad_true_x"].values[wet], g[:, 0], rtol=1e-9, atol=1e-12)
        p = world.paper_gradient(xy[wet])
        np.testing.assert_allclose(ds["grad_paper_y"].values[wet], p[:, 1], rtol=1e-9, atol=1e-12)
    # the same GPS noise: read where the estimator thinks it is, the map agrees with the positions it is
    # given, and the gradient the GP estimates is closer to the truth: on the smooth surface 0.27 against
    # 0.61 rad, under the linear look-up (whose derivative jumps at the 3 m cells' edges) 0.36 against 0.61
    for interp, ratio in (("smooth", 0.5), ("linear", 0.7)):
        nav_median = compute_metrics(logs["navigation", interp])["gradient_median_rad"]
        actual_median = compute_metrics(logs["actual", interp])["gradient_median_rad"]
        assert nav_median < ratio * actual_median, (interp, nav_median, actual_median)
    # a log from before the setting was flown with the sensor at the vehicle, and replays so
    from bloomtrack.mission.config import from_log_dict

    old = cfg.to_dict()
    del old["trial"]["sensor_position"]
    assert from_log_dict(old).trial.sensor_position == "actual"


def test_off_the_front_the_vehicle_heads_back_to_where_it_was_last_on_it(trial_log, tmp_path):
    """SAM-like at 0.1 m/s turns in 7.6 m: past the front, the law's local gradient of 3 m map cells swings
    faster than it turns, and a run crossed into the bloom 27 m (seed 7).  control.return_band (0.25 in the
    trial config): beyond it, the course is the bearing to 10 m along the front from where the measurement
    was last within it (control.return_ahead_m), so the vehicle comes back and goes on along the front."""
    from bloomtrack.logschema import PHASE, REASON
    from bloomtrack.missionlog import log_events

    _, _, data_dir = trial_log
    cfg = load_config(ROOT / "configs" / "field_trial.toml", ["run.seed=7"])
    assert cfg.control.return_band == 0.25
    logs = {}
    for band in (0.25, None):
        run = run_pipeline(
            cfg.set({"control.return_band": band}, "test"),
            tmp_path / str(band),
            data_dir=data_dir,
            kernel=OLCI_KERNEL,
            report=False,
        )
        logs[band] = read_log(run.mission.logdir)
    assert compute_metrics(logs[None])["front_distance_max_m"] > 20.0
    assert compute_metrics(logs[0.25])["front_distance_max_m"] < 10.0
    on = logs[0.25]["phase"].values == PHASE.track  # and it gets on along the front: 20 m and more
    assert np.hypot(*(logs[0.25][c].values[on][-1] - logs[0.25][c].values[on][0] for c in ("x", "y"))) > 20.0
    ds = logs[0.25]
    returns = [e for e in log_events(ds) if e["code"] == REASON.return_to_front]
    assert returns and not any(e["code"] == REASON.return_to_front for e in log_events(logs[None]))
    # every tracking step off the band steers to the point return_ahead_m (10 m) along the front, in the law's
    # follow direction, from the last step within the band (from the log alone)
    checked = return_courses_checked(ds, 7.45, 0.25, 10.0)
    assert checked >= len(returns) and checked > 10


@pytest.mark.slow
def test_simulate_export_replay_reproduces_the_metrics(trial_log, tmp_path):
    _, logdir, data_dir = trial_log
    original = compute_metrics(read_log(logdir))
    ros = tmp_path / "ros"
    paths = export_rostopics(logdir, ros, prefix="sam_2022-07-18")
    assert {p.name for p in ros.iterdir()} >= {
        "sam_2022-07-18-algae_tracking-chlorophyll_sampling.csv",
        "sam_2022-07-18-dr-lat_lon.csv",
        "replay.toml",
    }
    header = paths["chlorophyll_sampling"].read_text().splitlines()[0]
    assert header == "Time,header.seq,header.stamp.secs,header.stamp.nsecs,header.frame_id,lat,lon,sample"
    kernel = tmp_path / "k.json"
    LOW_RES_KERNEL.save(kernel)
    m = replay(ros, tmp_path / "out", kernel_path=kernel, data_dir=data_dir)
    for key in (
        "tracking_rms",
        "gradient_median_rad",
        "front_distance_mean_m",
        "front_distance_max_m",
        "tracking_p95",
    ):
        assert m[key] == pytest.approx(original[key], rel=0.01), key
    # the dead-reckoning topic is the vehicle's navigation (where its virtual sensor read the map, as on
    # SAM): its length, not the simulated true track's, which is smoother than the filtered GPS
    ds = read_log(logdir)
    nav_length = np.hypot(np.diff(ds["nav_x"].values), np.diff(ds["nav_y"].values)).sum()
    assert m["path_length_m"] == pytest.approx(nav_length, rel=0.01)
    assert nav_length > 1.1 * original["path_length_m"]
    # the GP recomputed here is the one on board, but for its noise level, which follows the navigation
    # filter's position std (noisy-input GP): the topics do not carry it
    assert m["onboard_vs_gp"]["median_rad"] < 0.02
    assert (tmp_path / "out" / "overview.png").exists()
    own = replay(logdir, tmp_path / "own", data_dir=data_dir)
    assert own["tracking_rms"] == pytest.approx(original["tracking_rms"], rel=1e-6)
    assert own["decisions_reproduced"] and own["onboard_vs_gp"]["median_rad"] == 0.0


@pytest.mark.slow
def test_the_gradient_topic_is_in_the_vehicles_degrees_and_replay_converts_it(trial_log, tmp_path):
    """SMaRC's GP ran in raw lon/lat: the topic's x, y are per degree of lon and lat.  Read as metric
    components they turn the direction (at 59.3 N a degree of lon is half a degree of lat)."""
    from bloomtrack.geo import metres_per_degree_at

    _, logdir, data_dir = trial_log
    ds = read_log(logdir)
    paths = export_rostopics(logdir, tmp_path / "ros")
    topic = pd.read_csv(paths["gradient"])
    k = int(np.flatnonzero(np.isfinite(ds["grad_est_x"].values))[-1])  # the last step with a gradient
    row = topic.iloc[-1]
    g = np.array([ds["grad_est_x"].values[k], ds["grad_est_y"].values[k]])
    mx, my = metres_per_degree_at(row["lon"], row["lat"])
    expected = g * [mx[0], my[0]]
    np.testing.assert_allclose([row["x"], row["y"]], expected / np.hypot(*expected), rtol=1e-9)
    assert 'gradient_axes = "lonlat_deg"' in paths["sidecar"].read_text()
    kernel = tmp_path / "k.json"
    LOW_RES_KERNEL.save(kernel)
    right = replay(tmp_path / "ros", tmp_path / "a", kernel_path=kernel, data_dir=data_dir)
    wrong = replay(tmp_path / "ros", tmp_path / "b", kernel_path=kernel, data_dir=data_dir, gradient_axes="metric")
    assert right["onboard_vs_gp"]["median_rad"] < 0.02 < 0.1 < wrong["onboard_vs_gp"]["median_rad"]


@pytest.fixture
def ros_dir(trial_log, tmp_path):
    _, logdir, _ = trial_log
    export_rostopics(logdir, tmp_path / "ros")
    return tmp_path / "ros"


def _topic(d, name):
    return next(d.glob(f"*-{name}.csv"))


def test_bad_ros_input_is_named(ros_dir, trial_log, tmp_path):
    _, _, data_dir = trial_log
    _topic(ros_dir, "dr-lat_lon").unlink()
    with pytest.raises(ReplayError, match=r"no \*-dr-lat_lon\.csv"):
        replay(ros_dir, tmp_path / "o1", data_dir=data_dir)


def test_missing_column_time_backwards_empty_topic(ros_dir, trial_log, tmp_path):
    _, _, data_dir = trial_log
    f = _topic(ros_dir, "algae_tracking-chlorophyll_sampling")
    good = f.read_text()
    df = pd.read_csv(f)
    df.drop(columns=["sample"]).to_csv(f, index=False)
    with pytest.raises(ReplayError, match=r"chlorophyll_sampling\.csv: missing column\(s\) sample"):
        replay(ros_dir, tmp_path / "o", data_dir=data_dir)
    df2 = df.copy()
    df2.loc[10, "Time"] = df2.loc[9, "Time"] - 5
    df2.to_csv(f, index=False)
    with pytest.raises(ReplayError, match=r"time goes backwards at line 12"):
        replay(ros_dir, tmp_path / "o", data_dir=data_dir)
    f.write_text(good.splitlines()[0] + "\n")
    with pytest.raises(ReplayError, match=r"topic is empty"):
        replay(ros_dir, tmp_path / "o", data_dir=data_dir)


def test_nan_samples_warn_with_counts(ros_dir, trial_log, tmp_path):
    _, _, data_dir = trial_log
    f = _topic(ros_dir, "algae_tracking-chlorophyll_sampling")
    df = pd.read_csv(f)
    df.loc[[5, 6, 7], "sample"] = np.nan
    df.to_csv(f, index=False)
    with pytest.warns(UserWarning, match=r"3 of 661 chlorophyll samples are NaN"):
        m = replay(ros_dir, tmp_path / "o", data_dir=data_dir)
    assert m["nan_samples"] == 3 and m["steps"] == 661


def test_cli_replay_and_export(trial_log, tmp_path):
    _, logdir, data_dir = trial_log
    runner = CliRunner()
    r = runner.invoke(app, ["export-rostopics", str(logdir), str(tmp_path / "ros")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["replay", str(tmp_path / "ros"), "-o", str(tmp_path / "rep"), "--data-dir", str(data_dir)])
    assert r.exit_code == 0, r.output
    assert "tracking error RMS (chl - delta_ref)" in r.output and (tmp_path / "rep" / "comparison.json").exists()
    assert "on board (recorded)  world" in r.output and "chlorophyll_sampling" in r.output  # the tables
    r = runner.invoke(app, ["replay", str(tmp_path / "nowhere"), "-o", str(tmp_path / "x")])
    assert r.exit_code == 2 and "no such log directory" in r.output


@pytest.mark.slow
def test_a_gradient_topic_cut_short_is_reported_and_not_carried_over(ros_dir, trial_log, tmp_path):
    _, _, data_dir = trial_log
    full = replay(ros_dir, tmp_path / "full", data_dir=data_dir)
    f = _topic(ros_dir, "algae_tracking-gradient")
    df = pd.read_csv(f)
    df.iloc[:26].to_csv(f, index=False)
    with pytest.warns(UserWarning, match=r"the gradient topic ends [0-9.]+ s before the last sample \(26 messages\)"):
        cut = replay(ros_dir, tmp_path / "cut", data_dir=data_dir)
    # only the samples the 26 messages cover are compared, and the report says so
    assert len(df) <= full["samples_with_onboard_gradient"] <= len(df) + 1  # + the ending step, 1 s after
    assert cut["samples_with_onboard_gradient"] <= 26 + 10
    # (no kernel: no GP) compared where the recomputed LSQ core tracks too: it engages on its own reading of the
    # chlorophyll (its plane's value), a few samples after the vehicle did or before it
    assert 0 < cut["onboard_vs_lsq"]["samples"] <= cut["samples_with_onboard_gradient"]
    assert cut["onboard_vs_lsq"]["samples"] < full["onboard_vs_lsq"]["samples"] / 2
    assert cut["topics"]["gradient"]["messages"] == 26 and full["topics"]["gradient"]["messages"] == len(df)
    with pytest.raises(ReplayError, match=r"gradient topic ends .* \(--strict\)"):
        replay(ros_dir, tmp_path / "strict", data_dir=data_dir, strict=True)


def test_replay_gives_back_the_samples_the_trial_recorded_and_names_both_truths(trial_log, tmp_path):
    """The vehicle's virtual sensor read the map with the paper's linear look-up (trial.sensor_interpolation):
    a replay of the exported topics reads it the same way at each sample's position and gives back every
    recorded sample (no sensor noise here) to 1e-9; and every gradient figure comes under both truths."""
    _, _, data_dir = trial_log
    cfg = load_config(ROOT / "configs" / "field_trial.toml", ["sensor.noise_std=0"])
    run = run_pipeline(cfg, tmp_path / "trial", data_dir=data_dir, kernel=LOW_RES_KERNEL, report=False)
    recorded = read_log(run.mission.logdir)
    export_rostopics(run.mission.logdir, tmp_path / "ros")
    sidecar = (tmp_path / "ros" / "replay.toml").read_text()
    assert 'sensor_interpolation = "linear"' in sidecar and 'sensor_track = "sample"' in sidecar
    kernel = tmp_path / "k.json"
    LOW_RES_KERNEL.save(kernel)
    m = replay(tmp_path / "ros", tmp_path / "out", kernel_path=kernel, data_dir=data_dir)
    replayed = read_log(tmp_path / "out" / "log")
    measured = recorded["chl_measured"].values
    ok = np.isfinite(measured)
    assert ok.sum() > 600 and len(replayed["chl_true"]) == len(measured)
    np.testing.assert_allclose(replayed["chl_true"].values[ok], measured[ok], rtol=0, atol=1e-9)
    # the same map read smoothly (the sidecar says how) gives other samples: the look-up matters
    side = tmp_path / "ros" / "replay.toml"
    side.write_text(sidecar.replace('sensor_interpolation = "linear"', 'sensor_interpolation = "smooth"'))
    replay(tmp_path / "ros", tmp_path / "smooth", kernel_path=kernel, data_dir=data_dir)
    off = np.abs(read_log(tmp_path / "smooth" / "log")["chl_true"].values[ok] - measured[ok])
    assert np.median(off) > 1e-3
    # both truths, for the gradient on board and for the project's own GP and LSQ re-estimates
    errors = m["gradient_errors"]
    assert set(errors) == {"onboard", "gp", "lsq"}
    for kind in errors:
        assert set(errors[kind]) == {"world", "paper"}
        for truth in ("world", "paper"):
            assert errors[kind][truth]["samples"] > 100 and 0.0 < errors[kind][truth]["median_rad"] < 1.5
    mine = compute_metrics(recorded)  # the on-board gradient replayed: the simulation's own figures, both truths
    assert errors["onboard"]["world"]["median_rad"] == pytest.approx(mine["gradient_median_rad"], rel=0.02)
    assert errors["onboard"]["paper"]["median_rad"] == pytest.approx(mine["gradient_paper_median_rad"], rel=0.02)
    assert m["gradient_paper_median_rad"] == pytest.approx(mine["gradient_paper_median_rad"], rel=0.02)
    assert m["onboard_vs_gp"]["median_rad"] < 0.01  # the on-board GP recomputed from the topics (0.004 rad)
    # a log from before the paper's truth was logged: its metrics have the world's truth, the export NaN columns
    import shutil

    import xarray as xr

    from bloomtrack.missionlog import export_log

    old = tmp_path / "old_log"
    shutil.copytree(run.mission.logdir, old)
    with xr.open_dataset(old / "trajectory.nc", decode_times=False) as ds:
        ds = ds.load()
    ds.drop_vars(["grad_paper_x", "grad_paper_y"]).to_netcdf(old / "trajectory.nc")
    m_old = compute_metrics(read_log(old))
    assert m_old["gradient_median_rad"] == mine["gradient_median_rad"] and np.isnan(m_old["gradient_paper_median_rad"])
    table = np.genfromtxt(export_log(old, tmp_path / "old.csv"), delimiter=",", names=True)
    assert np.all(np.isnan(table["grad_paper_x"])) and np.isfinite(table["grad_true_x"]).sum() > 600
