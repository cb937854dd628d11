"""Maximum-likelihood kernel hyperparameters from the previous days' images (paper eq. 3).

The days are treated as independent realisations of one process (the paper's assumption), so the
objective is the summed negative log marginal likelihood over days, minimised with L-BFGS-B in
log-parameter space with its analytic gradient, from a Latin hypercube of starts.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr
from scipy.linalg import lapack
from scipy.optimize import minimize
from scipy.stats import qmc

from ..errors import InputError
from ..geo import LocalFrame
from ._fpenv import flush_to_zero, set_flush_to_zero
from .kernels import Matern

LOG_2PI = np.log(2.0 * np.pi)
_FAILED_NLL = 1e25  # returned where K + noise I is not positive definite: the line search backs off


@dataclass
class _Day:
    """One training day with its squared coordinate differences cached across evaluations."""

    X: np.ndarray
    y: np.ndarray
    sq0: np.ndarray
    sq1: np.ndarray

    @classmethod
    def prepare(cls, X: np.ndarray, y: np.ndarray) -> _Day:
        sq0 = np.subtract.outer(X[:, 0], X[:, 0])
        sq1 = np.subtract.outer(X[:, 1], X[:, 1])
        return cls(X, y, sq0 * sq0, sq1 * sq1)


# the paper's kernel (Matern 3/2) as the optimiser's template: what is trained is its parameters, theta
PAPER_KERNEL = Matern(1.0, (1.0, 1.0), nu=1.5)


def day_nll_and_grad(
    theta: np.ndarray, X: np.ndarray, y: np.ndarray, noise_var: float, _day: _Day | None = None,
    template: Matern = PAPER_KERNEL,
) -> tuple[float, np.ndarray]:  # fmt: skip
    """-log p(y | X, theta) of one day and its gradient w.r.t. the kernel's parameters theta (eq. 3; the
    template's kind of kernel, `template.with_theta(theta)`: for the Matern, log(variance, l_0, l_1)).

    nll = 1/2 y^T (K + s^2 I)^-1 y + 1/2 log|K + s^2 I| + n/2 log 2 pi
    d nll / d theta_j = 1/2 tr((K + s^2 I)^-1 dK_j) - 1/2 alpha^T dK_j alpha,  alpha = (K + s^2 I)^-1 y
    with dK_j the kernel's grad_theta (for the Matern 3/2: dK_0 = K, dK_d = variance e^-r 3 (a_d - b_d)^2 / l_d^2).
    """
    kernel = template.with_theta(theta)
    if _day is not None:
        K, dKs = kernel.grad_theta_from_squares(_day.sq0, _day.sq1)
    else:
        K, dKs = kernel.grad_theta(X)
    A = K.copy().T  # symmetric: the transpose is the Fortran-ordered copy LAPACK wants
    A[np.diag_indices_from(A)] += noise_var
    L, info = lapack.dpotrf(A, lower=1, clean=1, overwrite_a=1)
    if info != 0:
        return _FAILED_NLL, np.zeros(len(dKs))
    alpha, _ = lapack.dpotrs(L, y, lower=1)
    nll = 0.5 * float(y @ alpha) + float(np.sum(np.log(np.diag(L)))) + 0.5 * len(y) * LOG_2PI
    # lower triangle of (K + s^2 I)^-1; the upper stays the zeros dpotrf(clean=1) left there
    Kinv, info = lapack.dpotri(L, lower=1, overwrite_c=1)
    if info != 0:
        return _FAILED_NLL, np.zeros(len(dKs))
    inv_diag = np.diag(Kinv).copy()
    KinvT = Kinv.T  # C-contiguous view: vdot without a copy (dK is symmetric)
    grad = np.empty(len(dKs))
    for j, dK in enumerate(dKs):
        # tr(Kinv dK) from one triangle: twice its sum minus the diagonal counted once
        trace = 2.0 * float(np.vdot(KinvT, dK)) - float(inv_diag @ np.diag(dK))
        grad[j] = 0.5 * trace - 0.5 * float(alpha @ (dK @ alpha))
    return nll, grad


def summed_nll_and_grad(theta, days: Sequence, noise_var: float, template: Matern = PAPER_KERNEL):
    """The objective: the sum over days of day_nll_and_grad.  days: (X, y) pairs or prepared _Day."""
    theta = np.asarray(theta, dtype=float)
    total, grad = 0.0, np.zeros(len(theta))
    for day in days:
        if isinstance(day, _Day):
            nll, g = day_nll_and_grad(theta, day.X, day.y, noise_var, _day=day, template=template)
        else:
            nll, g = day_nll_and_grad(theta, day[0], day[1], noise_var, template=template)
        total += nll
        grad += g
    return total, grad


def summed_nll(theta, days, noise_var: float, template: Matern = PAPER_KERNEL) -> float:
    """The objective alone: Cholesky and one solve per day, no inverse (for the finite-difference optimiser)."""
    kernel = template.with_theta(np.asarray(theta, dtype=float))
    total = 0.0
    for day in days:
        X, y = (day.X, day.y) if isinstance(day, _Day) else day
        A = kernel(X)
        A[np.diag_indices_from(A)] += noise_var
        L, info = lapack.dpotrf(A.T, lower=1, clean=1, overwrite_a=1)
        if info != 0:
            return _FAILED_NLL
        alpha, _ = lapack.dpotrs(L, y, lower=1)
        total += 0.5 * float(y @ alpha) + float(np.sum(np.log(np.diag(L)))) + 0.5 * len(y) * LOG_2PI
    return total


@dataclass
class StartResult:
    x0: list[float]  # starting theta
    theta: list[float]  # optimised theta
    nll: float
    success: bool
    iterations: int
    evaluations: int
    message: str
    wall_time_s: float


@dataclass
class KernelFit:
    """The fitted kernel: best over all starts, with every start's result."""

    variance: float
    lengthscales_m: tuple[float, float]
    lengthscales_deg: tuple[float, float] | None  # (lon, lat) at the frame origin, to set beside the paper
    nll: float
    noise_std: float
    n_points_per_day: list[int]
    starts: list[StartResult] = field(default_factory=list)
    wall_time_s: float = 0.0
    frame_origin: tuple[float, float] | None = None  # (lat0, lon0)
    time_scale_s: float | None = None  # the separable space-time kernel's tau (fit_time_scale), when fitted

    @property
    def kernel(self) -> Matern:
        return Matern(self.variance, self.lengthscales_m)

    def to_json(self) -> str:
        d = asdict(self)
        return json.dumps(d, indent=2)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.to_json())
        return path

    @classmethod
    def load(cls, path: str | Path) -> KernelFit:
        path = Path(path)
        try:
            d = json.loads(path.read_text())
            starts = [StartResult(**s) for s in d.pop("starts", [])]
            d["lengthscales_m"] = tuple(d["lengthscales_m"])
            if d.get("lengthscales_deg") is not None:
                d["lengthscales_deg"] = tuple(d["lengthscales_deg"])
            if d.get("frame_origin") is not None:
                d["frame_origin"] = tuple(d["frame_origin"])
            return cls(starts=starts, **d)
        except FileNotFoundError:
            raise FileNotFoundError(f"{path}: no such kernel file") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{path}: not a bloomtrack kernel JSON ({exc})") from exc


