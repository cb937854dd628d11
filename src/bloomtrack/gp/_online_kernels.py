"""Compiled inner loops of the sliding-window GP (numba): one push is one call, a few passes over the factor.

Each function works on the SlidingWindowGP's buffers in place; the algorithm is described in
online.py.  L is the lower Cholesky factor, C-ordered, so a row's entries left of the diagonal are
contiguous; unused rows and columns hold the identity.  Buffers, packed so that a call from Python
passes few arguments (numba's dispatch cost grows with each one):

- Py (window, 3): the samples' x, y (metres) and value, by buffer index;
- slot (window,): the slot (push count mod window) of the sample at each buffer index;
- K_slots (window, window): the kernel matrix over the held samples, by slot (rebuilds reuse it);
- work (4, window): kernel column, c = L^-1 k, and two scratch rows;
- fp: inv_l0, inv_l1, variance, m0, m1 (diagonal of M, eq. 2), variance + noise^2, min pivot^2,
  noise^2; then out: the gradient at the last pushed position from the samples before it (2), the
  entries (00, 01, 11) of W^T W, W = L^-1 G (its posterior covariance is variance M - W^T W), and the
  posterior mean and variance of the field there (solve_columns: from the samples before it, c . z and
  variance - c . c; push_sample: with the pushed sample too);
- st: m (samples held), r (length of the reversed segment R), pushes, jitter events, rebuild_every.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# indices into fp and st
INV_L0, INV_L1, VARIANCE, M0, M1, DIAG, MIN_PIVOT2, NOISE_VAR, GRAD0, GRAD1, WW00, WW01, WW11 = range(13)
PRED_MEAN, PRED_VAR, SMOOTH = 13, 14, 15  # SMOOTH: 0 for Matern 3/2, 1 for Matern 5/2 (inv_l, m scaled to it)
M, R, PUSHES, JITTER, REBUILD_EVERY = range(5)

_FAST = {"reassoc", "contract"}  # reassociation lets the dot products vectorise; NaN semantics kept


@njit(cache=True, fastmath=_FAST)
def _offset(Py, i, x0, x1, inv_l0, inv_l1):
    """(x - p_i) and the scaled distance r = |(x - p_i) inv_l| of row i."""
    d0 = x0 - Py[i, 0]
    d1 = x1 - Py[i, 1]
    s0 = d0 * inv_l0
    s1 = d1 * inv_l1
    return d0, d1, np.sqrt(s0 * s0 + s1 * s1)


@njit(cache=True, fastmath=_FAST)
def _rhs(Py, i, x0, x1, inv_l0, inv_l1, variance, m0, m1):
    """Row i of the four right-hand sides: k(p_i, x), y_i and dk(x, p_i)/dx (eqs. 1-2, 9), Matern 3/2."""
    d0, d1, r = _offset(Py, i, x0, x1, inv_l0, inv_l1)
    e = variance * np.exp(-r)
    return e * (1.0 + r), Py[i, 2], -e * m0 * d0, -e * m1 * d1


@njit(cache=True, fastmath=_FAST)
def _rhs52(Py, i, x0, x1, inv_l0, inv_l1, variance, m0, m1):
    """_rhs for the Matern 5/2 kernel (inv_l = sqrt(5) / l, m = 5 / (3 l^2)): k = variance (1 + r + r^2 / 3) e^-r,
    dk/dx = -variance (1 + r) e^-r m (x - p)."""
    d0, d1, r = _offset(Py, i, x0, x1, inv_l0, inv_l1)
    e = variance * np.exp(-r)
    g = e * (1.0 + r)
    return e * (1.0 + r + r * r / 3.0), Py[i, 2], -g * m0 * d0, -g * m1 * d1


@njit(cache=True, fastmath=_FAST)
def solve_columns(L, Py, m, x0, x1, fp, work):
    """Forward-substitute [k(P, x), y, dk/dx0, dk/dx1] through the leading m x m block of L, fused.

    Writes work[0] = k(P, x), work[1] = c = L^-1 k; returns (c . c, grad), grad = (L^-1 G)^T (L^-1 y),
    the GP mean gradient at x from the first m samples (eq. 10); fp[WW00:WW11+1] = the entries of W^T W,
    W = L^-1 G, for the gradient's posterior covariance; fp[PRED_MEAN], fp[PRED_VAR] = the field's posterior
    mean and variance at x from the first m samples (eqs. 4-5).  Rows go in pairs: the pair shares
    the loads of the solved prefix, about 20 % faster than one row at a time.
    """
    inv_l0, inv_l1, variance, m0, m1 = fp[INV_L0], fp[INV_L1], fp[VARIANCE], fp[M0], fp[M1]
    smooth = fp[SMOOTH] != 0.0
    kraw = work[0]
    c = work[1]
    z = np.empty(m)
    w0 = np.empty(m)
    w1 = np.empty(m)
    i = 0
    while i < m:
        pair = i + 1 < m
        if smooth:
            ka, ya, ga0, ga1 = _rhs52(Py, i, x0, x1, inv_l0, inv_l1, variance, m0, m1)
        else:
            ka, ya, ga0, ga1 = _rhs(Py, i, x0, x1, inv_l0, inv_l1, variance, m0, m1)
        kraw[i] = ka
        if pair:
            if smooth:
                kb, yb, gb0, gb1 = _rhs52(Py, i + 1, x0, x1, inv_l0, inv_l1, variance, m0, m1)
            else:
                kb, yb, gb0, gb1 = _rhs(Py, i + 1, x0, x1, inv_l0, inv_l1, variance, m0, m1)
            kraw[i + 1] = kb
            for j in range(i):
                la = L[i, j]
                lb = L[i + 1, j]
                cj, zj, u0, u1 = c[j], z[j], w0[j], w1[j]
                ka -= la * cj
                ya -= la * zj
                ga0 -= la * u0
                ga1 -= la * u1
                kb -= lb * cj
                yb -= lb * zj
                gb0 -= lb * u0
                gb1 -= lb * u1
        else:
            for j in range(i):
                la = L[i, j]
                ka -= la * c[j]
                ya -= la * z[j]
                ga0 -= la * w0[j]
                ga1 -= la * w1[j]
        lii = L[i, i]
        c[i] = ka / lii
        z[i] = ya / lii
        w0[i] = ga0 / lii
        w1[i] = ga1 / lii
        if pair:
            lb = L[i + 1, i]
            lii = L[i + 1, i + 1]
            c[i + 1] = (kb - lb * c[i]) / lii
            z[i + 1] = (yb - lb * z[i]) / lii
            w0[i + 1] = (gb0 - lb * w0[i]) / lii
            w1[i + 1] = (gb1 - lb * w1[i]) / lii
        i += 2
    a0 = 0.0
    a1 = 0.0
    cc = 0.0
    for i in range(m):
        a0 += w0[i] * z[i]
        a1 += w1[i] * z[i]
        cc += c[i] * c[i]
    q00 = 0.0
    q01 = 0.0
    q11 = 0.0
    for i in range(m):  # a loop of its own: the one above keeps its summation order (the same floats as before)
        q00 += w0[i] * w0[i]
        q01 += w0[i] * w1[i]
        q11 += w1[i] * w1[i]
    fp[WW00] = q00
    fp[WW01] = q01
    fp[WW11] = q11
    mean = 0.0
    for i in range(m):  # the posterior mean at x (eq. 4: k^T (K + s^2 I)^-1 y = c . z), again a loop of its own
        mean += c[i] * z[i]
    fp[PRED_MEAN] = mean
    fp[PRED_VAR] = variance - cc
    return cc, a0, a1


@njit(cache=True, fastmath=_FAST)
def solve_kernel_column(L, Py, m, x0, x1, fp, work):
    """solve_columns for the kernel column alone: work[0] = k(P, x), work[1] = c = L^-1 k; returns c . c.
    A push that needs no gradient (another vehicle's sample) does a quarter of the fused solve's arithmetic.  The
    operations on k are those of solve_columns, but compiled on their own they vectorise differently: c can
    differ from solve_columns' in its last bits (round-off, 1e-15 of L's entries)."""
    inv_l0, inv_l1, variance, m0, m1 = fp[INV_L0], fp[INV_L1], fp[VARIANCE], fp[M0], fp[M1]
    smooth = fp[SMOOTH] != 0.0
    kraw = work[0]
    c = work[1]
    i = 0
    while i < m:
        pair = i + 1 < m
        if smooth:
            ka = _rhs52(Py, i, x0, x1, inv_l0, inv_l1, variance, m0, m1)[0]
        else:
            ka = _rhs(Py, i, x0, x1, inv_l0, inv_l1, variance, m0, m1)[0]
        kraw[i] = ka
        if pair:
            if smooth:
                kb = _rhs52(Py, i + 1, x0, x1, inv_l0, inv_l1, variance, m0, m1)[0]
            else:
                kb = _rhs(Py, i + 1, x0, x1, inv_l0, inv_l1, variance, m0, m1)[0]
            kraw[i + 1] = kb
            for j in range(i):
                cj = c[j]
                ka -= L[i, j] * cj
                kb -= L[i + 1, j] * cj
        else:
            for j in range(i):
                ka -= L[i, j] * c[j]
        c[i] = ka / L[i, i]
        if pair:
            c[i + 1] = (kb - L[i + 1, i] * c[i]) / L[i + 1, i + 1]
        i += 2
    cc = 0.0
    for i in range(m):
        cc += c[i] * c[i]
    return cc


@njit(cache=True, fastmath=_FAST)
def delete_row(L, Py, slot, m, k):
    """Remove sample k of m: a rank-one update of the t = m - k - 1 rows after it, then shift them up.

    Deleting row and column k leaves L33' L33'^T = L33 L33^T + l l^T (l = L[k+1:, k]) for the rows
    after k: the classic Cholesky update by rotations, O(t^2), column by column (each column's row
    loop is independent).  The update only raises pivots, so it needs no jitter.
    """
    t = m - k - 1
    b = k + 1
    if t > 0:
        x = np.empty(t)
        for i in range(t):
            x[i] = L[b + i, k]
        for j in range(t):
            a = L[b + j, b + j]
            xj = x[j]
            rr = np.sqrt(a * a + xj * xj)
            cj = rr / a
            sj = xj / a
            inv_c = 1.0 / cj
            L[b + j, b + j] = rr
            for i in range(j + 1, t):
                lij = (L[b + i, b + j] + sj * x[i]) * inv_c
                L[b + i, b + j] = lij
                x[i] = cj * x[i] - sj * lij
        for i in range(k, m - 1):  # rows after k move up one and their columns after k left one
            for j in range(k):
                L[i, j] = L[i + 1, j]
            for j in range(k, i + 1):
                L[i, j] = L[i + 1, j + 1]
            Py[i, 0] = Py[i + 1, 0]
            Py[i, 1] = Py[i + 1, 1]
            Py[i, 2] = Py[i + 1, 2]
            slot[i] = slot[i + 1]
    for j in range(L.shape[1]):
        L[m - 1, j] = 0.0
        L[j, m - 1] = 0.0
    L[m - 1, m - 1] = 1.0


@njit(cache=True, fastmath=_FAST)
def push_sample(L, Py, slot, K_slots, work, fp, st, x0, x1, value, gradient=True):
    """One push: drop the oldest if full, append (x, value) as the last row of L; returns True when a
    rebuild is due.  With gradient, fp[GRAD0:GRAD1+1] gets the mean gradient at x from the samples before
    it (and fp[WW00:WW11+1] its W^T W) and fp[PRED_MEAN], fp[PRED_VAR] the field's posterior mean and
    variance at x with this sample; without, they are left as they were."""
    cap = L.shape[0]
    m = st[M]
    r = st[R]
    if m == cap:  # the oldest is the last of R (or the first of N if R is empty)
        k = r - 1 if r > 0 else 0
        delete_row(L, Py, slot, m, k)
        m -= 1
        if k < r:
            r -= 1
    d2 = fp[DIAG]
    g0 = fp[GRAD0]
    g1 = fp[GRAD1]
    if m > 0:
        if gradient:
            cc, g0, g1 = solve_columns(L, Py, m, x0, x1, fp, work)
        else:
            cc = solve_kernel_column(L, Py, m, x0, x1, fp, work)
        d2 -= cc
        c = work[1]
        for j in range(m):
            L[m, j] = c[j]
    elif gradient:
        g0 = 0.0
        g1 = 0.0
        fp[PRED_MEAN] = 0.0
        fp[PRED_VAR] = fp[VARIANCE]
    if gradient:  # the field at x with this sample too: the prediction updated by it (a scalar Kalman step)
        var = max(fp[PRED_VAR], 0.0)
        s2 = fp[NOISE_VAR]
        gain = var / (var + s2) if var + s2 > 0.0 else 0.0
        fp[PRED_MEAN] += gain * (value - fp[PRED_MEAN])
        fp[PRED_VAR] = (1.0 - gain) * var
    if d2 < fp[MIN_PIVOT2]:
        d2 = fp[MIN_PIVOT2]
        st[JITTER] += 1
    L[m, m] = np.sqrt(d2)
    new_slot = st[PUSHES] % cap
    kraw = work[0]
    for j in range(m):
        s = slot[j]
        K_slots[new_slot, s] = kraw[j]
        K_slots[s, new_slot] = kraw[j]
    K_slots[new_slot, new_slot] = fp[VARIANCE]
    slot[m] = new_slot
    Py[m, 0] = x0
    Py[m, 1] = x1
    Py[m, 2] = value
    fp[GRAD0] = g0
    fp[GRAD1] = g1
    st[M] = m + 1
    st[R] = r
    st[PUSHES] += 1
    return m + 1 - r > st[REBUILD_EVERY]


@njit(cache=True)
def reorder_for_rebuild(Py, slot, st):
    """Reorder the held samples as R = all but the newest, newest first, then the newest (st[R] = m - 1)."""
    m = st[M]
    r = st[R]
    chrono = np.empty(m, dtype=np.int64)  # buffer indices, oldest first: R reversed, then N
    for i in range(r):
        chrono[i] = r - 1 - i
    for i in range(r, m):
        chrono[i] = i
    Pn = np.empty((m, 3))
    sn = np.empty(m, dtype=np.int64)
    for i in range(m):
        o = chrono[m - 2 - i] if i < m - 1 else chrono[m - 1]
        Pn[i, 0] = Py[o, 0]
        Pn[i, 1] = Py[o, 1]
        Pn[i, 2] = Py[o, 2]
        sn[i] = slot[o]
    for i in range(m):
        Py[i, 0] = Pn[i, 0]
        Py[i, 1] = Pn[i, 1]
        Py[i, 2] = Pn[i, 2]
        slot[i] = sn[i]
    st[R] = m - 1


@njit(cache=True)
def load_kernel_block(L, slot, K_slots, m, diag_add):
    """L's leading m x m lower triangle = K + diag_add I in buffer order, zero above, identity elsewhere:
    ready for an in-place Cholesky."""
    cap = L.shape[0]
    for i in range(cap):
        for j in range(cap):
            L[i, j] = 0.0
    for i in range(m):
        si = slot[i]
        for j in range(i + 1):
            L[i, j] = K_slots[si, slot[j]]
        L[i, i] += diag_add
    for i in range(m, cap):
        L[i, i] = 1.0
