"""A front that moves: the 17 April 2021 OLCI map advected at 0.2 m/s, the world's truth at each time,
and the tracker that knows the drift (samples in the drifting frame, the course crabbed against it)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bloomtrack.data.loader import open_chlorophyll
from bloomtrack.field import Field
from bloomtrack.metrics import compute_metrics
from bloomtrack.mission.config import MissionConfigError, load_config
from bloomtrack.mission.core import crab_course
from bloomtrack.mission.pipeline import run_pipeline
from bloomtrack.missionlog import read_log
from bloomtrack.moving import MovingWorld, drift_vector
from conftest import OLCI_KERNEL, REAL_DATA_DIR, central_difference_gradient, return_courses_checked

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def field(real_files):
    return Field.from_dataarray(open_chlorophyll(real_files[1]), day="2021-04-17")


def test_the_moving_world_is_the_map_translated(field):
    u, v = drift_vector(0.2, 270.0)
    assert (u, v) == pytest.approx((-0.2, 0.0), abs=1e-12)
    world = MovingWorld(field, (u, v))
    rng = np.random.default_rng(0)
    gx, gy = field.grid_xy()
    pts = np.column_stack([gx[::8, ::8].ravel(), gy[::8, ::8].ravel()])
    pts = pts[field.is_water(pts)]
    pts = pts[rng.choice(len(pts), 300, replace=False)] + rng.normal(0, 50, (300, 2))
    world.set_time(3600.0)
    shifted = pts - [u * 3600.0, v * 3600.0]
    water = field.is_water(pts)
    np.testing.assert_array_equal(world.value(pts)[water], field.value(shifted)[water])
    assert world.value_at(*pts[0]) == world.value(pts[0])
    # the exact gradient is the derivative of the moving value at that time
    fd = central_difference_gradient(world.value, pts, h_m=0.5)
    g = world.gradient(pts)
    ok = np.all(np.isfinite(fd) & np.isfinite(g), axis=1)
    assert ok.sum() > 150
    assert np.mean(np.abs(fd[ok] - g[ok]).max(axis=1) < 1e-3 * np.abs(g[ok]).max()) > 0.95
    # the front moved 720 m west: its points are on the level set of the moving field
    line = max(world.front(7.45), key=lambda f: len(f.xy))
    assert np.nanmedian(np.abs(world.value(line.xy) - 7.45)) < 0.01
    assert np.nanmax(world.distance_to_front(line.xy[::25], 7.45)) < 1.0
    base_line = max(field.front(7.45), key=lambda f: len(f.xy))
    np.testing.assert_allclose(line.xy, base_line.xy + [u * 3600.0, 0.0])
    # the truth of rows at their own times
    np.testing.assert_allclose(world.lagrangian(pts[:2], np.array([0.0, 10.0])), pts[:2] - [[0, 0], [u * 10, 0]])


def test_crab_course_makes_good_the_direction_relative_to_the_field():
    for dx, dy, drift in [(1.0, 0.0, (0.0, 0.3)), (0.0, 1.0, (-0.2, 0.0)), (1.0, 1.0, (0.5, -0.2))]:
        c = crab_course(dx, dy, 1.0, drift)
        rel = (math.cos(c) - drift[0], math.sin(c) - drift[1])
        assert rel[0] * dy - rel[1] * dx == pytest.approx(0.0, abs=1e-12)  # parallel to (dx, dy)
        assert rel[0] * dx + rel[1] * dy > 0  # and the same way
    assert crab_course(1.0, 0.0, 1.0, (0.0, 0.0)) == 0.0
    assert crab_course(1.0, 0.0, 1.0, (0.0, 2.0)) == 0.0  # a drift faster than the vehicle: no crab


def test_a_drifting_front_is_tracked_by_the_gp_that_knows_the_drift(real_files, tmp_path):
    base = ["limits.max_time_s=3600.0", "environment.field_drift_m_s=0.2", "environment.field_drift_bearing_deg=270.0"]
    know = ["estimator.field_drift_m_s=0.2", "estimator.field_drift_bearing_deg=270.0"]
    out = {}
    for name, ov in {"frozen": base, "aware": base + know}.items():
        cfg = load_config(ROOT / "configs" / "paper_mission.toml", ov)
        r = run_pipeline(cfg, tmp_path / name, data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, report=False)
        ds = read_log(r.mission.logdir)
        out[name] = compute_metrics(ds)
        # the log's truth is the moving field at each row's time
        world = MovingWorld(Field.from_dataarray(open_chlorophyll(real_files[1]), day="2021-04-17"), (-0.2, 0.0))
        k = np.arange(0, ds.sizes["obs"], 97)
        xy = np.column_stack([ds["x"].values[k], ds["y"].values[k]])
        truth = world.base.value(world.lagrangian(xy, ds["time"].values[k]))
        np.testing.assert_allclose(ds["chl_true"].values[k], truth, rtol=1e-12)
    assert out["aware"]["reached_front"] and out["frozen"]["reached_front"]
    # assuming a frozen field, the field's motion reads as gradient: the error is several times larger
    assert out["frozen"]["gradient_median_rad"] > 3 * out["aware"]["gradient_median_rad"]
    assert out["aware"]["gradient_median_rad"] < 0.03


def test_the_return_point_drifts_with_a_front_the_tracker_knows_moves(tmp_path):
    """control.return_band on the drifting front: the point to come back to is carried by the drift."""
    from bloomtrack.logschema import REASON
    from bloomtrack.missionlog import log_events

    moved = ["limits.max_time_s=3600.0", "environment.field_drift_m_s=0.2", "environment.field_drift_bearing_deg=270.0"]
    knows = ["estimator.field_drift_m_s=0.2", "estimator.field_drift_bearing_deg=270.0"]
    ret = ["control.return_band=0.002", "control.return_ahead_m=50.0"]  # tracking errors of 0.003 mg m-3 leave it
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", moved + knows + ret)
    r = run_pipeline(cfg, tmp_path, data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, report=False)
    ds = read_log(r.mission.logdir)
    assert compute_metrics(ds)["reached_front"]
    assert sum(e["code"] == REASON.return_to_front for e in log_events(ds)) >= 1
    assert return_courses_checked(ds, 7.45, 0.002, 50.0, drift_m_s=(-0.2, 0.0)) > 20


def unaware_then_aware(tmp_path: Path, moved: list[str], knows: list[str]) -> Path:
    """The paper's mission on a moving field (`moved`), by a GP assuming a frozen field and by one that knows
    the motion (`knows`): both reach the front; knowing it, the gradient error is at least 3x lower and under
    0.03 rad.  Returns the aware mission's log."""
    out = {}
    for name, ov in {"frozen": moved, "aware": [*moved, *knows]}.items():
        cfg = load_config(ROOT / "configs" / "paper_mission.toml", ov)
        r = run_pipeline(cfg, tmp_path / name, data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, report=False)
        out[name] = compute_metrics(read_log(r.mission.logdir))
    assert out["aware"]["reached_front"] and out["frozen"]["reached_front"]
    assert out["frozen"]["gradient_median_rad"] > 3 * out["aware"]["gradient_median_rad"]
    assert out["aware"]["gradient_median_rad"] < 0.03
    return r.mission.logdir


