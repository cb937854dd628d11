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
  L33' L33'^T = L33 L33^T + l l^T, of size |N| (not n): a small Cholesky.
- Rebuild: every `rebuild_every` pushes the factor is rebuilt (LAPACK) from the kernel matrix, kept
  by slot, in the R-then-N order, which keeps |N| small and bounds round-off drift.  A pivot that
  round-off or a stationary vehicle's repeated positions pushes below `min_pivot_rel * (variance + s^2)`
  is raised to it, and a rebuild that does not factorise gets growing diagonal jitter: added jitter,
  never an exception.

The per-push loops are compiled with numba (_online_kernels.py); unused rows and columns of the
fixed-size buffer hold the identity.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas, lapack

from ._online_kernels import delete_row, solve_columns
from .kernels import SQRT3, Matern32


class SlidingWindowGP:
    """GP posterior over the most recent `window` samples (positions in metres, values in mg m-3)."""

    def __init__(self, kernel: Matern32, noise_std: float, window: int = 200,
                 rebuild_every: int | None = None, min_pivot_rel: float = 1e-12) -> None:
        if window < 2:
            raise ValueError(f"window must be >= 2; got {window}")
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0; got {noise_std}")
        self.kernel = kernel
        self.noise_std = float(noise_std)
        self.window = cap = int(window)
        self.rebuild_every = int(rebuild_every) if rebuild_every else max(1, min(32, cap // 2))
        self._noise_var = self.noise_std ** 2
        self._inv_scale = SQRT3 / np.asarray(kernel.lengthscales)        # sqrt(3) / l
        self._m_diag = 3.0 / np.square(np.asarray(kernel.lengthscales))    # diagonal of M (eq. 2)
        self._diag = kernel.variance + self._noise_var
        self._min_pivot2 = max(min_pivot_rel * self._diag, 1e-300)
        self._P = np.zeros((cap, 2))
        self._y = np.zeros(cap)
        self._L = np.eye(cap)                   # C order: a row left of the diagonal is contiguous
        self._kraw = np.zeros(cap)
        self._c = np.zeros(cap)
        self._grad = np.zeros(2)
        # kernel matrix over the held samples by slot (slot = push count mod window): rebuilds reuse it
        self._K_slots = np.zeros((cap, cap))
        self._slot = np.zeros(cap, dtype=int)      # slot of the sample at each buffer index
        self.m = 0          # samples held
        self.r = 0          # length of the reverse-ordered segment R at the front
        self.pushes = 0
        self.jitter_events = 0
        self.rebuilds = 0
        self._grad_at: np.ndarray | None = None
        self._grad_cached = np.zeros(2)

    # ----------------------------------------------------------------------------- state
    @property
    def n(self) -> int:
        return self.m

    @property
    def is_full(self) -> bool:
        return self.m == self.window

    def _chrono_order(self) -> np.ndarray:
        """Buffer indices of the held samples, oldest first."""
        return np.r_[np.arange(self.r - 1, -1, -1), np.arange(self.r, self.m)].astype(int)

    @property
    def positions(self) -> np.ndarray:
        """The window's positions, oldest first."""
        return self._P[self._chrono_order()].copy()

    @property
    def values(self) -> np.ndarray:
        """The window's values, oldest first."""
        return self._y[self._chrono_order()].copy()

    def _solve(self, x: np.ndarray, m: int) -> float:
        """c = L^-1 k(P, x), kraw = k(P, x), grad from the first m samples; returns c . c."""
        inv = self._inv_scale
        return solve_columns(self._L, self._P, self._y, m, float(x[0]), float(x[1]), float(inv[0]), float(inv[1]),
                             self.kernel.variance, float(self._m_diag[0]), float(self._m_diag[1]),
                             self._kraw, self._c, self._grad)

    # ----------------------------------------------------------------------------- updates
    def push(self, x, y: float) -> None:
        """Add one sample at position x (2,), dropping the oldest when the window is full."""
        x = np.array(x, dtype=float).reshape(2)
        if self.m == self.window:
            self._delete(self.r - 1 if self.r > 0 else 0)
        m = self.m
        if m:
            cc = self._solve(x, m)
            self._grad_cached = self._grad.copy()       # gradient at x from the samples before it
            d2 = self._diag - cc
            self._L[m, :m] = self._c[:m]
        else:
            self._grad_cached = np.zeros(2)
            d2 = self._diag
        if d2 < self._min_pivot2:
            d2 = self._min_pivot2
            self.jitter_events += 1
        self._L[m, m] = np.sqrt(d2)
        slot = self.pushes % self.window
        if m:
            others = self._slot[:m]
            self._K_slots[slot, others] = self._kraw[:m]
            self._K_slots[others, slot] = self._kraw[:m]
        self._K_slots[slot, slot] = self.kernel.variance
        self._slot[m] = slot
        self._P[m] = x
        self._y[m] = float(y)
        self.m = m + 1
        self.pushes += 1
        self._grad_at = x
        if self.m - self.r > self.rebuild_every:
            self.rebuild()

    def _delete(self, k: int) -> None:
        """Remove the sample at buffer index k; refactorise only the rows after it."""
        self.jitter_events += delete_row(self._L, self._P, self._y, self._slot, self.m, k, self._min_pivot2)
        self.m -= 1
        if k < self.r:
            self.r -= 1
        self._grad_at = None

    def rebuild(self) -> None:
        """Refactorise from the kernel matrix, samples reordered R (older, reversed) then the newest."""
        m = self.m
        if m == 0:
            return
        order = self._chrono_order()
        order = np.r_[order[:-1][::-1], order[-1]]
        self._P[:m] = self._P[order]
        self._y[:m] = self._y[order]
        self._slot[:m] = self._slot[order]
        slots = self._slot[:m]
        K = self._K_slots[np.ix_(slots, slots)]
        K[np.diag_indices(m)] += self._noise_var
        jitter = 0.0
        for _ in range(40):
            A = np.asfortranarray(K)
            if jitter:
                A = A + jitter * np.eye(m)
            Lm, info = lapack.dpotrf(A, lower=1, clean=1)
            if info == 0:
                break
            jitter = max(10.0 * jitter, self._min_pivot2)
            self.jitter_events += 1
        else:  # pragma: no cover - only a kernel matrix with NaN gets here
            raise np.linalg.LinAlgError("SlidingWindowGP: the window does not factorise even with jitter")
        L = self._L
        L[:] = 0.0
        L[np.diag_indices(self.window)] = 1.0
        L[:m, :m] = Lm
        self.r = m - 1
        self.rebuilds += 1

    def reset(self) -> None:
        self.m = self.r = 0
        self._L[:] = np.eye(self.window)
        self._grad_at = None

    # ----------------------------------------------------------------------------- predictions
    def gradient(self, x) -> np.ndarray:
        """Gradient of the posterior mean at x from the window's samples except the newest (eqs. 9-10).

        grad = sum_j dk(x, p_j)/dx alpha_j,  dk/dx = -variance exp(-r) M (x - p_j),  computed as
        (L^-1 G)^T (L^-1 y) on the leading block of L.  Zeros while fewer than two samples are held.
        """
        x = np.asarray(x, dtype=float).reshape(2)
        at = self._grad_at
        if at is not None and x[0] == at[0] and x[1] == at[1]:
            return self._grad_cached.copy()
        m = self.m - 1
        if m < 1:
            return np.zeros(2)
        self._solve(x, m)
        return self._grad.copy()

    def _alpha(self) -> np.ndarray:
        m = self.m
        z = np.zeros(self.window)
        z[:m] = self._y[:m]
        LT = self._L.T                          # Fortran-ordered view of L^T (upper triangular)
        z = blas.dtrsv(LT, z, lower=0, trans=1)  # L z = y
        return blas.dtrsv(LT, z, lower=0)[:m]    # L^T alpha = z

    def mean(self, X) -> np.ndarray:
        """Posterior mean (eq. 4) at points X (N, 2) from all samples in the window."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if self.m == 0:
            return np.zeros(len(X))
        return self.kernel(X, self._P[: self.m]) @ self._alpha()

    def variance(self, X) -> np.ndarray:
        """Posterior variance of the latent field (eq. 5) at points X from all samples in the window."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        prior = self.kernel.diag(X)
        m = self.m
        if m == 0:
            return prior
        V = lapack.dtrtrs(np.array(self._L[:m, :m]), self.kernel(self._P[:m], X), lower=1)[0]
        return np.maximum(prior - np.sum(V * V, axis=0), 0.0)
