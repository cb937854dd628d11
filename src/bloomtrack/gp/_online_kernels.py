"""Compiled inner loops of the sliding-window GP (numba): one push is a few passes over the factor.

Each function works on the SlidingWindowGP's buffers in place; the algorithm is described in
online.py.  L is the lower Cholesky factor, C-ordered, so a row's entries left of the diagonal are
contiguous; unused rows and columns hold the identity.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath={"reassoc", "contract"})   # reassociation lets the dot products vectorise; NaN semantics kept
def solve_columns(L, P, y, m, x0, x1, inv_l0, inv_l1, variance, m0, m1, kraw, c, grad):
    """Forward-substitute [k(P, x), y, dk/dx0, dk/dx1] through the leading m x m block of L, fused.

    Writes kraw = k(P, x), c = L^-1 kraw and grad = (L^-1 G)^T (L^-1 y), the GP mean gradient at x from
    the first m samples (eq. 10); returns c . c.
    """
    z = np.empty(m)
    w0 = np.empty(m)
    w1 = np.empty(m)
    for i in range(m):
        d0 = x0 - P[i, 0]
        d1 = x1 - P[i, 1]
        s0 = d0 * inv_l0
        s1 = d1 * inv_l1
        r = np.sqrt(s0 * s0 + s1 * s1)
        e = variance * np.exp(-r)
        kc = e * (1.0 + r)
        kraw[i] = kc
        g0 = -e * m0 * d0
        g1 = -e * m1 * d1
        yy = y[i]
        for j in range(i):
            lij = L[i, j]
            kc -= lij * c[j]
            yy -= lij * z[j]
            g0 -= lij * w0[j]
            g1 -= lij * w1[j]
        lii = L[i, i]
        c[i] = kc / lii
        z[i] = yy / lii
        w0[i] = g0 / lii
        w1[i] = g1 / lii
    a0 = 0.0
    a1 = 0.0
    cc = 0.0
    for i in range(m):
        a0 += w0[i] * z[i]
        a1 += w1[i] * z[i]
        cc += c[i] * c[i]
    grad[0] = a0
    grad[1] = a1
    return cc


@njit(cache=True, fastmath={"reassoc", "contract"})   # reassociation lets the dot products vectorise; NaN semantics kept
def delete_row(L, P, y, slot, m, k, min_pivot2):
    """Remove sample k: refactorise the t = m - k - 1 rows after it (L33 L33^T + l l^T), shift the rest.

    Returns the number of pivots raised to min_pivot2 (added jitter).
    """
    t = m - k - 1
    jitter = 0
    if t > 0:
        A = np.empty((t, t))
        for a in range(t):
            for b in range(a + 1):
                s = L[k + 1 + a, k] * L[k + 1 + b, k]
                for q in range(b + 1):
                    s += L[k + 1 + a, k + 1 + q] * L[k + 1 + b, k + 1 + q]
                A[a, b] = s
        for j in range(t):                       # Cholesky of A, lower, in place
            s = A[j, j]
            for q in range(j):
                s -= A[j, q] * A[j, q]
            if s < min_pivot2:
                s = min_pivot2
                jitter += 1
            d = np.sqrt(s)
            A[j, j] = d
            for i in range(j + 1, t):
                s = A[i, j]
                for q in range(j):
                    s -= A[i, q] * A[j, q]
                A[i, j] = s / d
        for i in range(k, m - 1):                # rows after k move up one; their columns before k too
            for j in range(k):
                L[i, j] = L[i + 1, j]
            for j in range(k, i + 1):
                L[i, j] = A[i - k, j - k]
            P[i, 0] = P[i + 1, 0]
            P[i, 1] = P[i + 1, 1]
            y[i] = y[i + 1]
            slot[i] = slot[i + 1]
    for j in range(L.shape[1]):
        L[m - 1, j] = 0.0
        L[j, m - 1] = 0.0
    L[m - 1, m - 1] = 1.0
    return jitter