def _bounds_and_box(days):
    X = np.vstack([X for X, _ in days])
    y = np.concatenate([y for _, y in days])
    extent = np.maximum(np.ptp(X, axis=0), 1e-12)
    m2 = max(float(np.mean(y**2)), 1e-12)
    lo = np.log([1e-3 * m2, 1e-3 * extent[0], 1e-3 * extent[1]])
    hi = np.log([1e3 * m2, 1e2 * extent[0], 1e2 * extent[1]])
    box_lo = np.log([0.1 * m2, 0.02 * extent[0], 0.02 * extent[1]])
    box_hi = np.log([10.0 * m2, 2.0 * extent[0], 2.0 * extent[1]])
    return list(zip(lo, hi)), box_lo, box_hi


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """End a pool's worker processes at once (ProcessPoolExecutor.terminate_workers from Python 3.14; before it,
    the pool's own process table) and the pool without waiting for them."""
    if hasattr(pool, "terminate_workers"):
        pool.terminate_workers()
        return
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def _init_worker() -> None:
    """Worker initialiser: one BLAS thread per process, so parallel starts do not oversubscribe the
    cores (BLAS then runs in this thread), and subnormals flushed to zero (see _fpenv)."""
    from threadpoolctl import threadpool_limits

    global _BLAS_LIMIT
    _BLAS_LIMIT = threadpool_limits(limits=1, user_api="blas")
    set_flush_to_zero()