def test_a_tidal_front_is_tracked_by_the_gp_that_knows_the_tide(tmp_path):
    """The map moved by an M2 tide of 0.3 m/s east-west; the tracker given the same tide (a tide prediction)
    puts its samples where the water now is, so the reversing motion stops reading as gradient."""
    from bloomtrack.moving import TidalDrift, steady_and_tidal_drift

    tide = ["limits.max_time_s=3600.0", "environment.field_tide_m_s=0.3", "environment.field_tide_bearing_deg=270.0"]
    unaware_then_aware(tmp_path, tide, ["estimator.field_tide_m_s=0.3", "estimator.field_tide_bearing_deg=270.0"])
    # the core's per-step drift is the world's: displacement and velocity in plain floats
    d = steady_and_tidal_drift(0.1, 90.0, 0.3, 270.0, 44_714.0, 20.0)
    for t in (0.0, 1234.5, 30_000.0):
        dx, dy, u, v = d.at(t)
        np.testing.assert_allclose([dx, dy], d.displacement(t), atol=1e-9)
        h = 0.5
        np.testing.assert_allclose([u, v], (d.displacement(t + h) - d.displacement(t - h)) / (2 * h), atol=1e-7)
    assert isinstance(steady_and_tidal_drift(0, 0, 0.3, 270.0, 44_714.0, 0.0), TidalDrift)
    assert steady_and_tidal_drift(0, 0, 0, 0, 44_714.0, 0.0) is None


