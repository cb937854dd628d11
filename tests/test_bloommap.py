"""The bloom map: the prior conditioned on samples gets closer to the truth near the track, keeps the prior far
from it, and is written as CF NetCDF another reader opens (netCDF4)."""

from __future__ import annotations

import re

import netCDF4
import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from bloomtrack.bloommap import BloomMapper, track_bounds
from bloomtrack.cli import app
from bloomtrack.field import Field
from bloomtrack.gp.kernels import Matern
from conftest import OLCI_FILE, REAL_DATA_DIR, ROOT

LON = np.linspace(20.0, 20.4, 41)
LAT = np.linspace(61.0, 61.2, 41)


def _field(values: np.ndarray) -> Field:
    return Field(xr.DataArray(values, coords={"lat": LAT, "lon": LON}, dims=("lat", "lon")))


def _scene():
    """A prior of 5 mg m-3 everywhere, a truth with a 3 mg m-3 bump on the middle of the map, land in a corner."""
    lon2, lat2 = np.meshgrid(LON, LAT)
    bump = 3.0 * np.exp(-(((lon2 - 20.2) / 0.05) ** 2 + ((lat2 - 61.1) / 0.025) ** 2))
    truth = 5.0 + bump
    truth[:5, :5] = np.nan  # land: NaN on every day
    prior = np.full_like(truth, 5.0)
    prior[:5, :5] = np.nan
    return _field(prior), _field(truth)


def test_samples_pull_the_prior_to_the_truth_near_the_track_and_nowhere_else():
    prior, truth = _scene()
    kernel = Matern(4.0, (2000.0, 2000.0))
    track_lon = np.linspace(20.1, 20.3, 3000)
    track_lat = np.full_like(track_lon, 61.1)
    chl = truth.value_lonlat(track_lon, track_lat) + np.random.default_rng(0).normal(0, 0.01, track_lon.size)
    mapper = BloomMapper(prior, kernel, 0.01, (20.0, 20.4, 61.0, 61.2), spacing_m=200.0, land=truth)
    assert mapper.add(track_lon, track_lat, chl) == track_lon.size
    assert mapper.add([25.0, np.nan], [61.1, 61.1], [1.0, 2.0]) == 0  # off the map, and no position: skipped
    bmap = mapper.update()
    lon2, lat2 = np.meshgrid(bmap.lon, bmap.lat)
    true = truth.value_lonlat(lon2.ravel(), lat2.ravel()).reshape(lon2.shape)
    on_track = (np.abs(lat2 - 61.1) < 0.004) & (lon2 > 20.12) & (lon2 < 20.28)
    err_post = np.abs(bmap.mean - true)[on_track]
    err_prior = np.abs(bmap.prior - true)[on_track]
    assert np.nanmax(err_post) < 0.3 < np.nanmax(err_prior)  # the bump is learnt where the vehicle went
    assert np.nanmax(bmap.std[on_track]) < 0.5 * np.sqrt(kernel.variance)
    far = lat2 < 61.02
    assert np.allclose(bmap.mean[far & np.isfinite(bmap.mean)], 5.0, atol=0.05)  # far away: the prior
    assert np.isnan(bmap.mean[0, 0]) and np.isnan(bmap.std[0, 0])  # land stays land
    assert bmap.n_samples == track_lon.size and 0 < bmap.n_cells_sampled < 100


def test_a_drifting_field_moves_the_samples_and_the_prior_with_it():
    prior, truth = _scene()
    kernel = Matern(4.0, (2000.0, 2000.0))
    shift = (0.0, 2000.0)  # the water has moved 2 km north since the prior's images and the samples
    mapper = BloomMapper(prior, kernel, 0.01, (20.0, 20.4, 61.0, 61.2), spacing_m=200.0, prior_shift_m=shift)
    lon, lat = np.full(200, 20.2), np.linspace(61.05, 61.07, 200)
    mapper.add(lon, lat, truth.value_lonlat(lon, lat), shift_m=np.tile(shift, (200, 1)))
    bmap = mapper.update(with_std=False)
    row = np.argmin(np.abs(bmap.lat - 61.06 - 2000.0 / 111_300.0))
    col = np.argmin(np.abs(bmap.lon - 20.2))
    expected = float(truth.value_lonlat(np.array([20.2]), np.array([61.06]))[0])
    assert bmap.mean[row, col] == pytest.approx(
        expected, abs=0.1
    )  # the sample's value, 2 km north of where it was read


