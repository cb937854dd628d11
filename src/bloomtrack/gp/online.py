"""The online sliding-window GP: the vehicle's last n samples, its posterior mean and mean gradient.

The Cholesky factor L of (K + s^2 I) over the window is kept current incrementally, O(n^2) a push:

- Order.  Samples are held as two segments: R, the older samples in reverse time order (newest of
  them first), then N, the samples pushed since, in time order.  The newest sample is always last,
  so the factor of "the window except the newest sample", which the paper's gradient uses
  (eqs. 9-10), is the leading block of L at no cost.  The oldest sample is the last of R.
- Append (a push): one triangular solve gives the new row.  The same solve, with three more
  right-hand sides (the samples and the two kernel-gradient columns), gives the gradient at the
  pushed position, so `push` then `gradient` at that position costs one BLAS call.
- Drop the oldest: deleting row/column k of L leaves the rows after k to refactorise, a rank-one
  update L33' L33'^T = L33 L33^T + l l^T of size |N| (not n): a small Cholesky of that |N| x |N|
  matrix (the closed-form C1 update of Gill, Golub, Murray & Saunders 1974 is the fallback).
- Rebuild: every `rebuild_every` pushes the factor is rebuilt from the kernel matrix in the R-then-N
  order (which keeps |N| small and bounds round-off drift).  A pivot that round-off or a stationary
  vehicle's repeated positions pushes below `min_pivot_rel * (variance + s^2)` is raised to it, and a
  rebuild that does not factorise gets growing diagonal jitter: added jitter, never an exception.

Unused rows and columns of the fixed-size buffer hold the identity, so every BLAS call runs on the
whole contiguous buffer without copies; forward solves are causal, so the padding changes nothing.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas, lapack

from .kernels import SQRT3, Matern32


def cholesky_rank_one_update(L: np.ndarray, l: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of L L^T + l l^T (Gill et al. 1974, method C1, vectorised).

    L (L^T + ...) = L C C^T L^T with C C^T = I + p p^T, p = L^-1 l, and C has the closed form
    C_jj = sqrt(t_j / t_{j-1}),  C_ij = p_i p_j C_jj / t_j (i > j),  t_j = 1 + sum_{k<=j} p_k^2.
    Hence L' = L diag(C_jj - p_j q_j) + R diag(q),  q_j = p_j C_jj / t_j,  R_ij = sum_{k>=j} L_ik p_k.
    """
    t = len(l)
    if t == 0:
        return L.copy()
    p = lapack.dtrtrs(L, l, lower=1)[0]
    tt = 1.0 + np.cumsum(p * p)
    t_prev = np.empty_like(tt)
    t_prev[0] = 1.0
    t_prev[1:] = tt[:-1]
    dd = np.sqrt(tt / t_prev)
    q = p * dd / tt
    M = L * p
    R = np.cumsum(M[:, ::-1], axis=1)[:, ::-1]   # exactly zero above the diagonal, since L is lower
    return L * (dd - p * q) + R * q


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
        self._L = np.asfortranarray(np.eye(cap))
        self._rhs = np.zeros((cap, 4), order="F")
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

    # ----------------------------------------------------------------------------- kernel columns
    def _fill_rhs(self, x: np.ndarray, m: int) -> None:
        """rhs[:m] = [k(P, x), y, dk/dx_east, dk/dx_north] for the first m held samples; zeros below."""
        rhs = self._rhs
        diff = rhs[:m, 2:4]
        np.subtract(x, self._P[:m], out=diff)                 # x - p_j
        s = diff * self._inv_scale
        r = np.sqrt(np.einsum("ij,ij->i", s, s))
        e = np.exp(-r)
        e *= self.kernel.variance
        np.multiply(e, 1.0 + r, out=rhs[:m, 0])
        rhs[:m, 1] = self._y[:m]
        diff *= (-e)[:, None] * self._m_diag                  # -variance e^-r M (x - p_j)
        rhs[m:, :] = 0.0

    def _solve_rhs(self) -> np.ndarray:
        return blas.dtrsm(1.0, self._L, self._rhs, lower=1, overwrite_b=0)

    # ----------------------------------------------------------------------------- updates
    def push(self, x, y: float) -> None:
        """Add one sample at position x (2,), dropping the oldest when the window is full."""
        x = np.array(x, dtype=float).reshape(2)
        if self.m == self.window:
            self._delete(self.r - 1 if self.r > 0 else 0)
        m = self.m
        if m:
            self._fill_rhs(x, m)
            Z = self._solve_rhs()
            c = Z[:m, 0]
            self._grad_cached = Z[:m, 2:4].T @ Z[:m, 1]    # gradient at x from the samples before it
            d2 = self._diag - float(c @ c)
            self._L[m, :m] = c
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
            self._K_slots[slot, others] = self._rhs[:m, 0]
            self._K_slots[others, slot] = self._rhs[:m, 0]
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
        m, L = self.m, self._L
        if k < m - 1:
            # the t = m - k - 1 rows after k: factorise L33 L33^T + l l^T afresh (t <= rebuild_every,
            # so this small LAPACK call is cheaper than a rank-one update done in many array operations)
            L33 = L[k + 1:m, k + 1:m]
            l = L[k + 1:m, k]
            tail, info = lapack.dpotrf(L33 @ L33.T + l[:, None] * l, lower=1, clean=1)
            if info != 0:  # pragma: no cover - round-off only; the C1 update needs no pivot check
                tail = cholesky_rank_one_update(np.array(L33), np.array(l))
            L[k:m - 1, :k] = L[k + 1:m, :k]
            L[k:m - 1, k:m - 1] = tail
            self._P[k:m - 1] = self._P[k + 1:m]
            self._y[k:m - 1] = self._y[k + 1:m]
            self._slot[k:m - 1] = self._slot[k + 1:m]
        L[m - 1, :] = 0.0
        L[:, m - 1] = 0.0
        L[m - 1, m - 1] = 1.0
        self.m = m - 1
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
        self._fill_rhs(x, m)
        Z = self._solve_rhs()
        return Z[:m, 2:4].T @ Z[:m, 1]

    def _alpha(self) -> np.ndarray:
        m = self.m
        z = np.zeros(self.window)
        z[:m] = self._y[:m]
        z = blas.dtrsv(self._L, z, lower=1)
        return blas.dtrsv(self._L, z, lower=1, trans=1)[:m]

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
