import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel
from sklearn.gaussian_process.kernels import Matern as SkMatern

from bloomtrack.estimators import GPGradientEstimator, LSQGradientEstimator
from bloomtrack.gp import GPRegressor, Matern, SlidingWindowGP

NOISE = 1e-3


def sk_fit(kernel, X, y):
    k = ConstantKernel(kernel.variance, "fixed") * SkMatern(
        list(kernel.lengthscales), nu=kernel.nu, length_scale_bounds="fixed"
    )
    return GaussianProcessRegressor(k, alpha=NOISE**2, optimizer=None).fit(X, y)


def KERNEL_GRAD(kernel, x, P):
    return kernel.grad_first(x[None, :], P)[0]


def track(n_steps, rng):
    """A vehicle at about 1 m/s that turns slowly and stands still for two stretches."""
    heading = np.cumsum(rng.normal(0, 0.05, n_steps))
    step = np.column_stack([np.cos(heading), np.sin(heading)])
    step[300:360] = 0.0
    step[1200:1290] = 0.0
    return np.cumsum(step, axis=0) + rng.normal(0, 0.01, (n_steps, 2)) * (np.abs(step).sum(1, keepdims=True) > 0)


def field(p):
    return 5.0 + 3.0 * np.tanh((p[:, 0] - 0.5 * p[:, 1]) / 150.0)


@pytest.mark.parametrize(
    "window, rebuild_every, angle_tol, nu",
    [(50, None, 1e-6, 1.5), (40, 39, 1e-6, 1.5), (40, 10**9, 1e-5, 1.5), (50, None, 1e-6, 2.5)],
    ids=["default-rebuilds", "longest-period", "never-rebuilt", "matern-5/2"],
)
def test_sliding_window_equals_fresh_sklearn_fit_after_every_push(window, rebuild_every, angle_tol, nu):
    """Default: drops from a short N segment between rebuilds; longest period: N grows to the whole
    window.  Never rebuilt: every drop is a rank-one update of all the rows after the oldest, so the
    round-off drift that rebuilds exist to bound shows (about 1e-6 rad after 2000 pushes).  Matern 5/2: the
    same window with the smoother kernel (estimator.kernel_nu = 2.5) against sklearn's Matern(nu=2.5)."""
    rng = np.random.default_rng(1)
    kernel = Matern(4.0, (300.0, 500.0), nu=nu)
    gp = SlidingWindowGP(kernel, NOISE, window=window, rebuild_every=rebuild_every)
    P = track(2000, rng)
    y = field(P) + rng.normal(0, NOISE, len(P))
    h = 0.2  # five-point central stencil: truncation O((h / l)^4), round-off ~1e-12 / h
    worst_mean, worst_angle, worst_fd_angle, flat_steps = 0.0, 0.0, 0.0, 0
    for i in range(len(P)):
        gp.push(P[i], y[i])
        lo = max(0, i + 1 - window)
        np.testing.assert_array_equal(gp.positions, P[lo : i + 1])
        probe = P[i] + rng.normal(0, 20.0, (3, 2))
        ref = sk_fit(kernel, P[lo : i + 1], y[lo : i + 1]).predict(probe)
        worst_mean = max(worst_mean, np.max(np.abs(gp.mean(probe) - ref) / np.abs(ref)))
        if i - lo >= 2:
            g = gp.gradient(P[i])
            sk = sk_fit(kernel, P[lo:i], y[lo:i])  # the window without the newest sample
            x = P[i]
            # reference 1: sklearn's fitted alpha with the kernel's x-derivative (checked against finite
            # differences in test_gp_kernel_training): valid everywhere, also on top of earlier samples
            g_ref = (KERNEL_GRAD(kernel, x, P[lo:i]) * sk.alpha_[:, None]).sum(axis=0)
            if np.linalg.norm(g_ref) < 1e-9:
                # every sample in the window sits at x (the vehicle stood still): the mean is flat there
                flat_steps += 1
                assert np.linalg.norm(g) < 1e-9
                continue
            worst_angle = max(worst_angle, abs(np.angle(complex(*g) / complex(*g_ref))))
            # reference 2, where the mean is smooth around x (no sample within 2 m): a five-point
            # central finite difference of sklearn's predicted mean
            if np.min(np.linalg.norm(P[lo:i] - x, axis=1)) > 2.0:
                e = np.eye(2) * h
                pts = np.array(
                    [x + 2 * e[0], x + e[0], x - e[0], x - 2 * e[0], x + 2 * e[1], x + e[1], x - e[1], x - 2 * e[1]]
                )
                m = sk.predict(pts).reshape(2, 4)
                g_fd = (-m[:, 0] + 8 * m[:, 1] - 8 * m[:, 2] + m[:, 3]) / (12 * h)
                worst_fd_angle = max(worst_fd_angle, abs(np.angle(complex(*g) / complex(*g_fd))))
    assert worst_mean < 1e-8
    assert worst_angle < angle_tol
    assert worst_fd_angle < angle_tol
    assert gp.rebuilds > 0 if rebuild_every != 10**9 else gp.rebuilds == 0
    assert 0 < flat_steps < 100


