"""Shared test fixtures: the real CMEMS data (../shared/data from the project root) and the synthetic scenario."""

from __future__ import annotations

from pathlib import Path

import pytest

from bloomtrack.gp.training import KernelFit

# What `bloomtrack train` finds on the low-res days before 17 April 2021 (see README); an input here.
LOW_RES_KERNEL = KernelFit(
    variance=54.009,
    lengthscales_m=(12_731.0, 12_156.0),
    lengthscales_deg=None,
    nll=3241.22,
    noise_std=1e-3,
    n_points_per_day=[1000, 1000, 1000],
)
# What `bloomtrack train` finds on the three 300 m OLCI days before 17 April 2021 (the mission's scale).
OLCI_KERNEL = KernelFit(
    variance=84.779,
    lengthscales_m=(1652.0, 1873.0),
    lengthscales_deg=None,
    nll=0.0,
    noise_std=1e-3,
    n_points_per_day=[1000, 1000, 1000],
)
# A kernel of the synthetic scenario's model days (variance and length scales of its 1.5-1.9 km grid).
SYNTHETIC_KERNEL = KernelFit(
    variance=186.7,
    lengthscales_m=(16_633.0, 10_697.0),
    lengthscales_deg=None,
    nll=0.0,
    noise_std=1e-3,
    n_points_per_day=[],
)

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