def test_a_drifting_field_trial_is_refused(tmp_path):
    cfg = load_config(ROOT / "configs" / "field_trial.toml", ["environment.field_drift_m_s=0.1"])
    from bloomtrack.mission.pipeline import load_world

    with pytest.raises(MissionConfigError, match="field_drift_m_s"):
        load_world(cfg, REAL_DATA_DIR)


# ------------------------------------------------------------------------------ tides and CMEMS physics currents
def test_tidal_and_series_drifts_integrate_their_currents():
    from bloomtrack.moving import CurrentSeriesDrift, SumDrift, TidalDrift

    tide = TidalDrift(0.3, 45.0, period_s=44_714.0, phase_deg=30.0)
    t = np.linspace(0.0, 90_000.0, 901)
    d = tide.displacement(t)
    np.testing.assert_allclose(d[0], [0.0, 0.0], atol=1e-12)
    speed = 0.3 * np.cos(2 * np.pi * t / 44_714.0 + np.deg2rad(30.0))  # towards 045: east and north alike
    h = 1.0
    vel = (tide.displacement(t + h) - tide.displacement(t - h)) / (2 * h)
    np.testing.assert_allclose(vel, np.column_stack([speed, speed]) / np.sqrt(2.0), atol=1e-9)
    # hourly model output: constant east, a ramp north; linear between the times, held beyond them
    ts = np.arange(0.0, 86_400.0 + 1, 3600.0) - 1800.0  # half-hourly stamps, as CMEMS hourly means
    series = CurrentSeriesDrift(ts, np.full(ts.size, 0.2), 1e-5 * ts)
    tq = np.array([0.0, 100.0, 5000.0, 40_000.0, 90_000.0])
    got = series.displacement(tq)
    np.testing.assert_allclose(got[:, 0], 0.2 * tq, rtol=1e-12, atol=1e-9)
    held = np.minimum(tq, ts[-1])
    expect_y = 1e-5 * held**2 / 2 + 1e-5 * ts[-1] * (tq - held)  # the ramp's integral, then its last value
    np.testing.assert_allclose(got[:, 1], expect_y, rtol=1e-12, atol=1e-9)
    both = SumDrift((tide, series)).displacement(tq)
    np.testing.assert_allclose(both, tide.displacement(tq) + got, rtol=1e-12)


def _physics_file(path: Path, u_top=0.2, v_amp=0.1, standard_names=True, units="m s-1") -> Path:
    """A CMEMS-physics-like NetCDF around Pori: hourly means on 17 April 2021, two depths, a land corner."""
    import xarray as xr

    times = np.datetime64("2021-04-17T00:30") + np.arange(24) * np.timedelta64(1, "h")
    lat, lon = np.arange(61.3, 62.11, 0.05), np.arange(20.5, 21.81, 0.05)
    hours = np.arange(24) + 0.5
    u = np.empty((24, 2, lat.size, lon.size))
    v = np.empty_like(u)
    u[:, 0], u[:, 1] = u_top, -1.0  # the surface layer, and a deep one that must not be used
    v[:, 0] = (v_amp * np.cos(2 * np.pi * hours / 12.42))[:, None, None]
    v[:, 1] = 1.0
    u[:, :, -3:, -3:] = v[:, :, -3:, -3:] = np.nan  # land
    names = {"standard_name": "eastward_sea_water_velocity"} if standard_names else {}
    ds = xr.Dataset(
        {
            "u_surf": (("time", "depth", "latitude", "longitude"), u, {**names, "units": units}),
            "v_surf": (
                ("time", "depth", "latitude", "longitude"),
                v,
                {"standard_name": "northward_sea_water_velocity", "units": units},
            ),  # fmt: skip
        },
        coords={"time": times, "depth": [0.5, 20.0], "latitude": lat, "longitude": lon},
    )
    ds.to_netcdf(path)
    return path


