"""The Matern kernel (3/2: the paper's, eqs. 1-2; or 5/2) with anisotropic length scales.

k(a, b) = variance (1 + r) exp(-r),  r = sqrt(3) |(a - b) / l|,  l = (l_0, l_1)   (nu = 3/2)

Like scikit-learn's kernels, it is a small object that evaluates K(A, B) and, on request, its
gradients: with respect to the first argument (for the GP mean gradient, eq. 9) and with respect to
the log-hyperparameters theta = log(variance, l_0, l_1) (for maximum-likelihood training, eq. 3).
Coordinates are whatever the caller passes: metres inside the library, degrees work too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

SQRT3 = np.sqrt(3.0)
# Beyond r = 40 the kernel is below 2e-16 of its variance: such entries are set to exactly 0 so that
# far-apart points (small trial length scales during training) never produce subnormal floats,
# whose arithmetic is ~100 times slower on x86 and made training crawl.
R_NEGLIGIBLE = 40.0


def _exp_neg(r: np.ndarray) -> np.ndarray:
    e = np.exp(-np.minimum(r, R_NEGLIGIBLE))
    e[r >= R_NEGLIGIBLE] = 0.0
    return e


SQRT5 = np.sqrt(5.0)
NUS = (1.5, 2.5)  # the smoothness values with closed forms here (as scikit-learn's Matern's fast paths)


@dataclass(frozen=True)
class Matern:
    """The Matern kernel of smoothness nu (1.5: the paper's 3/2, eqs. 1-2; 2.5: 5/2, twice differentiable,
    so its mean gradient is smoother: benchmarks/kernel_smoothness.py), anisotropic length scales:

    nu = 3/2:  k(a, b) = variance (1 + r) exp(-r),            r = sqrt(3) |(a - b) / l|
    nu = 5/2:  k(a, b) = variance (1 + r + r^2 / 3) exp(-r),  r = sqrt(5) |(a - b) / l|

    Its parameters are theta = log(variance, l_0, l_1) whatever nu (the optimiser's view: `theta`,
    `with_theta`, `grad_theta`)."""

    variance: float
    lengthscales: tuple[float, float]
    nu: float = 1.5

    def __post_init__(self) -> None:
        ls = tuple(float(v) for v in np.broadcast_to(np.asarray(self.lengthscales, dtype=float), (2,)))
        if not (self.variance > 0 and all(v > 0 for v in ls)):
            raise InputError(f"Matern needs variance > 0 and lengthscales > 0; got {self.variance}, {ls}")
        if self.nu not in NUS:
            raise InputError(f"Matern: nu = {self.nu}; expected one of {', '.join(map(str, NUS))}")
        object.__setattr__(self, "variance", float(self.variance))
        object.__setattr__(self, "lengthscales", ls)
        object.__setattr__(self, "nu", float(self.nu))

    @property
    def _smooth(self) -> bool:
        return self.nu == 2.5

    @property
    def _r2(self) -> float:
        """r^2 = _r2 |(a - b) / l|^2: 3 for nu = 3/2, 5 for 5/2."""
        return 5.0 if self._smooth else 3.0

    # -- parameters in log space (the optimiser's view) ------------------------------------------
    @property
    def theta(self) -> np.ndarray:
        """log(variance), log(l_0), log(l_1)."""
        return np.log([self.variance, *self.lengthscales])

    def with_theta(self, theta) -> Matern:
        """The same kernel (the same nu) with the parameters theta."""
        v, l0, l1 = np.exp(np.asarray(theta, dtype=float))
        return Matern(v, (l0, l1), self.nu)

    # -- evaluation ----------------------------------------------------------------------------
    def _scaled(self, A: np.ndarray) -> np.ndarray:
        return np.asarray(A, dtype=float) * ((SQRT5 if self._smooth else SQRT3) / np.asarray(self.lengthscales))

    def _r(self, A, B) -> np.ndarray:
        sa, sb = self._scaled(A), self._scaled(B)
        d2 = (sa[:, None, 0] - sb[None, :, 0]) ** 2 + (sa[:, None, 1] - sb[None, :, 1]) ** 2
        return np.sqrt(d2)

    def __call__(self, A, B=None) -> np.ndarray:
        """Covariance matrix K (len(A) x len(B)); B defaults to A (eq. 1)."""
        A = np.atleast_2d(A)
        B = A if B is None else np.atleast_2d(B)
        r = self._r(A, B)
        if self._smooth:
            return self.variance * (1.0 + r + r * r / 3.0) * _exp_neg(r)
        return self.variance * (1.0 + r) * _exp_neg(r)

    def diag(self, A) -> np.ndarray:
        return np.full(len(np.atleast_2d(A)), self.variance)

    def grad_first(self, A, B) -> np.ndarray:
        """d k(a, b) / d a, shape (len(A), len(B), 2) (eq. 9's kernel term):
        3/2: -variance exp(-r) M (a - b), M = diag(3 / l^2) (eq. 2);
        5/2: -variance (1 + r) exp(-r) M (a - b), M = diag(5 / (3 l^2))."""
        A = np.atleast_2d(np.asarray(A, dtype=float))
        B = np.atleast_2d(np.asarray(B, dtype=float))
        r = self._r(A, B)
        diff = A[:, None, :] - B[None, :, :]
        if self._smooth:
            m = 5.0 / 3.0 / np.square(np.asarray(self.lengthscales))
            return -self.variance * ((1.0 + r) * _exp_neg(r))[..., None] * diff * m
        m = 3.0 / np.square(np.asarray(self.lengthscales))
        return -self.variance * _exp_neg(r)[..., None] * diff * m

    def grad_theta(self, A) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """K(A, A) and (dK/dtheta_0, dK/dtheta_1, dK/dtheta_2), theta = log(variance, l_0, l_1)."""
        A = np.atleast_2d(np.asarray(A, dtype=float))
        sq0 = np.subtract.outer(A[:, 0], A[:, 0])
        sq0 *= sq0
        sq1 = np.subtract.outer(A[:, 1], A[:, 1])
        sq1 *= sq1
        return self.grad_theta_from_squares(sq0, sq1, overwrite=True)

    def grad_theta_from_squares(self, sq0: np.ndarray, sq1: np.ndarray, overwrite: bool = False):
        """grad_theta from the squared coordinate differences (a_d - b_d)^2, which training caches.

        dk/dlog(variance) = k;  dk/dlog(l_d) = dk/dr dr/dlog(l_d):
        3/2: variance e^-r 3 (a_d - b_d)^2 / l_d^2;  5/2: variance e^-r (1 + r) / 3 5 (a_d - b_d)^2 / l_d^2.
        Written in place: large temporaries cost page faults, which dominate on 1000-point days.
        """
        d0, d1, r, e = self._scaled_squares(sq0, sq1, overwrite)
        if self._smooth:
            t = r + 1.0
            t *= e
            t /= 3.0  # variance (1 + r) e^-r / 3
            d0 *= t
            d1 *= t
            r *= r
            r /= 3.0
            r *= e
            r += 3.0 * t  # K = variance (1 + r + r^2 / 3) e^-r
            return r, (r, d0, d1)
        r += 1.0
        r *= e  # K = variance (1 + r) e^-r
        d0 *= e
        d1 *= e
        return r, (r, d0, d1)

    def _scaled_squares(self, sq0: np.ndarray, sq1: np.ndarray, overwrite: bool):
        """_r2 (a_d - b_d)^2 / l_d^2 per axis (in sq0, sq1 when overwrite), r, and variance e^-r."""
        m0, m1 = self._r2 / np.square(np.asarray(self.lengthscales))
        d0 = np.multiply(sq0, m0, out=sq0 if overwrite else None)
        d1 = np.multiply(sq1, m1, out=sq1 if overwrite else None)
        r = d0 + d1
        np.sqrt(r, out=r)
        e = _exp_neg(r)
        e *= self.variance
        return d0, d1, r, e