def test_bad_bounds_and_spacing_are_refused():
    prior, _ = _scene()
    with pytest.raises(ValueError, match="spacing_m"):
        BloomMapper(prior, Matern(1.0, (1e3, 1e3)), 0.01, (20.0, 20.4, 61.0, 61.2), spacing_m=0.0)
    with pytest.raises(ValueError, match="lon_min < lon_max"):
        BloomMapper(prior, Matern(1.0, (1e3, 1e3)), 0.01, (20.4, 20.0, 61.0, 61.2))
    with pytest.raises(ValueError, match="finite position"):
        track_bounds([np.nan], [np.nan], 100.0, prior.frame)


def test_a_paper_mission_s_bloom_map_beats_the_prior_and_opens_in_netcdf4(tmp_path):
    """The paper mission's first two hours on the 300 m map: the CLI writes bloom_map.nc (CF, read back by the
    netCDF4 library, not xarray) and its posterior is nearer the mission day's image than the prior alone."""
    assert OLCI_FILE.exists()
    runner = CliRunner()
    out = tmp_path / "run"
    r = runner.invoke(
        app,
        [
            "mission", str(ROOT / "configs" / "paper_mission.toml"), "-o", str(out), "--data-dir", str(REAL_DATA_DIR),
            "--set", "limits.max_time_s=7200", "--set", "data.kernel=pori_2021-04-17_olci300m",
        ],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    report = (out / "report.md").read_text()  # the mission's report writes and draws it too
    assert (out / "bloom_map.nc").exists() and "![bloom map](bloom_map.png)" in report
    assert re.search(r"Bloom map .*7201 samples.* track [\d.]+ mg m-3, the prior alone [\d.]+ mg m-3", report), report
    r = runner.invoke(app, ["bloom-map", str(out / "log"), "--data-dir", str(REAL_DATA_DIR)])
    assert r.exit_code == 0, r.output
    m = re.search(r"posterior ([\d.]+), prior alone ([\d.]+) mg m-3", r.output)
    assert m, r.output
    posterior, prior = float(m[1]), float(m[2])
    assert posterior < 0.9 * prior, r.output
    with netCDF4.Dataset(out / "bloom_map.nc") as nc:
        assert nc.Conventions == "CF-1.8"
        assert nc["chl_posterior"].units == "mg m-3"
        assert nc["chl_posterior"].standard_name == "mass_concentration_of_chlorophyll_a_in_sea_water"
        assert nc["lat"].units == "degrees_north" and nc["lon"].units == "degrees_east"
        assert nc.n_samples == 7201
        post, std = nc["chl_posterior"][:], nc["chl_posterior_std"][:]
        assert post.shape == (nc.dimensions["lat"].size, nc.dimensions["lon"].size)
        assert 0 < float(std.min()) < float(std.max()) <= np.sqrt(84.8) + 1e-6  # knows where it has been


def test_a_field_trial_s_bloom_map_lies_on_the_map_where_its_virtual_bloom_is(tmp_path):
    """A field trial (configs/field_trial.toml: the map shrunk 100 times, placed at sea): its bloom map is built
    on the map, each sample where the virtual sensor read it (the trial's coordinate chain), with the log's kernel
    scaled back to the map's metres; the samples' map positions hold the values the sensor read there, and the
    posterior is nearer the mission day's map than the prior alone."""
    from bloomtrack.mission.bloom import mapper_for_log, write_bloom_map
    from bloomtrack.missionlog import log_meta, read_log

    runner = CliRunner()
    out = tmp_path / "trial"
    r = runner.invoke(
        app,
        [
            "mission", str(ROOT / "configs" / "field_trial.toml"), "-o", str(out), "--data-dir", str(REAL_DATA_DIR),
            "--set", "data.kernel=pori_2021-04-17_olci300m",  # no training
        ],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    report = (out / "report.md").read_text()
    assert (out / "bloom_map.nc").exists() and "![bloom map](bloom_map.png)" in report, report
    mapper, ds, truth, lon, lat = mapper_for_log(out / "log", REAL_DATA_DIR)
    # on the map: the sample positions read the map as the virtual sensor did (the log's true chlorophyll there)
    np.testing.assert_allclose(truth.value_lonlat(lon, lat), ds["chl_true"].values, rtol=1e-9, atol=1e-9)
    (w, e), (s, n) = (float(lon.min()), float(lon.max())), (float(lat.min()), float(lat.max()))
    assert 20.6 < w < e < 21.8 and 61.35 < s < n < 62.1  # the 17 April map's box, not the trial's sea area
    logged = log_meta(read_log(out / "log"))["kernel"]["lengthscales_m"]
    assert max(mapper.kernel.lengthscales) > 50 * max(logged)  # the trial's kernel, back at the map's scale
    w = write_bloom_map(out / "log", tmp_path / "again.nc", REAL_DATA_DIR)
    assert w.bloom_map.n_samples == int(np.isfinite(ds["chl_measured"].values).sum())
    assert w.error.n_cells > 0 and w.error.rms_posterior < w.error.rms_prior, w.error