def test_a_cmems_physics_file_moves_the_front(real_files, tmp_path):
    from bloomtrack.mission.pipeline import field_drift, load_world

    path = _physics_file(tmp_path / "cmems_phy.nc")
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", [f'environment.field_current_file="{path}"'])
    drift = field_drift(cfg, REAL_DATA_DIR)
    t = np.array([0.0, 1800.0, 7200.0, 43_200.0])
    d = drift.displacement(t)
    # the surface layer's current (not the deep one), found by standard_name under other variable names
    np.testing.assert_allclose(d[:, 0], 0.2 * t, rtol=1e-9, atol=1e-9)
    hours = np.arange(24) + 0.5
    v_knots = 0.1 * np.cos(2 * np.pi * hours / 12.42)
    fine = np.linspace(0, 43_200.0, 43_201)
    v_fine = np.interp(fine, hours * 3600.0, v_knots)
    assert d[-1, 1] == pytest.approx(np.trapezoid(v_fine, fine), rel=1e-6)
    world = load_world(cfg, REAL_DATA_DIR)
    world.set_time(7200.0)
    pts = np.column_stack([np.linspace(-16_000, -9_000, 50), np.linspace(-3_000, 2_000, 50)])
    water = world.base.is_water(pts)
    np.testing.assert_array_equal(world.value(pts)[water], world.base.value(pts - d[2])[water])
    fd = central_difference_gradient(world.value, pts, h_m=0.5)
    g = world.gradient(pts)
    ok = np.all(np.isfinite(fd) & np.isfinite(g), axis=1)
    assert ok.sum() > 20 and np.mean(np.abs(fd[ok] - g[ok]).max(axis=1) < 1e-3 * np.abs(g[ok]).max()) > 0.95
    # a mission on it flies, its truth the moving field at each row's time
    short = cfg.set({"limits.max_time_s": 600.0})
    r = run_pipeline(short, tmp_path / "m", data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, report=False)
    ds = read_log(r.mission.logdir)
    xy = np.column_stack([ds["x"].values, ds["y"].values])
    np.testing.assert_allclose(ds["chl_true"].values, world.base.value(world.lagrangian(xy, ds["time"].values)))


@pytest.mark.slow
def test_the_tracker_given_the_current_forecast_tracks_the_moving_front(real_files, tmp_path):
    """The front moved by a physics file's current; the tracker given the same file as its forecast
    (estimator.field_current_file) samples in the water's frame: the gradient error is the frozen map's
    again.  Its replay reads the forecast too and reproduces every decision."""
    from bloomtrack.analysis.replay import replay

    path = _physics_file(tmp_path / "cmems_phy.nc", u_top=-0.2, v_amp=0.2)
    moved = ["limits.max_time_s=3600.0", f'environment.field_current_file="{path}"']
    logdir = unaware_then_aware(tmp_path, moved, [f'estimator.field_current_file="{path}"'])
    own = replay(logdir, tmp_path / "replay", data_dir=REAL_DATA_DIR)
    assert own["decisions_reproduced"]


def test_bad_current_files_are_named(real_files, tmp_path):
    from bloomtrack.data.loader import DataError
    from bloomtrack.mission.pipeline import field_drift

    def drift_of(path):
        cfg = load_config(ROOT / "configs" / "paper_mission.toml", [f'environment.field_current_file="{path}"'])
        return field_drift(cfg, REAL_DATA_DIR)

    nameless = _physics_file(tmp_path / "nameless.nc", standard_names=False)
    with pytest.raises(DataError, match=r"nameless\.nc: no variable with standard_name eastward_sea_water_velocity"):
        drift_of(nameless)
    knots = _physics_file(tmp_path / "knots.nc", units="knots")
    with pytest.raises(DataError, match=r"knots\.nc: variable 'u_surf' has units 'knots'; expected a speed"):
        drift_of(knots)
    with pytest.raises(DataError, match="no such current file"):
        drift_of(tmp_path / "none.nc")
    path = _physics_file(tmp_path / "ok.nc")
    far = load_config(
        ROOT / "configs" / "paper_mission.toml",
        [f'environment.field_current_file="{path}"', "start.lon=25.0", "start.lat=65.0"],
    )
    with pytest.raises(DataError, match=r"ok\.nc: no grid cell within 10000 m of lon 25, lat 65"):
        field_drift(far, REAL_DATA_DIR)
    other_day = load_config(
        ROOT / "configs" / "paper_mission.toml", [f'environment.field_current_file="{path}"', 'data.day="2021-04-20"']
    )
    with pytest.raises(DataError, match="expected times on the mission day 2021-04-20"):
        field_drift(other_day, REAL_DATA_DIR)


# ------------------------------------------------------------------------------ a field that changes between images
@pytest.fixture(scope="module")
def olci_16_17(real_files):
    da = open_chlorophyll(real_files[1])
    f16 = Field.from_dataarray(da, day="2021-04-16")
    return f16, Field.from_dataarray(da, day="2021-04-17", frame=f16.frame)