def test_stationary_vehicle_never_raises():
    gp = SlidingWindowGP(Matern(44.0, (29_000.0, 32_000.0)), 1e-6, window=200)
    for _ in range(600):
        gp.push([10.0, 20.0], 7.45)
        g = gp.gradient([10.0, 20.0])
        assert np.all(np.isfinite(g))
    assert np.isfinite(gp.mean([[10.0, 20.0]])).all()
    assert gp.mean([[10.0, 20.0]])[0] == pytest.approx(7.45, rel=1e-3)


def test_gp_gradient_on_a_noisy_plane_points_along_the_plane():
    rng = np.random.default_rng(2)
    a = np.array([2e-3, -1e-3])
    est = GPGradientEstimator(Matern(44.0, (12_000.0, 12_000.0)), noise_std=1e-3, window=200)
    P = track(400, rng)
    out = None
    for p in P:
        out = est.update(p, 7.0 + a @ p + rng.normal(0, 1e-3))
    assert out is not None
    assert abs(np.angle(complex(*out) / complex(*a))) < 0.05
    assert np.linalg.norm(out) == pytest.approx(np.linalg.norm(a), rel=0.1)


def test_estimators_return_none_while_filling():
    gp = GPGradientEstimator(Matern(1.0, (100.0, 100.0)), 1e-3, window=5)
    lsq = LSQGradientEstimator(window=4)
    outs_gp = [gp.update([i, 0.1 * i * i], float(i)) for i in range(6)]
    outs_lsq = [lsq.update([i, 0.1 * i * i], float(i)) for i in range(6)]
    assert outs_gp[:4] == [None] * 4 and outs_gp[4] is not None
    assert outs_lsq[:3] == [None] * 3 and outs_lsq[3] is not None


def test_lsq_recovers_a_plane():
    rng = np.random.default_rng(3)
    lsq = LSQGradientEstimator(window=20)
    a = np.array([1e-3, 2e-3])
    for p in track(50, rng):
        g = lsq.update(p, 3.0 + a @ p)
    np.testing.assert_allclose(g, a, rtol=1e-6)