def _run_start(args) -> StartResult:
    x0, days, noise_var, bounds, analytic = args
    t0 = time.perf_counter()
    days = [_Day.prepare(X, y) for X, y in days] if analytic else days
    if analytic:
        res = minimize(summed_nll_and_grad, x0, args=(days, noise_var), jac=True, method="L-BFGS-B", bounds=bounds)
    else:
        res = minimize(summed_nll, x0, args=(days, noise_var), jac=None, method="L-BFGS-B", bounds=bounds)
    return StartResult(
        x0=[float(v) for v in x0],
        theta=[float(v) for v in res.x],
        nll=float(res.fun),
        success=bool(res.success),
        iterations=int(res.nit),
        evaluations=int(res.nfev),
        message=str(res.message),
        wall_time_s=time.perf_counter() - t0,
    )


def train_kernel(
    days: Sequence[tuple[np.ndarray, np.ndarray]],
    noise_std: float,
    *,
    n_starts: int = 10,
    seed: int = 0,
    workers: int = 1,
    frame: LocalFrame | None = None,
    analytic_gradient: bool = True,
    progress: Callable[[int, int, StartResult], None] | None = None,
) -> KernelFit:
    """Fit (variance, l_0, l_1) by maximising the summed log marginal likelihood over days (eq. 3).

    days: one (X (n, 2), y (n,)) pair per previous day, X in the caller's coordinates (metres).
    Starts come from a Latin hypercube in log space (scipy.stats.qmc); with workers > 1 they run in
    parallel processes.  analytic_gradient=False uses finite differences (for benchmarking only).
    """
    days = [(np.ascontiguousarray(X, dtype=float), np.ascontiguousarray(y, dtype=float)) for X, y in days]
    if not days or any(len(X) != len(y) or len(y) < 3 for X, y in days):
        raise InputError("train_kernel needs at least one day of >= 3 points, with len(X) == len(y)")
    if any(not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))) for X, y in days):
        raise InputError("train_kernel: training points contain NaN or inf (drop land and cloud first)")
    noise_var = float(noise_std) ** 2
    bounds, box_lo, box_hi = _bounds_and_box(days)
    starts = qmc.scale(qmc.LatinHypercube(d=3, seed=seed).random(n_starts), box_lo, box_hi)
    t0 = time.perf_counter()
    jobs = [(x0, days, noise_var, bounds, analytic_gradient) for x0 in starts]
    results: list[StartResult] = []
    if workers > 1:
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_init_worker)
        try:
            for k, res in enumerate(pool.map(_run_start, jobs)):
                results.append(res)
                if progress:
                    progress(k + 1, n_starts, res)
        except BaseException:  # Ctrl-C (or a failed start): stop now, not after the starts under way
            _stop_workers(pool)
            raise
        pool.shutdown()
    else:
        from threadpoolctl import threadpool_limits

        # one BLAS thread so that BLAS runs in this thread, where the flush-to-zero setting applies
        with threadpool_limits(limits=1, user_api="blas"), flush_to_zero():
            for k, job in enumerate(jobs):
                results.append(_run_start(job))
                if progress:
                    progress(k + 1, n_starts, results[-1])
    best = min(results, key=lambda r: r.nll)
    kernel = PAPER_KERNEL.with_theta(best.theta)
    ls_deg = None
    if frame is not None:
        m_lon, m_lat = frame.metres_per_degree()
        ls_deg = (kernel.lengthscales[0] / m_lon, kernel.lengthscales[1] / m_lat)
    return KernelFit(
        variance=kernel.variance,
        lengthscales_m=kernel.lengthscales,
        lengthscales_deg=ls_deg,
        nll=best.nll,
        noise_std=float(noise_std),
        n_points_per_day=[len(y) for _, y in days],
        starts=results,
        wall_time_s=time.perf_counter() - t0,
        frame_origin=(frame.lat0, frame.lon0) if frame is not None else None,
    )


LOCAL_LENGTHSCALE_BOUNDS_M = (20.0, 50_000.0)


