"""Shared test fixtures: the real CMEMS data (../shared/data from the project root) and the synthetic scenario."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REAL_DATA_DIR = ROOT.parent / "shared" / "data" / "cmems_pori_2021-04"
MODEL_FILE = REAL_DATA_DIR / "finland_forecast_14_04_17_04.nc"
OLCI_FILE = REAL_DATA_DIR / "finland_ocean_color_14_04_17_04.nc"


@pytest.fixture(scope="session")
def real_files():
    if not (MODEL_FILE.exists() and OLCI_FILE.exists()):
        pytest.skip(
            f"real CMEMS test data not found in {REAL_DATA_DIR} (it lives in ../shared/data beside the project)"
        )
    return MODEL_FILE, OLCI_FILE


@pytest.fixture(scope="session")
def synthetic_scenario(tmp_path_factory):
    from bloomtrack.data.synthetic import generate

    return generate(tmp_path_factory.mktemp("synthetic"), seed=7)
