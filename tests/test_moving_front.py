"""A front that moves: the 17 April 2021 OLCI map advected at 0.2 m/s, the world's truth at each time,
and the tracker that knows the drift (samples in the drifting frame, the course crabbed against it)."""

from __future__ import annotations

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
from conftest import OLCI_KERNEL, REAL_DATA_DIR, central_difference_gradient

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


def test_a_drifting_field_trial_is_refused(tmp_path):
    cfg = load_config(ROOT / "configs" / "field_trial.toml", ["environment.field_drift_m_s=0.1"])
    from bloomtrack.mission.pipeline import load_world

    with pytest.raises(MissionConfigError, match="field_drift_m_s"):
        load_world(cfg, REAL_DATA_DIR)