def test_the_image_series_world_is_linear_in_time_between_the_images(olci_16_17):
    from bloomtrack.moving import ImageSeriesWorld

    f16, f17 = olci_16_17
    world = ImageSeriesWorld([f16, f17], [0.0, 86_400.0], front_step_s=900.0)
    rng = np.random.default_rng(1)
    gx, gy = f16.grid_xy()
    pts = np.column_stack([gx[::6, ::6].ravel(), gy[::6, ::6].ravel()])
    pts = pts[np.isfinite(f16.value(pts)) & np.isfinite(f17.value(pts))]
    pts = pts[rng.choice(len(pts), 300, replace=False)] + rng.normal(0, 40, (300, 2))
    pts = pts[np.isfinite(f16.value(pts)) & np.isfinite(f17.value(pts))]
    for t, w in [(-3600.0, 0.0), (0.0, 0.0), (21_600.0, 0.25), (86_400.0, 1.0), (90_000.0, 1.0)]:
        world.set_time(t)
        np.testing.assert_allclose(world.value(pts), (1 - w) * f16.value(pts) + w * f17.value(pts), rtol=1e-12)
    world.set_time(30_000.0)
    assert world.value_at(*pts[3]) == pytest.approx(world.value(pts[3]), rel=1e-12)
    # the gradient is the exact derivative of the blended value
    fd = central_difference_gradient(world.value, pts, h_m=0.5)
    g = world.gradient(pts)
    ok = np.all(np.isfinite(fd) & np.isfinite(g), axis=1)
    assert ok.sum() > 150
    assert np.mean(np.abs(fd[ok] - g[ok]).max(axis=1) < 1e-3 * np.abs(g[ok]).max()) > 0.95
    # rows at their own times: the truth of each is the world's at that time
    times = np.linspace(0.0, 40_000.0, len(pts))
    got = world.gradient_at_times(pts, times)
    for k in (0, 77, len(pts) - 1):
        world.set_time(times[k])
        np.testing.assert_allclose(got[k], world.gradient(pts[k]), rtol=1e-12)
    # the front of the blend: on its level set; between two front steps the signed distances are interpolated
    world.set_time(9_000.0)  # a front step: the blend's own distance
    line = max(world.front(7.45), key=lambda f: len(f.xy))
    assert np.nanmedian(np.abs(world.value(line.xy) - 7.45)) < 1e-6
    near = line.xy[::20] + rng.normal(0, 200, (len(line.xy[::20]), 2))
    blend = world.field_at(9_000.0)
    np.testing.assert_allclose(world.distance_to_front(near, 7.45), blend.distance_to_front(near, 7.45))
    fine = ImageSeriesWorld([f16, f17], [0.0, 86_400.0], front_step_s=60.0)  # 9 420 s is one of its steps
    coarse = world.distance_to_front_at_times(near, np.full(len(near), 9_420.0), 7.45)
    exact = fine.distance_to_front_at_times(near, np.full(len(near), 9_420.0), 7.45)
    # m, against a front that moves 3.5 m (median; p95 18 m) in a front step of 900 s
    assert np.median(np.abs(coarse - exact)) < 0.1
    assert np.percentile(np.abs(coarse - exact), 95) < 2.0
    with pytest.raises(ValueError, match="ascending"):
        ImageSeriesWorld([f16, f17], [0.0, 0.0])


