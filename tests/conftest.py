"""Shared test fixtures: the real CMEMS data (../shared/data from the project root) and the synthetic scenario."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bloomtrack.gp.training import KernelFit

ROOT = Path(__file__).resolve().parents[1]
# What `bloomtrack train` finds on the days before 17 April 2021 (configs/kernels, shared with the
# benchmarks): the three low-res model days, and the three 300 m OLCI days (the mission's scale).
LOW_RES_KERNEL = KernelFit.load(ROOT / "configs" / "kernels" / "pori_2021-04-17_model.json")
OLCI_KERNEL = KernelFit.load(ROOT / "configs" / "kernels" / "pori_2021-04-17_olci300m.json")
# A kernel of the synthetic scenario's model days (variance and length scales of its 1.5-1.9 km grid).
SYNTHETIC_KERNEL = KernelFit(
    variance=186.7,
    lengthscales_m=(16_633.0, 10_697.0),
    lengthscales_deg=None,
    nll=0.0,
    noise_std=1e-3,
    n_points_per_day=[],
)


def central_difference_gradient(value, pts: np.ndarray, h_m: float) -> np.ndarray:
    """(n, 2) east/north central differences of value(points) at pts, step h_m: the check on exact gradients."""
    dx, dy = np.array([h_m, 0.0]), np.array([0.0, h_m])
    return np.stack(
        [(value(pts + dx) - value(pts - dx)) / (2 * h_m), (value(pts + dy) - value(pts - dy)) / (2 * h_m)], axis=-1
    )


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
