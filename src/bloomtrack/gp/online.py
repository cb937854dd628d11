"""The online sliding-window GP: the vehicle's last n samples, its posterior mean and mean gradient.

The Cholesky factor L of (K + s^2 I) over the window is kept current incrementally, O(n^2) a push:

- Order.  Samples are held as two segments: R, the older samples in reverse time order (newest of
  them first), then N, the samples pushed since, in time order.  The newest sample is always last,
  so the factor of "the window except the newest sample", which the paper's gradient uses
  (eqs. 9-10), is the leading block of L at no cost.  The oldest sample is the last of R.
- Append (a push): one fused forward substitution of four right-hand sides (the kernel column, the
  samples and the two kernel-gradient columns) gives the new row and the gradient at the pushed
  position, so `push` then `gradient` at that position is one pass over L.
- Drop the oldest: deleting row/column k of L leaves the rows after k to refactorise,
  L33' L33'^T = L33 L33^T + l l^T, of size |N| (not n): a rank-one Cholesky update, O(|N|^2).
- Rebuild: every `rebuild_every` pushes the factor is rebuilt (LAPACK) from the kernel matrix, kept
  by slot, in the R-then-N order, which keeps |N| small and bounds round-off drift.  A pivot that
  round-off or a stationary vehicle's repeated positions pushes below `min_pivot_rel * (variance + s^2)`
  is raised to it, and a rebuild that does not factorise gets growing diagonal jitter: added jitter,
  never an exception.

A push is one call of a numba-compiled function (_online_kernels.py); unused rows and columns of
the fixed-size buffer hold the identity.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import blas, lapack

from ..errors import InputError
from . import _online_kernels as _k
from .kernels import SQRT3, SQRT5, Matern


def nearest_psd_2x2(c00: float, c01: float, c11: float) -> tuple[float, float, float]:
    """The symmetric 2x2 matrix (c00, c01; c01, c11) if it is positive semi-definite, else the nearest one that
    is (its negative eigenvalues set to 0): a covariance that rounding has left indefinite."""
    if c00 >= 0.0 and c11 >= 0.0 and c00 * c11 >= c01 * c01:
        return c00, c01, c11
    mean, half = 0.5 * (c00 + c11), 0.5 * (c00 - c11)
    r = math.hypot(half, c01)
    big, small = max(mean + r, 0.0), max(mean - r, 0.0)
    cos2, sin2 = (half / r, c01 / r) if r > 0 else (1.0, 0.0)  # cos and sin of twice the big axis' angle
    avg, diff = 0.5 * (big + small), 0.5 * (big - small)
    return avg + diff * cos2, diff * sin2, avg - diff * cos2


NOISE_WITHIN_PUSHES = 50  # a deferred noise level is taken at a rebuild at most this many pushes after the last


class SlidingWindowGP:
    """GP posterior over the most recent `window` samples (positions in metres, values in mg m-3)."""

    def __init__(
        self,
        kernel: Matern,
        noise_std: float,
        window: int = 200,
        rebuild_every: int | None = None,
        min_pivot_rel: float = 1e-12,
    ) -> None:
        if window < 2:
            raise InputError(f"window must be >= 2; got {window}")
        if noise_std < 0:
            raise InputError(f"noise_std must be >= 0; got {noise_std}")
        self.noise_std = float(noise_std)
        self.window = cap = int(window)
        # rebuild period: a rebuild costs ~n^3/3 flops once, a drop ~|N|^2 each push; on this machine 50 is the
        # fastest at n = 150 and 200, 100-200 at n = 600 (benchmarks/bench_gp.py --rebuild-sweep): n / 4, at least 50
        self.rebuild_every = int(rebuild_every) if rebuild_every else max(1, min(max(50, cap // 4), cap // 2))
        self.min_pivot_rel = float(min_pivot_rel)
        self._fp = np.zeros(16)  # the compiled kernels' parameters and outputs (see _online_kernels)
        self._load_kernel(kernel)
        self._apply_noise(self.noise_std)
        self._st = np.array([0, 0, 0, 0, self.rebuild_every], dtype=np.int64)
        self._Py = np.zeros((cap, 3))  # x, y, value by buffer index
        self._L = np.eye(cap)  # C order: a row left of the diagonal is contiguous
        self._work = np.zeros((4, cap))
        self._K_slots = np.zeros((cap, cap))  # kernel matrix by slot (push count mod window)
        self._slot = np.zeros(cap, dtype=np.int64)
        self.rebuilds = 0
        self._rebuild_jitter = 0
        self._pending_noise: float | None = None
        self._grad_at: tuple[float, float] | None = None

    # ----------------------------------------------------------------------------- state
    @property
    def m(self) -> int:
        """Samples held."""
        return int(self._st[_k.M])

    @property
    def r(self) -> int:
        """Length of the reverse-ordered segment R at the front of the buffer."""
        return int(self._st[_k.R])

    @property
    def pushes(self) -> int:
        return int(self._st[_k.PUSHES])

    @property
    def jitter_events(self) -> int:
        """Pivots raised to the minimum on append, plus rebuilds that needed added diagonal jitter."""
        return int(self._st[_k.JITTER]) + self._rebuild_jitter

    @property
    def n(self) -> int:
        return self.m

    @property
    def is_full(self) -> bool:
        return self._st[_k.M] == self.window

    def _chrono_order(self) -> np.ndarray:
        """Buffer indices of the held samples, oldest first."""
        r, m = self.r, self.m
        return np.r_[np.arange(r - 1, -1, -1), np.arange(r, m)].astype(int)

    @property
    def positions(self) -> np.ndarray:
        """The window's positions, oldest first."""
        return self._Py[self._chrono_order(), :2].copy()

    @property
    def values(self) -> np.ndarray:
        """The window's values, oldest first."""
        return self._Py[self._chrono_order(), 2].copy()

    # ----------------------------------------------------------------------------- updates
    def push(self, x, y: float) -> None:
        """Add one sample at position x (2,), dropping the oldest when the window is full."""
        x0, x1 = float(x[0]), float(x[1])
        if _k.push_sample(
            self._L, self._Py, self._slot, self._K_slots, self._work, self._fp, self._st, x0, x1, float(y)
        ):
            self.rebuild()
        self._grad_at = (x0, x1)

    def add(self, x0: float, x1: float, y: float) -> None:
        """push((x0, x1), y) without the gradient there (another vehicle's sample, which no step steers by):
        the kernel column alone is solved: 1.3x faster than push at n = 200 and 600 (benchmarks/bench_gp.py;
        a quarter of the arithmetic, but both passes are bound by reading L)."""
        if _k.push_sample(
            self._L, self._Py, self._slot, self._K_slots, self._work, self._fp, self._st, x0, x1, y, False
        ):
            self.rebuild()
        self._grad_at = None

    def push_gradient(self, x0: float, x1: float, y: float) -> tuple[float, float]:
        """push((x0, x1), y) and the mean gradient there from the samples before it (eqs. 9-10), in plain
        floats: one compiled call (the mission's per-step path)."""
        if _k.push_sample(self._L, self._Py, self._slot, self._K_slots, self._work, self._fp, self._st, x0, x1, y):
            self.rebuild()
        self._grad_at = (x0, x1)
        fp = self._fp
        return float(fp[_k.GRAD0]), float(fp[_k.GRAD1])

    def gradient_covariance(self) -> tuple[float, float, float]:
        """(c00, c01, c11): the posterior covariance of the mean gradient at the last pushed position, from the
        samples before it: variance M - W^T W with W = L^-1 dK/dx (M = diag(3 / l^2), eq. 2)."""
        fp = self._fp
        v = self.kernel.variance
        c00, c11 = v * self._m_diag[0] - float(fp[_k.WW00]), v * self._m_diag[1] - float(fp[_k.WW11])
        c01 = -float(fp[_k.WW01])
        # M - W^T W cancels where the samples pin the gradient down far below the prior (long length scales,
        # dense samples): rounding can leave it indefinite, which no covariance is
        return nearest_psd_2x2(c00, c01, c11)

    def value_at_last(self) -> tuple[float, float]:
        """(mean, variance) of the field at the last pushed position (push or push_gradient), the pushed sample
        included: the prediction from the samples before it (eqs. 4-5, from the same pass as the gradient),
        updated by that sample as a scalar Kalman step at the noise level the push used."""
        return float(self._fp[_k.PRED_MEAN]), float(self._fp[_k.PRED_VAR])

    def set_noise(self, noise_std: float, defer: bool = False) -> None:
        """A new noise std for every sample in the window: the factor is rebuilt now, or (defer) at the
        next scheduled rebuild, which then costs nothing extra (until then the old noise holds); a window
        that rebuilds less often than every NOISE_WITHIN_PUSHES pushes (n > 200) rebuilds that early."""
        if noise_std < 0 or not np.isfinite(noise_std):
            raise InputError(f"noise_std must be finite and >= 0; got {noise_std}")
        if defer:
            self._pending_noise = float(noise_std)
            self._st[_k.REBUILD_EVERY] = min(self.rebuild_every, NOISE_WITHIN_PUSHES)
            return
        self._apply_noise(float(noise_std))
        self.rebuild()

    def _load_kernel(self, kernel: Matern) -> None:
        """The kernel's parameters into fp: sqrt(3) / l, the variance and M's diagonal 3 / l^2 (eq. 2)."""
        self.kernel = kernel
        ls = np.asarray(kernel.lengthscales, dtype=float)
        smooth = kernel.nu == 2.5  # Matern 5/2: sqrt(5) / l and 5 / (3 l^2)
        if kernel.nu not in (1.5, 2.5):
            raise InputError(f"the online GP takes a Matern 3/2 or 5/2 kernel; got nu = {kernel.nu}")
        inv, m_diag = (SQRT5 / ls, 5.0 / 3.0 / np.square(ls)) if smooth else (SQRT3 / ls, 3.0 / np.square(ls))
        fp = self._fp
        fp[_k.INV_L0], fp[_k.INV_L1], fp[_k.VARIANCE] = inv[0], inv[1], kernel.variance
        fp[_k.M0], fp[_k.M1] = m_diag[0], m_diag[1]
        fp[_k.SMOOTH] = 1.0 if smooth else 0.0
        self._m_diag = (float(m_diag[0]), float(m_diag[1]))

    def set_kernel(self, kernel: Matern, value_shift: float = 0.0) -> None:
        """A new kernel for the window (re-fitted online), the held values shifted by value_shift (a new
        constant mean): the kernel matrix of the held samples is recomputed and the factor rebuilt now."""
        self._load_kernel(kernel)
        m = self.m
        self._Py[:m, 2] += value_shift
        s = self._slot[:m]
        self._K_slots[np.ix_(s, s)] = kernel(self._Py[:m, :2])
        self._apply_noise(self._pending_noise if self._pending_noise is not None else self.noise_std)
        self.rebuild()

    def _apply_noise(self, noise_std: float) -> None:
        self._pending_noise = None
        self.noise_std = float(noise_std)
        self._noise_var = self.noise_std**2
        self._diag = self.kernel.variance + self._noise_var
        self._min_pivot2 = max(self.min_pivot_rel * self._diag, 1e-300)
        fp = self._fp
        fp[_k.DIAG], fp[_k.MIN_PIVOT2], fp[_k.NOISE_VAR] = self._diag, self._min_pivot2, self._noise_var

    def rebuild(self) -> None:
        """Refactorise from the kernel matrix, samples reordered R (older, reversed) then the newest.

        LAPACK's dpotrf runs in place on L's memory: L (C order) seen as L^T in Fortran order is the
        upper factor that dpotrf(lower=0) writes.
        """
        if self._pending_noise is not None:
            self._apply_noise(self._pending_noise)
        self._st[_k.REBUILD_EVERY] = self.rebuild_every
        m = self.m
        if m == 0:
            return
        _k.reorder_for_rebuild(self._Py, self._slot, self._st)
        jitter = 0.0
        for _ in range(40):
            _k.load_kernel_block(self._L, self._slot, self._K_slots, m, self._noise_var + jitter)
            if m == self.window:
                _, info = lapack.dpotrf(self._L.T, lower=0, clean=0, overwrite_a=1)
            else:
                U, info = lapack.dpotrf(self._L[:m, :m].T, lower=0, clean=0)
                self._L[:m, :m] = U.T
            if info == 0:
                break
            jitter = max(10.0 * jitter, self._min_pivot2)
            self._rebuild_jitter += 1
        else:  # pragma: no cover - only a kernel matrix with NaN gets here
            raise np.linalg.LinAlgError("SlidingWindowGP: the window does not factorise even with jitter")
        self.rebuilds += 1

    def reset(self) -> None:
        self._st[_k.M] = self._st[_k.R] = 0
        self._L[:] = np.eye(self.window)
        self._grad_at = None

    # ----------------------------------------------------------------------------- predictions
    def gradient(self, x) -> np.ndarray:
        """Gradient of the posterior mean at x from the window's samples except the newest (eqs. 9-10).

        grad = sum_j dk(x, p_j)/dx alpha_j,  dk/dx = -variance exp(-r) M (x - p_j),  computed as
        (L^-1 G)^T (L^-1 y) on the leading block of L.  Zeros while fewer than two samples are held.
        """
        x0, x1 = float(x[0]), float(x[1])
        if self._grad_at == (x0, x1):
            return self._fp[_k.GRAD0 : _k.GRAD1 + 1].copy()
        m = self.m - 1
        if m < 1:
            return np.zeros(2)
        _, g0, g1 = _k.solve_columns(self._L, self._Py, m, x0, x1, self._fp, self._work)
        return np.array([g0, g1])

    def _alpha(self) -> np.ndarray:
        m = self.m
        z = np.zeros(self.window)
        z[:m] = self._Py[:m, 2]
        LT = self._L.T  # Fortran-ordered view of L^T (upper triangular)
        z = blas.dtrsv(LT, z, lower=0, trans=1)  # L z = y
        return blas.dtrsv(LT, z, lower=0)[:m]  # L^T alpha = z

    def mean(self, X) -> np.ndarray:
        """Posterior mean (eq. 4) at points X (N, 2) from all samples in the window."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if self.m == 0:
            return np.zeros(len(X))
        return self.kernel(X, self._Py[: self.m, :2]) @ self._alpha()

    def variance(self, X) -> np.ndarray:
        """Posterior variance of the latent field (eq. 5) at points X from all samples in the window."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        prior = self.kernel.diag(X)
        m = self.m
        if m == 0:
            return prior
        V = lapack.dtrtrs(np.array(self._L[:m, :m]), self.kernel(self._Py[:m, :2], X), lower=1)[0]
        return np.maximum(prior - np.sum(V * V, axis=0), 0.0)
