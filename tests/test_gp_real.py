"""The GP engine on the paper's real CMEMS data (shipped with bloomtrack: bloomtrack.examples)."""

import numpy as np
import pytest
from typer.testing import CliRunner

from bloomtrack.cli import app
from bloomtrack.data import day_slice, open_chlorophyll
from bloomtrack.geo import LocalFrame
from bloomtrack.gp import train_kernel, training_days
from bloomtrack.gp.reconstruction import reconstruct_day

# Open sea west of the archipelago; the coast east of 21.2 E is a maze of islands and cloud edges
# whose cells (retrievals as low as 0.03 mg m-3 beside 30 mg m-3) dominate a mean of relative errors.
OFFSHORE_BBOX = (20.6, 61.35, 21.2, 62.1)


@pytest.fixture(scope="module")
def low_res_fit(real_files):
    model, _ = real_files
    da = open_chlorophyll(model)
    days, frame, _ = training_days(da, "2021-04-17", days_before=3, n_points=1000, seed=0)
    return train_kernel(days, 1e-3, n_starts=4, seed=0, workers=2, frame=frame)


@pytest.mark.slow
def test_training_on_low_res_finishes_every_start(low_res_fit):
    fit = low_res_fit
    assert len(fit.starts) == 4
    assert all(s.success for s in fit.starts), [s.message for s in fit.starts]
    assert fit.nll == min(s.nll for s in fit.starts)
    assert np.isfinite(fit.nll)
    # length scales of kilometres to tens of kilometres, as the model's smooth fields have
    assert all(2_000 < length < 60_000 for length in fit.lengthscales_m)
    assert fit.lengthscales_deg is not None and 0.02 < fit.lengthscales_deg[0] < 1.0


@pytest.mark.slow
def test_reconstruction_of_17_april_with_the_low_res_kernel(low_res_fit, real_files):
    _, olci = real_files
    whole = day_slice(open_chlorophyll(olci), "2021-04-17")
    frame = LocalFrame.centred_on(
        float(whole.lon.min()), float(whole.lon.max()), float(whole.lat.min()), float(whole.lat.max())
    )
    rec = reconstruct_day(whole, low_res_fit.kernel, frame, fraction=0.1, noise_std=1e-3, seed=0, with_std=False)
    assert rec.median_relative_error <= 0.15
    off = day_slice(open_chlorophyll(olci, bbox=OFFSHORE_BBOX), "2021-04-17")
    rec_off = reconstruct_day(off, low_res_fit.kernel, frame, fraction=0.1, noise_std=1e-3, seed=0, with_std=False)
    assert rec_off.mean_relative_error <= 0.15


def test_train_and_fit_cli_on_the_synthetic_scenario(synthetic_scenario, tmp_path):
    runner = CliRunner()
    kernel = tmp_path / "k.json"
    r = runner.invoke(
        app,
        [
            "train",
            "--data",
            str(synthetic_scenario.model_path),
            "--day",
            synthetic_scenario.mission_day,
            "--points",
            "150",
            "--starts",
            "2",
            "--workers",
            "1",
            "-o",
            str(kernel),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "start 2/2" in r.output and "summed NLL" in r.output and kernel.exists()
    png = tmp_path / "rec.png"
    r = runner.invoke(
        app,
        [
            "fit",
            "--data",
            str(synthetic_scenario.l3_path),
            "--day",
            synthetic_scenario.mission_day,
            "--kernel",
            str(kernel),
            "--fraction",
            "0.05",
            "-o",
            str(png),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "average relative error" in r.output and png.exists() and png.stat().st_size > 20_000
    r = runner.invoke(app, ["train", "--data", str(synthetic_scenario.model_path), "--day", "2024-05-02"])
    assert r.exit_code == 2 and "3 days before 2024-05-02" in r.output


def test_the_space_time_kernel_finds_its_time_scale():
    """On samples of a known separable space-time GP the ML time scale is the true one (within 20 %)."""
    from bloomtrack.gp.kernels import Matern
    from bloomtrack.gp.training import fit_time_scale, matern32_time

    k = Matern(4.0, (2000.0, 1500.0))
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 10_000, (150, 2))
    t = np.arange(6) * 86_400.0
    for tau in (20 * 3600.0, 60 * 3600.0):  # daily images resolve time scales of about a day and more
        K = np.kron(matern32_time(np.subtract.outer(t, t), tau), k(X)) + 1e-6 * np.eye(900)
        Y = (np.linalg.cholesky(K) @ rng.standard_normal(900)).reshape(6, 150)
        fit = fit_time_scale(X, Y, t, k, 1e-3)
        assert fit.tau_s == pytest.approx(tau, rel=0.2)
        assert fit.nll < fit.nll_independent_days and fit.nll < fit.nll_persistent
    with pytest.raises(ValueError, match="days >= 2"):
        fit_time_scale(X, Y[:1], t[:1], k, 1e-3)


def test_train_fits_the_time_scale_of_the_real_days(real_files, tmp_path):
    """`bloomtrack train --time-scale-cells`: the OLCI days before 17 April are correlated over about a day
    (independent days, the paper's assumption, are less likely), and the kernel JSON keeps tau."""
    from bloomtrack.gp.training import KernelFit

    out = tmp_path / "k.json"
    args = ["train", "--data", str(real_files[1]), "--day", "2021-04-17", "--points", "200", "--starts", "1"]
    r = CliRunner().invoke(app, [*args, "--workers", "1", "--time-scale-cells", "200", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "against" in r.output and "for independent days" in r.output
    tau_h = KernelFit.load(out).time_scale_s / 3600.0
    assert 6.0 < tau_h < 120.0