def fit_local_kernel(
    X: np.ndarray, y: np.ndarray, noise_std: float, start: Matern, min_spread_m: float = 20.0
) -> tuple[Matern, float] | None:
    """(kernel, mean): the kernel of maximum likelihood (eq. 3) for samples y - mean at X, of start's kind
    (its nu), the mean their average, from `start` (warm: the last fit), at a fixed noise std; the
    online re-fit of a fleet's pooled samples.  None when the samples cannot tell the two length scales apart: positions
    spread less than `min_spread_m` (std) across their main axis (one vehicle's track is a line), or a
    length scale at its lower bound (20 m: the fit explains noise).  At the upper bound (50 km) the field is
    a plane over the samples, which the GP then is too."""
    X, y = np.asarray(X, dtype=float), np.asarray(y, dtype=float)
    if len(y) < 10:
        return None
    Xc = X - X.mean(axis=0)
    spread = np.sqrt(np.linalg.eigvalsh(Xc.T @ Xc / len(y)))  # std along the minor, then the major axis
    if spread[0] < min_spread_m:
        return None
    mean = float(y.mean())
    lo, hi = np.log(LOCAL_LENGTHSCALE_BOUNDS_M)
    v = max(float(np.var(y)), 1e-12)
    bounds = [(np.log(1e-4 * v), np.log(1e4 * v)), (lo, hi), (lo, hi)]
    x0 = np.clip(start.theta, [b[0] for b in bounds], [b[1] for b in bounds])
    res = minimize(day_nll_and_grad, x0, args=(Xc, y - mean, float(noise_std) ** 2, None, start), jac=True,
                   method="L-BFGS-B", bounds=bounds, options={"maxiter": 60})  # fmt: skip
    if not np.all(np.isfinite(res.x)) or res.fun >= _FAILED_NLL:
        return None
    if np.any(res.x[1:] <= lo + 1e-3):  # the shortest length scale allowed: fitting the noise
        return None
    return start.with_theta(res.x), mean


def training_days(
    da: xr.DataArray,
    mission_day,
    *,
    days_before: int = 3,
    n_points: int = 1000,
    frame: LocalFrame | None = None,
    seed: int = 0,
) -> tuple[list[tuple[np.ndarray, np.ndarray]], LocalFrame, list[str]]:
    """Training sets from the D days before mission_day: N random water points per day, in metres.

    Cells are drawn without replacement within a day and, as far as the grid allows, not reused
    across days (the paper's non-overlapping sub-datasets).  Returns (days, frame, day labels).
    """
    from ..data.loader import parse_day

    day_stamps = da["time"].values.astype("datetime64[D]")
    mission = parse_day(mission_day, f"{da.attrs.get('source_file', 'data')}: the mission day")
    earlier = np.flatnonzero(day_stamps < mission)
    if len(earlier) < days_before:
        raise InputError(
            f"{da.attrs.get('source_file', 'data')}: {days_before} days before {mission} are needed; "
            f"the data has {len(earlier)} ({', '.join(map(str, day_stamps[earlier])) or 'none'})"
        )
    chosen = earlier[-days_before:]
    if frame is None:
        frame = LocalFrame.centred_on(
            float(da.lon.min()), float(da.lon.max()), float(da.lat.min()), float(da.lat.max())
        )
    lon2, lat2 = np.meshgrid(da.lon.values, da.lat.values)
    gx, gy = frame.to_xy(lon2.ravel(), lat2.ravel())
    rng = np.random.default_rng(seed)
    used = np.zeros(gx.size, dtype=bool)
    out, labels = [], []
    for k in chosen:
        values = da.values[k].ravel()
        water = np.flatnonzero(np.isfinite(values))
        if len(water) == 0:
            raise InputError(f"{da.attrs.get('source_file', 'data')}: day {day_stamps[k]} has no water cells")
        order = water[np.lexsort((rng.random(len(water)), used[water]))]  # unused cells first, random within
        pick = order[: min(n_points, len(order))]
        used[pick] = True
        out.append((np.column_stack([gx[pick], gy[pick]]), values[pick].astype(float)))
        labels.append(str(day_stamps[k]))
    return out, frame, labels


# ---------------------------------------------------------------------------------------------- time
def matern32_time(dt_s, tau_s: float) -> np.ndarray:
    """The Matern 3/2 correlation in time, (1 + r) exp(-r) with r = sqrt(3) |dt| / tau."""
    r = np.sqrt(3.0) * np.abs(np.asarray(dt_s, dtype=float)) / tau_s
    return (1.0 + r) * np.exp(-r)