def test_the_value_at_the_last_push_is_the_posterior_mean_and_variance_there_with_that_sample():
    """value_at_last against sklearn's fit of the whole window (the newest sample included), after every push of
    a sliding window that rebuilds (its newest sample then moves to the front of the factor) and takes a deferred
    noise level at a rebuild (the push before it holds the old one); the estimators' value() is that mean (the
    GP) and the plane's value at the last position (LSQ)."""
    rng = np.random.default_rng(4)
    kernel = Matern(4.0, (300.0, 500.0))
    window = 30
    gp = SlidingWindowGP(kernel, NOISE, window=window, rebuild_every=7)
    P = track(220, rng)
    y = field(P) + rng.normal(0, NOISE, len(P))
    worst_mean = worst_var = 0.0
    for i in range(len(P)):
        if i == 100:
            gp.set_noise(2 * NOISE, defer=True)  # taken at the next rebuild: the pushes before it use the old one
        noise = gp.noise_std  # the factor's noise when the push comes (a deferred one only after the rebuild)
        gp.push_gradient(P[i, 0], P[i, 1], y[i])
        lo = max(0, i + 1 - window)
        k = ConstantKernel(kernel.variance, "fixed") * SkMatern(list(kernel.lengthscales), nu=1.5,
                                                                length_scale_bounds="fixed")  # fmt: skip
        sk = GaussianProcessRegressor(k, alpha=noise**2, optimizer=None).fit(P[lo : i + 1], y[lo : i + 1])
        mean, std = sk.predict(P[i : i + 1], return_std=True)
        got_mean, got_var = gp.value_at_last()
        worst_mean = max(worst_mean, abs(got_mean - mean[0]))
        worst_var = max(worst_var, abs(got_var - std[0] ** 2) / noise**2)
    assert gp.rebuilds > 10 and gp.noise_std == 2 * NOISE
    assert worst_mean < 1e-9 and worst_var < 1e-6
    # the estimator adds its constant mean back; LSQ gives its plane at the last position
    est = GPGradientEstimator(kernel, NOISE, window=window)
    for p, v in zip(P[:40], y[:40]):
        est.step(p[0], p[1], v)
    np.testing.assert_allclose(est.value(), est.gp.value_at_last()[0], rtol=0, atol=0)
    lsq = LSQGradientEstimator(window=20)
    for p, v in zip(P[:40], y[:40]):
        lsq.step(p[0], p[1], v)
    A = np.column_stack([P[20:40], np.ones(20)])
    coef = np.linalg.lstsq(A, y[20:40], rcond=None)[0]
    np.testing.assert_allclose(lsq.value(), coef @ [P[39, 0], P[39, 1], 1.0], rtol=0, atol=1e-9)


