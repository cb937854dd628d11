import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel
from sklearn.gaussian_process.kernels import Matern as SkMatern

from bloomtrack.gp import KernelFit, Matern, _fpenv, train_kernel, training_days
from bloomtrack.gp.training import day_nll_and_grad, summed_nll, summed_nll_and_grad

RNG = np.random.default_rng(42)
KERNEL = Matern(3.5, (800.0, 1300.0))


def sk_kernel(k: Matern):
    return ConstantKernel(k.variance, "fixed") * SkMatern(
        length_scale=list(k.lengthscales), nu=1.5, length_scale_bounds="fixed"
    )


def test_kernel_equals_sklearn():
    A = RNG.uniform(0, 5000, (40, 2))
    B = RNG.uniform(0, 5000, (30, 2))
    np.testing.assert_allclose(KERNEL(A, B), sk_kernel(KERNEL)(A, B), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(KERNEL(A), sk_kernel(KERNEL)(A), rtol=1e-12, atol=1e-14)


def test_gradient_wrt_first_argument_matches_finite_differences():
    A = RNG.uniform(0, 3000, (7, 2))
    B = RNG.uniform(0, 3000, (5, 2))
    G = KERNEL.grad_first(A, B)
    h = 1e-4
    for d in range(2):
        e = np.zeros(2)
        e[d] = h
        fd = (KERNEL(A + e, B) - KERNEL(A - e, B)) / (2 * h)
        np.testing.assert_allclose(G[..., d], fd, rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("nu", [1.5, 2.5], ids=["matern-3/2", "matern-5/2"])
def test_gradient_wrt_log_hyperparameters_matches_finite_differences(nu):
    kernel = Matern(KERNEL.variance, KERNEL.lengthscales, nu=nu)
    A = RNG.uniform(0, 3000, (12, 2))
    K, dK = kernel.grad_theta(A)
    np.testing.assert_allclose(K, kernel(A), rtol=1e-12)
    h = 1e-6
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        fd = (kernel.with_theta(kernel.theta + e)(A) - kernel.with_theta(kernel.theta - e)(A)) / (2 * h)
        np.testing.assert_allclose(dK[j], fd, rtol=1e-6, atol=1e-8)  # FD round-off ~1e-10 x variance / h


def test_the_matern_52_likelihood_and_its_gradient_equal_sklearn():
    """day_nll_and_grad with a Matern 5/2 template: sklearn's log marginal likelihood of Matern(nu=2.5) and its
    gradient in log-hyperparameters (the online re-fit of a 5/2 GP maximises it)."""
    noise = 0.05
    kernel = Matern(KERNEL.variance, KERNEL.lengthscales, nu=2.5)
    X = RNG.uniform(0, 6000, (80, 2))
    y = np.linalg.cholesky(kernel(X) + 1e-8 * np.eye(80)) @ RNG.standard_normal(80) + RNG.normal(0, noise, 80)
    nll, grad = day_nll_and_grad(kernel.theta, X, y, noise**2, template=kernel)
    sk = ConstantKernel(kernel.variance, (1e-5, 1e5)) * SkMatern(list(kernel.lengthscales), (1e-5, 1e7), nu=2.5)
    gpr = GaussianProcessRegressor(sk, alpha=noise**2, optimizer=None, normalize_y=False).fit(X, y)
    lml, lml_grad = gpr.log_marginal_likelihood(gpr.kernel_.theta, eval_gradient=True)
    assert nll == pytest.approx(-lml, rel=1e-10)
    np.testing.assert_allclose(grad, -lml_grad, rtol=1e-7, atol=1e-9)


def _days(n_days=3, n=150, kernel=KERNEL, noise=0.05):
    days = []
    for _ in range(n_days):
        X = RNG.uniform(0, 6000, (n, 2))
        f = np.linalg.cholesky(kernel(X) + 1e-8 * np.eye(n)) @ RNG.standard_normal(n)
        days.append((X, f + RNG.normal(0, noise, n)))
    return days


def test_summed_nll_and_gradient_equal_sklearn():
    noise = 0.05
    days = _days(noise=noise)
    theta = np.log([2.0, 1000.0, 700.0])
    ours, grad = summed_nll_and_grad(theta, days, noise**2)
    ref, ref_grad = 0.0, np.zeros(3)
    free = ConstantKernel(1.0) * SkMatern(length_scale=[1.0, 1.0], nu=1.5)
    for X, y in days:
        gpr = GaussianProcessRegressor(free, alpha=noise**2, optimizer=None).fit(X, y)
        lml, g = gpr.log_marginal_likelihood(theta, eval_gradient=True)
        ref -= lml
        ref_grad -= g
    assert ours == pytest.approx(ref, rel=1e-6)
    np.testing.assert_allclose(grad, ref_grad, rtol=1e-6)
    assert summed_nll(theta, days, noise**2) == pytest.approx(ours, rel=1e-10)
    nll1, _ = day_nll_and_grad(theta, *days[0], noise**2)
    assert nll1 < ours


def test_training_recovers_the_generating_kernel_and_roundtrips_json(tmp_path):
    days = _days(n_days=3, n=200, noise=0.02)
    fit = train_kernel(days, 0.02, n_starts=3, seed=1)
    assert len(fit.starts) == 3 and all(np.isfinite(s.nll) for s in fit.starts)
    assert fit.nll == min(s.nll for s in fit.starts)
    # maximum likelihood from 600 points: within a factor of 2 of the truth
    assert 0.5 < fit.variance / KERNEL.variance < 2
    assert 0.5 < fit.lengthscales_m[0] / KERNEL.lengthscales[0] < 2
    assert 0.5 < fit.lengthscales_m[1] / KERNEL.lengthscales[1] < 2
    # it is a minimum: the objective is no lower a little way off in any direction
    theta = np.log([fit.variance, *fit.lengthscales_m])
    for j in range(3):
        for sign in (-1, 1):
            off = theta.copy()
            off[j] += sign * 0.05
            assert summed_nll(off, days, 0.02**2) >= fit.nll - 1e-6
    path = fit.save(tmp_path / "k.json")
    back = KernelFit.load(path)
    assert back.variance == fit.variance and back.lengthscales_m == fit.lengthscales_m
    assert len(back.starts) == 3


def test_parallel_starts_give_the_same_fit():
    days = _days(n_days=2, n=120, noise=0.05)
    serial = train_kernel(days, 0.05, n_starts=2, seed=3)
    parallel = train_kernel(days, 0.05, n_starts=2, seed=3, workers=2)
    assert parallel.nll == pytest.approx(serial.nll, rel=1e-9)


def test_bad_training_input():
    with pytest.raises(ValueError, match="NaN"):
        train_kernel([(np.zeros((5, 2)), np.array([1, 2, np.nan, 4, 5.0]))], 1e-3)
    with pytest.raises(FileNotFoundError, match="nope.json"):
        KernelFit.load("nope.json")


def test_training_days_from_real_low_res(real_files):
    from bloomtrack.data import open_chlorophyll

    model, _ = real_files
    da = open_chlorophyll(model)
    days, frame, labels = training_days(da, "2021-04-17", days_before=3, n_points=1000, seed=0)
    assert labels == ["2021-04-14", "2021-04-15", "2021-04-16"]
    assert [len(y) for _, y in days] == [1000, 1000, 1000]
    assert all(np.all(np.isfinite(y)) for _, y in days)
    with pytest.raises(ValueError, match="3 days before 2021-04-15"):
        training_days(da, "2021-04-15", days_before=3)


@pytest.mark.skipif(_fpenv._LIBM is None, reason="flush-to-zero is set through glibc on x86-64 Linux only")
def test_flush_to_zero_block_flushes_subnormals_and_restores_the_environment():
    tiny = np.array([1e-300])
    assert (tiny * 1e-10)[0] > 0.0  # IEEE default: a subnormal, not zero
    assert not _fpenv.flush_to_zero_active()
    with _fpenv.flush_to_zero():
        assert _fpenv.flush_to_zero_active()
        assert (tiny * 1e-10)[0] == 0.0
    assert not _fpenv.flush_to_zero_active()
    assert (tiny * 1e-10)[0] > 0.0


@pytest.mark.slow
def test_ctrl_c_stops_training_at_once_and_writes_nothing(tmp_path):
    """SIGINT to `bloomtrack train` alone (kill -INT; a terminal's Ctrl-C also reaches the workers) while two
    starts of about a minute each run in worker processes: it ends within 3 s, exit 130, one line says so, no
    kernel file, no worker left running."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from conftest import REAL_DATA_DIR

    out = tmp_path / "k.json"
    cmd = [sys.executable, "-c", "from bloomtrack.cli import app; app()", "train", "--data",
           str(REAL_DATA_DIR / "finland_ocean_color_14_04_17_04.nc"), "--day", "2021-04-17", "--points", "3000",
           "--starts", "2", "--workers", "2", "-o", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        first = proc.stdout.readline()  # "training on ...": the starts are under way
        assert first.startswith("training on"), first
        time.sleep(2.0)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)  # to the command only (kill -INT, a supervisor): its workers must be ended
        rest, _ = proc.communicate(timeout=60)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, first + rest
    assert "start 1/2" not in rest, rest  # it was stopped, not finished
    assert took < 3.0, f"{took:.1f} s after Ctrl-C"
    assert "interrupted: training stopped, nothing written to" in rest and not out.exists()
    for _ in range(40):  # the workers end with it: its process group empties (within 2 s)
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError("worker processes outlived the interrupted training")


def test_one_matern_kernel_of_either_smoothness_and_its_parameters():
    """Matern(nu) as scikit-learn's: 3/2 and 5/2 (closed forms), any other nu refused by name; the optimiser's
    view (theta, with_theta) keeps the kernel's nu."""
    k52 = Matern(2.0, (100.0, 300.0), nu=2.5)
    assert k52.with_theta(k52.theta + 0.1).nu == 2.5 and KERNEL.with_theta(KERNEL.theta).nu == 1.5
    r = np.sqrt(5.0)  # one length scale apart along the first axis
    assert k52([[0.0, 0.0]], [[100.0, 0.0]])[0, 0] == pytest.approx(2.0 * (1 + r + r * r / 3) * np.exp(-r), rel=1e-12)
    with pytest.raises(ValueError, match="nu = 0.5"):
        Matern(1.0, (1.0, 1.0), nu=0.5)
