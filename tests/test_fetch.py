import numpy as np
import pytest
import xarray as xr

from bloomtrack.data import fetch as fetch_mod
from bloomtrack.data.fetch import FetchError, SubsetRequest, fetch_subset

REQ = SubsetRequest(
    "cmems_obs_oc_bal_bgc_tur-spm-chl_nrt_l3-olci-300m_P1D",
    "CHL",
    (20.6, 61.35, 21.8, 62.1),
    "2021-04-14",
    "2021-04-17",
)


@pytest.fixture
def creds(monkeypatch):
    monkeypatch.setenv("COPERNICUSMARINE_SERVICE_USERNAME", "user")
    monkeypatch.setenv("COPERNICUSMARINE_SERVICE_PASSWORD", "secret")


def _good_download(**kw):
    ds = xr.Dataset(
        {
            "CHL": (
                ("time", "lat", "lon"),
                np.full((1, 2, 2), 3.0),
                {"units": "mg m-3", "standard_name": "mass_concentration_of_chlorophyll_a_in_sea_water"},
            )
        },
        coords={"time": [np.datetime64("2021-04-14")], "lat": [61.4, 61.5], "lon": [20.7, 20.8]},
    )
    ds.to_netcdf(f"{kw['output_directory']}/{kw['output_filename']}")


def test_no_credentials_fails_fast(tmp_path, monkeypatch):
    for v in fetch_mod.CREDENTIAL_ENV:
        monkeypatch.delenv(v, raising=False)
    called = []
    monkeypatch.setattr(fetch_mod, "_toolbox_subset", lambda **kw: called.append(kw))
    with pytest.raises(FetchError, match="copernicusmarine login"):
        fetch_subset(REQ, tmp_path, credentials_file=tmp_path / "none")
    assert not called and not any(tmp_path.iterdir())


def test_successful_download_is_renamed_into_the_cache(tmp_path, monkeypatch, creds):
    monkeypatch.setattr(fetch_mod, "_toolbox_subset", _good_download)
    path = fetch_subset(REQ, tmp_path)
    assert path.exists() and path.parent == tmp_path and path.name == REQ.filename()
    assert [p.name for p in tmp_path.iterdir()] == [path.name]
    # cached: no second download
    monkeypatch.setattr(fetch_mod, "_toolbox_subset", lambda **kw: pytest.fail("downloaded twice"))
    assert fetch_subset(REQ, tmp_path) == path


def test_interrupted_download_leaves_nothing(tmp_path, monkeypatch, creds):
    def half_then_fail(**kw):
        with open(f"{kw['output_directory']}/{kw['output_filename']}", "wb") as f:
            f.write(b"CDF\x01 partial")
        raise ConnectionError("network unreachable")

    monkeypatch.setattr(fetch_mod, "_toolbox_subset", half_then_fail)
    with pytest.raises(FetchError, match="network unreachable.*nothing was written"):
        fetch_subset(REQ, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_download_of_something_else_is_refused(tmp_path, monkeypatch, creds):
    def wrong(**kw):
        xr.Dataset({"thetao": (("time",), [1.0])}, coords={"time": [np.datetime64("2021-04-14")]}).to_netcdf(
            f"{kw['output_directory']}/{kw['output_filename']}"
        )

    monkeypatch.setattr(fetch_mod, "_toolbox_subset", wrong)
    with pytest.raises(Exception, match="no chlorophyll-a variable"):
        fetch_subset(REQ, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_bad_bbox(tmp_path, creds):
    with pytest.raises(FetchError, match="west < east"):
        fetch_subset(SubsetRequest("d", "CHL", (21.0, 61.0, 20.0, 62.0), "2021-04-14", "2021-04-15"), tmp_path)
    with pytest.raises(FetchError, match="four numbers"):
        fetch_mod.parse_bbox("1,2,3")