def test_batch_regressor_matches_sklearn_in_chunks():
    rng = np.random.default_rng(4)
    kernel = Matern(4.0, (400.0, 600.0))
    X = rng.uniform(0, 3000, (300, 2))
    y = field(X)
    Xs = rng.uniform(0, 3000, (5000, 2))
    mean, std = GPRegressor(kernel, NOISE, chunk_size=700).fit(X, y).predict(Xs, return_std=True)
    sk_mean, sk_std = sk_fit(kernel, X, y).predict(Xs, return_std=True)
    np.testing.assert_allclose(mean, sk_mean, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(std, sk_std, rtol=1e-5, atol=1e-6)


def test_gradient_posterior_covariance_and_a_new_noise_level():
    """The gradient's posterior covariance at the pushed position (from the samples before it) against the
    batch formula d2k(x, x) - G (K + s^2 I)^-1 G^T; and set_noise gives the GP of the new noise level."""
    rng = np.random.default_rng(3)
    kernel = Matern(4.0, (300.0, 500.0))
    gp = SlidingWindowGP(kernel, NOISE, window=60)
    P = track(300, rng)
    y = field(P) + rng.normal(0, NOISE, len(P))
    for noise, steps in ((NOISE, range(0, 150)), (0.05, range(150, 300))):
        if noise != NOISE:
            gp.set_noise(noise)
        for i in steps:
            g = gp.push_gradient(float(P[i, 0]), float(P[i, 1]), float(y[i]))
            if i < 60:
                continue
            prev = P[i - 59 : i]
            K = kernel(prev) + noise**2 * np.eye(len(prev))
            G = KERNEL_GRAD(kernel, P[i], prev).T  # (2, n)
            prior = kernel.variance * np.diag(3.0 / np.square(kernel.lengthscales))
            ref = prior - G @ np.linalg.solve(K, G.T)
            c00, c01, c11 = gp.gradient_covariance()
            np.testing.assert_allclose(
                [c00, c01, c11], [ref[0, 0], ref[0, 1], ref[1, 1]], rtol=1e-5, atol=1e-9 * prior.max()
            )
            np.testing.assert_allclose(g, G @ np.linalg.solve(K, y[i - 59 : i]), rtol=1e-6)
    assert gp.noise_std == 0.05


def test_a_deferred_noise_level_takes_effect_at_the_next_scheduled_rebuild():
    rng = np.random.default_rng(4)
    kernel = Matern(4.0, (300.0, 500.0))
    gp = SlidingWindowGP(kernel, NOISE, window=60, rebuild_every=20)
    P = track(200, rng)
    y = field(P) + rng.normal(0, NOISE, len(P))
    for i in range(100):
        gp.push(P[i], y[i])
    before = gp.rebuilds
    gp.set_noise(0.05, defer=True)
    assert gp.noise_std == NOISE and gp.rebuilds == before  # nothing yet
    i = 100
    while gp.rebuilds == before:
        gp.push(P[i], y[i])
        i += 1
    assert gp.noise_std == 0.05 and i - 100 <= 20
    g = gp.push_gradient(float(P[i, 0]), float(P[i, 1]), float(y[i]))
    prev = P[i - 59 : i]
    K = kernel(prev) + 0.05**2 * np.eye(len(prev))
    np.testing.assert_allclose(g, KERNEL_GRAD(kernel, P[i], prev).T @ np.linalg.solve(K, y[i - 59 : i]), rtol=1e-6)


def test_a_deferred_noise_level_is_taken_within_50_pushes_where_the_window_rebuilds_less_often():
    """A 600-sample window (a formation's, own and received samples) rebuilds every 150 pushes by default;
    a learned noise level still takes effect at most 50 pushes after it came, and the period is then back."""
    rng = np.random.default_rng(4)
    kernel = Matern(4.0, (300.0, 500.0))
    assert SlidingWindowGP(kernel, NOISE, window=200).rebuild_every == 50  # the single vehicle's: as before
    gp = SlidingWindowGP(kernel, NOISE, window=600)
    assert gp.rebuild_every == 150
    P = track(1400, rng)
    y = field(P) + rng.normal(0, NOISE, len(P))
    for i in range(700):
        gp.push(P[i], y[i])
    gp.set_noise(0.05, defer=True)
    before, i = gp.rebuilds, 700
    while gp.rebuilds == before:
        gp.push(P[i], y[i])
        i += 1
    assert gp.noise_std == 0.05 and i - 700 <= 50
    before, start = gp.rebuilds, i
    while gp.rebuilds == before:
        gp.push(P[i], y[i])
        i += 1
    assert i - start == 150  # no noise pending: the window's own period
    g = gp.push_gradient(float(P[i, 0]), float(P[i, 1]), float(y[i]))
    prev = P[i - 599 : i]
    K = kernel(prev) + 0.05**2 * np.eye(len(prev))
    np.testing.assert_allclose(g, KERNEL_GRAD(kernel, P[i], prev).T @ np.linalg.solve(K, y[i - 599 : i]), rtol=1e-6)


def test_a_sample_added_without_its_gradient_gives_the_window_a_push_gives():
    """add (another vehicle's sample: the kernel column alone) against push: the same window and factor up to
    round-off, the same gradients of the own samples pushed between, and no stale gradient left cached."""
    rng = np.random.default_rng(5)
    kernel = Matern(4.0, (300.0, 500.0))
    pushed, added = SlidingWindowGP(kernel, NOISE, window=90), SlidingWindowGP(kernel, NOISE, window=90)
    P = track(600, rng)
    y = field(P) + rng.normal(0, NOISE, len(P))
    for i in range(600):
        if i % 3:  # two received samples for each own one, as in a fleet of three
            pushed.push(P[i], y[i])
            added.add(float(P[i, 0]), float(P[i, 1]), float(y[i]))
            g_pushed = pushed.gradient(P[i])  # (mg m-3 per m, about 1e-3 here: round-off in the cancellations)
            np.testing.assert_allclose(added.gradient(P[i]), g_pushed, rtol=0, atol=1e-8 * np.hypot(*g_pushed))
        else:
            g_pushed = pushed.push_gradient(float(P[i, 0]), float(P[i, 1]), float(y[i]))
            np.testing.assert_allclose(
                added.push_gradient(float(P[i, 0]), float(P[i, 1]), float(y[i])),
                g_pushed,
                rtol=0,
                atol=1e-8 * np.hypot(*g_pushed),
            )
            prior = kernel.variance * 3.0 / min(kernel.lengthscales) ** 2  # the covariance's scale
            np.testing.assert_allclose(
                added.gradient_covariance(), pushed.gradient_covariance(), rtol=1e-9, atol=1e-12 * prior
            )
    np.testing.assert_array_equal(added.positions, pushed.positions)
    # up to round-off: the compiled passes may reassociate sums (fastmath), differently per CPU, and the kernel
    # matrix's conditioning (variance / noise^2 = 4e6) takes eps to ~1e-10 of L's scale (7e-13 seen on an AMD EPYC)
    np.testing.assert_allclose(added._L, pushed._L, rtol=0, atol=1e-10 * np.abs(pushed._L).max())
    assert added.rebuilds == pushed.rebuilds > 0


def test_a_new_kernel_and_mean_give_the_fresh_fit_of_the_shifted_window_and_later_pushes_agree():
    """set_kernel (the online re-fit): the window's gradient is then the fresh GP with the new kernel on
    the held values minus the new mean, and stays so as samples are pushed and dropped afterwards."""
    rng = np.random.default_rng(3)
    P = track(160, rng)
    y = field(P) + rng.normal(0, NOISE, len(P))
    old, new, mean = Matern(60.0, (900.0, 700.0)), Matern(2.5, (180.0, 90.0)), 5.2
    gp = SlidingWindowGP(old, NOISE, window=40)
    for p, v in zip(P[:100], y[:100]):
        gp.push(p, v)
    gp.set_kernel(new, value_shift=-mean)
    for k in range(100, 160):
        g = gp.push_gradient(P[k, 0], P[k, 1], y[k] - mean)
        W, yw = P[k - 39 : k], y[k - 39 : k] - mean  # the window before the newest sample
        alpha = np.linalg.solve(new(W) + NOISE**2 * np.eye(len(W)), yw)
        np.testing.assert_allclose(g, KERNEL_GRAD(new, P[k], W).T @ alpha, rtol=1e-6, atol=1e-9)
    assert gp.kernel == new


@pytest.mark.parametrize("nu", [1.5, 2.5], ids=["matern-3/2", "matern-5/2"])
def test_the_local_kernel_fit_recovers_length_scales_and_refuses_a_line(nu):
    """The fit is of the start's kind: a 5/2 GP's re-fit gives a 5/2 (the field drawn from one)."""
    from bloomtrack.gp.training import fit_local_kernel

    rng = np.random.default_rng(0)
    truth = Matern(2.0, (150.0, 60.0), nu=nu)
    X = rng.uniform(0, 400, (300, 2))
    f = np.linalg.cholesky(truth(X) + 1e-9 * np.eye(300)) @ rng.standard_normal(300)
    y = 7.0 + f + rng.normal(0, 0.01, 300)
    kernel, mean = fit_local_kernel(X, y, 0.01, Matern(10.0, (1000.0, 1000.0), nu=nu))
    assert kernel.nu == nu and abs(mean - y.mean()) < 1e-12
    ratio = np.asarray(kernel.lengthscales) / truth.lengthscales
    assert np.all((ratio > 0.6) & (ratio < 1.6)), kernel
    line = np.column_stack([np.arange(300.0), 0.5 * np.arange(300.0) + rng.normal(0, 2.0, 300)])
    assert fit_local_kernel(line, y, 0.01, Matern(10.0, (1000.0, 1000.0), nu=nu)) is None


def test_the_gp_estimator_refits_only_on_pooled_samples_that_spread_across():
    rng = np.random.default_rng(1)
    kernel = Matern(60.0, (900.0, 700.0))
    alone = GPGradientEstimator(kernel, 0.01, window=50, refit_every=100, refit_samples=300)
    fleet = GPGradientEstimator(kernel, 0.01, window=50, refit_every=100, refit_samples=300)
    for k in range(400):  # along x at 1 m/s; the peers 40 m and 80 m to the side, sending theirs
        p = np.array([float(k), 0.0])
        for est in (alone, fleet):
            est.step(p[0], p[1], float(field(p[None])[0]) + rng.normal(0, 0.01))
        for side in (40.0, 80.0):
            q = np.array([float(k), side])
            fleet.receive(q[0], q[1], float(field(q[None])[0]) + rng.normal(0, 0.01))
    assert alone.refits == 0 and alone.mean_value == 0.0  # one line of own samples: nothing to fit
    assert fleet.refits == 4 and fleet.gp.kernel != kernel
    assert 2.0 < fleet.mean_value < 8.0  # the pooled samples' average: the GP's constant mean


def test_a_refit_takes_at_most_refit_points_of_the_pool_as_the_config_says(monkeypatch):
    import bloomtrack.estimators as estimators
    from bloomtrack.mission.config import MissionConfig
    from bloomtrack.mission.pipeline import estimator_for

    cfg = MissionConfig().set({"estimator.refit_kernel_s": 60.0, "estimator.refit_points": 40})
    est = estimator_for(cfg, type("K", (), {"kernel": Matern(60.0, (900.0, 700.0))})())
    assert est.refit_points == 40
    sizes = []
    monkeypatch.setattr(estimators, "fit_local_kernel", lambda X, y, *a: sizes.append(len(y)))
    rng = np.random.default_rng(2)
    for k in range(180):  # own samples along x, a peer's 40 m to the side: the pool holds 360
        est.step(float(k), 0.0, rng.normal())
        est.receive(float(k), 40.0, rng.normal())
    assert sizes == [40, 40, 40]  # at 60, 120 and 180 s, 40 of the 120, 240 and 360 pooled


def test_the_learned_noise_level_is_the_mad_of_its_window():
    """estimators.NoiseLevel keeps |second differences| sorted as its window slides: its std is, at every
    sample, the median absolute second difference of the last `window` / 0.6745 / sqrt(6), as numpy's median
    gives it (odd and even counts; a NaN in the window makes it NaN until it slides out), and it learns the
    noise of white noise to a few percent."""
    from collections import deque

    from bloomtrack.estimators import NoiseLevel

    rng = np.random.default_rng(5)
    values = 3.0 + 0.01 * rng.standard_normal(700)
    values[300] = np.nan
    level, d = NoiseLevel(window=51), deque(maxlen=51)
    for k, v in enumerate(values):
        level.add(float(v))
        if k >= 2:
            d.append(values[k] - 2.0 * values[k - 1] + values[k - 2])
        want = None if len(d) < 20 else float(np.median(np.abs(np.asarray(d)))) / 0.6745 / np.sqrt(6.0)
        got = level.std
        assert (got is None and want is None) or got == want or (np.isnan(got) and np.isnan(want)), k
    default = NoiseLevel()  # its 200 samples, after the NaN
    for v in values[303:]:
        default.add(float(v))
    assert default.std == pytest.approx(0.01, rel=0.15)
