import numpy as np
import pytest
import xarray as xr

from bloomtrack.data import (
    CoverageError,
    DataFileNotFoundError,
    NoChlorophyllVariableError,
    UnitsError,
    open_chlorophyll,
    units_factor_to_mg_m3,
)


def test_model_file_loads_canonically(real_files):
    model, _ = real_files
    da = open_chlorophyll(model)
    assert da.dims == ("time", "lat", "lon")
    assert da.shape == (4, 46, 44)
    assert da.dtype == np.float64
    assert np.all(np.diff(da.lat) > 0) and np.all(np.diff(da.lon) > 0)
    assert 61.35 < float(da.lat.min()) < 61.37 and 62.10 < float(da.lat.max()) < 62.12
    assert 20.59 < float(da.lon.min()) < 20.61 and 21.78 < float(da.lon.max()) < 21.80
    nan_frac = np.isnan(da.values).mean(axis=(1, 2))
    assert np.allclose(nan_frac, 0.277, atol=0.01)
    assert da.attrs["units"] == "mg m-3"
    raw = xr.open_dataset(model)
    # the value at a named grid cell is what xarray reads straight from the file
    lat_i, lon_i = 20, 10
    direct = float(raw["chl"].isel(time=3, depth=0).sel(lat=raw.lat[lat_i], lon=raw.lon[lon_i]))
    ours = float(da.isel(time=3).sel(lat=float(raw.lat[lat_i]), lon=float(raw.lon[lon_i]), method="nearest"))
    assert ours == pytest.approx(direct, rel=1e-6)


def test_olci_file_loads_canonically(real_files):
    _, olci = real_files
    da = open_chlorophyll(olci)
    assert da.shape == (4, 280, 226)
    assert da.attrs["cmems_product_id"] == "OCEANCOLOUR_BAL_CHL_L3_NRT_OBSERVATIONS_009_049"
    assert da.attrs["grid_resolution"].strip() == "0.3 km"
    nan_frac = np.isnan(da.values).mean(axis=(1, 2))
    assert np.all((nan_frac > 0.235) & (nan_frac < 0.28)), nan_frac
    raw = xr.open_dataset(olci)
    direct = raw["CHL"].isel(time=3).values
    j, i = 140, 100
    assert np.isfinite(direct[j, i])
    lat_sorted = np.argsort(raw.lat.values)
    jj = int(np.flatnonzero(lat_sorted == j)[0])
    assert float(da.values[3, jj, i]) == pytest.approx(float(direct[j, i]), rel=1e-6)
    assert 0.02 < np.nanmin(da.values) and np.nanmax(da.values) < 110


def test_time_and_bbox_selection(real_files):
    model, olci = real_files
    day = open_chlorophyll(model, time="2021-04-17")  # model stamps 12:00, matched by calendar day
    assert day.sizes["time"] == 1
    span = open_chlorophyll(olci, time=("2021-04-14", "2021-04-16"))
    assert span.sizes["time"] == 3
    crop = open_chlorophyll(olci, bbox=(20.8, 61.4, 21.2, 61.6))
    assert float(crop.lon.min()) >= 20.8 and float(crop.lat.max()) <= 61.6


def test_coverage_errors_state_the_coverage(real_files):
    _, olci = real_files
    with pytest.raises(CoverageError, match=r"outside the coverage: lon 20\.59.*time 2021-04-14"):
        open_chlorophyll(olci, time="2022-01-01")
    with pytest.raises(CoverageError, match="bbox.*outside the coverage"):
        open_chlorophyll(olci, bbox=(10.0, 55.0, 11.0, 56.0))


def _write(path, var="chl", units="mg m-3", standard_name="mass_concentration_of_chlorophyll_a_in_sea_water"):
    attrs = {"units": units} if units is not None else {}
    if standard_name:
        attrs["standard_name"] = standard_name
    ds = xr.Dataset(
        {var: (("time", "lat", "lon"), np.ones((1, 3, 4)), attrs)},
        coords={"time": [np.datetime64("2021-04-17")], "lat": [61.0, 61.1, 61.2], "lon": [20.0, 20.1, 20.2, 20.3]},
    )
    ds.to_netcdf(path)
    return path


def test_missing_path_is_named(tmp_path):
    missing = tmp_path / "nope.nc"
    with pytest.raises(DataFileNotFoundError, match="nope.nc"):
        open_chlorophyll(missing)


def test_no_chlorophyll_variable_lists_what_was_found(tmp_path):
    path = _write(tmp_path / "temp.nc", var="thetao", standard_name="sea_water_potential_temperature")
    with pytest.raises(NoChlorophyllVariableError, match=r"temp\.nc.*thetao \(sea_water_potential_temperature\)"):
        open_chlorophyll(path)


def test_bad_units_are_named(tmp_path):
    path = _write(tmp_path / "units.nc", units="degC")
    with pytest.raises(UnitsError, match=r"units\.nc.*'degC'"):
        open_chlorophyll(path)
    with pytest.raises(UnitsError, match="no 'units'"):
        open_chlorophyll(_write(tmp_path / "nounits.nc", units=None))


def test_units_are_converted(tmp_path):
    da = open_chlorophyll(_write(tmp_path / "kg.nc", units="kg m-3"))
    assert np.allclose(da.values, 1e6)
    for text, factor in [
        ("mg m-3", 1),
        ("milligram m^-3", 1),
        ("mg/m3", 1),
        ("ug/L", 1),
        ("µg l-1", 1),
        ("g m-3", 1e3),
        ("mg/l", 1e3),
    ]:
        assert units_factor_to_mg_m3(text) == pytest.approx(factor), text


def test_fallback_to_known_name_without_standard_name(tmp_path):
    da = open_chlorophyll(_write(tmp_path / "plain.nc", var="CHL", standard_name=None))
    assert da.attrs["source_variable"] == "CHL"


def test_synthetic_scenario_is_reproducible_and_loads(tmp_path, synthetic_scenario):
    from bloomtrack.data.synthetic import generate
    from bloomtrack.field import Field

    again = generate(tmp_path, seed=7)
    a = open_chlorophyll(synthetic_scenario.l3_path)
    b = open_chlorophyll(again.l3_path)
    np.testing.assert_array_equal(a.values, b.values)
    other = open_chlorophyll(generate(tmp_path / "other", seed=8).l3_path)
    assert not np.array_equal(np.nan_to_num(a.values), np.nan_to_num(other.values))
    model = open_chlorophyll(synthetic_scenario.model_path)
    assert model.sizes["time"] == 4 and a.sizes["time"] == 4
    spacing_lat_m = float(np.median(np.diff(model.lat))) * 111_320
    assert 1_700 < spacing_lat_m < 2_000
    finite = a.values[np.isfinite(a.values)]
    assert 0.1 <= finite.min() and finite.max() <= 60
    assert np.isnan(a.values[:-1]).mean() > np.isnan(a.values[-1]).mean()  # clouds on the previous days
    field = Field.from_dataarray(a, day=synthetic_scenario.mission_day)
    fronts = field.front(7.45)
    assert fronts and fronts[0].length_m > 30_000