def test_a_mission_on_the_interpolated_images(real_files, tmp_path):
    from bloomtrack.moving import ImageSeriesWorld

    ov = ["data.day=2021-04-16", "data.days_before=2", "limits.max_time_s=6600.0", "plan.seek=bearing",
          "environment.field_images=interpolated", "environment.field_start_h=6.0"]  # fmt: skip
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", ov)
    assert cfg.data.day == "2021-04-16"  # a bare TOML date in --set is the day's ISO text
    r = run_pipeline(cfg, tmp_path / "m", data_dir=REAL_DATA_DIR, kernel=OLCI_KERNEL, report=False)
    ds = read_log(r.mission.logdir)
    m = compute_metrics(ds)
    assert m["reached_front"] and m["tracking_rms_settled"] < 0.01
    # the log's truth is the blend of the 16th and the 17th at each row's time (06:00 + t)
    da = open_chlorophyll(real_files[1])
    f16 = Field.from_dataarray(da, day="2021-04-16")
    f17 = Field.from_dataarray(da, day="2021-04-17", frame=f16.frame)
    k = np.arange(0, ds.sizes["obs"], 97)
    xy = np.column_stack([ds["x"].values[k], ds["y"].values[k]])
    w = (6 * 3600.0 + ds["time"].values[k]) / 86_400.0
    np.testing.assert_allclose(ds["chl_true"].values[k], (1 - w) * f16.value(xy) + w * f17.value(xy), rtol=1e-12)
    assert json.loads(ds.attrs["meta"])["config"]["environment"]["field_images"] == "interpolated"
    from bloomtrack.mission.pipeline import load_world

    world = load_world(cfg, REAL_DATA_DIR)
    assert isinstance(world, ImageSeriesWorld)
    np.testing.assert_allclose(world.t_s, np.array([-2, -1, 0, 1]) * 86_400.0 - 6 * 3600.0)
    # the report draws the front at the mission's end too: the blend at its last time
    from bloomtrack.mission.config import from_log_dict
    from bloomtrack.mission.report import front_at_end

    end = front_at_end(from_log_dict(json.loads(ds.attrs["meta"])["config"]), REAL_DATA_DIR, ds, 7.45)
    world.set_time(float(ds["time"].values[-1]))
    expect = [line.lonlat for line in world.front(7.45)]
    assert len(end) == len(expect) and all(np.array_equal(a, b) for a, b in zip(end, expect))
    assert sum(map(len, end)) != sum(len(line.lonlat) for line in f16.front(7.45))
    assert front_at_end(load_config(ROOT / "configs" / "paper_mission.toml"), REAL_DATA_DIR, ds, 7.45) is None
    # a mission after the file's last image is that image, frozen, and says so
    late = load_config(ROOT / "configs" / "paper_mission.toml", ["environment.field_images=interpolated"])
    with pytest.warns(UserWarning, match="last image .* is not after the mission start"):
        load_world(late, REAL_DATA_DIR)
    trial = load_config(ROOT / "configs" / "field_trial.toml", ["environment.field_images=interpolated"])
    with pytest.raises(MissionConfigError, match="field_images"):
        load_world(trial, REAL_DATA_DIR)


def test_every_world_answers_the_whole_world_protocol(olci_16_17):
    """field.Field, trial.ScaledMapWorld, moving.MovingWorld and moving.ImageSeriesWorld each answer everything
    world.World asks (a driver asks no hasattr): what they are (field_trial, changes_in_time, drifts), their base
    and source map, copy and set_time, and the truth of rows at their own times, which for a frozen world is the
    frozen answer and for a drifting one the base's at the row's water position."""
    from bloomtrack.moving import ImageSeriesWorld
    from bloomtrack.trial import ScaledMapWorld
    from bloomtrack.world import World

    f16, f17 = olci_16_17
    trial = ScaledMapWorld(f17, 100.0, (21.0, 61.55), (18.3, 59.3), (18.31, 59.31))
    moving = MovingWorld(f17, (0.1, 0.0))
    series = ImageSeriesWorld([f16, f17], [0.0, 86_400.0])
    kinds = {f17: (False, False, False), trial: (True, False, False), moving: (False, True, True),
             series: (False, True, False)}  # fmt: skip
    pts = np.array([[0.0, 0.0], [500.0, -300.0]])
    t = np.array([0.0, 3600.0])
    for world, (field_trial, changes, drifts) in kinds.items():
        assert isinstance(world, World), type(world)
        assert (world.field_trial, world.changes_in_time, world.drifts) == (field_trial, changes, drifts)
        assert (world.copy() is world) == (not changes)  # a frozen world is its own view
        world.set_time(0.0)
        assert world.value_at_times(pts, t).shape == (2,) and world.gradient_at_times(pts, t).shape == (2, 2)
        assert world.distance_to_front_at_times(pts, t, 7.45).shape == (2,)
        if not changes:
            np.testing.assert_array_equal(world.value_at_times(pts, t), world.value(pts))
            np.testing.assert_array_equal(world.lagrangian(pts, t), pts)
    assert trial.source_map is f17 and trial.base is trial and f17.source_map is f17.base is f17
    assert moving.base is f17 and moving.source_map is f17 and series.base is series
    np.testing.assert_allclose(moving.lagrangian(pts, t), pts - [[0.0, 0.0], [360.0, 0.0]])
    np.testing.assert_array_equal(moving.value_at_times(pts, t), f17.value(pts - [[0.0, 0.0], [360.0, 0.0]]))