@dataclass
class TimeScaleFit:
    """A separable space-time kernel k_s(x, x') k_t(t - t') fitted on images of several days: the spatial
    kernel held, the time length scale tau by maximum likelihood over the days jointly."""

    tau_s: float
    nll: float
    nll_independent_days: float  # tau -> 0: the days independent (what train_kernel assumes)
    nll_persistent: float  # tau -> infinity: one field, the days its noisy repeats
    n_cells: int
    day_times_s: list[float]

    def correlation(self, dt_s) -> np.ndarray:
        return matern32_time(dt_s, self.tau_s)


def _space_time_nll(Ks: np.ndarray, Kt: np.ndarray, y: np.ndarray, noise_var: float) -> float:
    K = np.kron(Kt, Ks)
    K[np.diag_indices_from(K)] += noise_var
    L, info = lapack.dpotrf(K, lower=1, clean=1)
    if info != 0:
        return _FAILED_NLL
    a = lapack.dpotrs(L, y, lower=1)[0]
    return float(0.5 * y @ a + np.sum(np.log(np.diag(L))) + 0.5 * len(y) * LOG_2PI)


def fit_time_scale(
    X: np.ndarray, Y: np.ndarray, day_times_s, kernel: Matern, noise_std: float, bounds_s=(600.0, 1e8)
) -> TimeScaleFit:
    """tau of k_t by maximum likelihood: X (n, 2) cells (metres) seen on every day, Y (days, n) their
    values, day_times_s the days' times.  The spatial kernel is the one trained per day (train_kernel)."""
    from scipy.optimize import minimize_scalar

    X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
    t = np.asarray(day_times_s, dtype=float)
    if Y.shape != (t.size, len(X)) or t.size < 2 or not np.all(np.isfinite(Y)):
        raise InputError("fit_time_scale needs finite Y (days >= 2, n) for X (n, 2) and one time per day")
    Ks, y, nv = kernel(X), Y.ravel(), float(noise_std) ** 2
    dt = np.subtract.outer(t, t)

    def nll(log_tau: float) -> float:
        return _space_time_nll(Ks, matern32_time(dt, np.exp(log_tau)), y, nv)

    res = minimize_scalar(nll, bounds=np.log(bounds_s), method="bounded", options={"xatol": 1e-3})
    return TimeScaleFit(
        tau_s=float(np.exp(res.x)),
        nll=float(res.fun),
        nll_independent_days=_space_time_nll(Ks, np.eye(t.size), y, nv),
        nll_persistent=_space_time_nll(Ks, np.ones((t.size, t.size)) + 1e-9 * np.eye(t.size), y, nv),
        n_cells=len(X),
        day_times_s=[float(v) for v in t],
    )


def time_scale_cells(
    da: xr.DataArray, mission_day, *, days_before: int = 3, n_cells: int = 400, frame: LocalFrame, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X (n, 2) m, Y (days, n), day times (s)) for fit_time_scale: n random cells with a value on every
    one of the days_before days before mission_day (the same cells each day, so the days can be compared)."""
    from ..data.loader import parse_day

    stamps = da["time"].values
    source = da.attrs.get("source_file", "data")
    earlier = np.flatnonzero(stamps.astype("datetime64[D]") < parse_day(mission_day, f"{source}: the mission day"))
    earlier = earlier[-days_before:]
    if earlier.size < 2:
        raise InputError(f"{source}: the time scale needs 2 or more days before {mission_day}")
    values = da.values[earlier].reshape(earlier.size, -1).astype(float)
    seen = np.flatnonzero(np.all(np.isfinite(values), axis=0))
    if seen.size < 10:
        raise InputError(f"{source}: fewer than 10 cells have a value on every day")
    pick = np.random.default_rng(seed).choice(seen, min(n_cells, seen.size), replace=False)
    lon2, lat2 = np.meshgrid(da.lon.values, da.lat.values)
    gx, gy = frame.to_xy(lon2.ravel()[pick], lat2.ravel()[pick])
    t_s = (stamps[earlier] - stamps[earlier[0]]) / np.timedelta64(1, "s")
    return np.column_stack([gx, gy]), values[:, pick], t_s.astype(float)
