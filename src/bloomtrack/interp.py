"""Interpolants of a lon/lat grid (compiled): bicubic Hermite (C1, the default world) and bilinear.

Bicubic: in each cell, the bicubic Hermite patch through the four corners' values, first
derivatives and cross derivative, in index units.  A node's derivatives are the grid's central
differences, (v[i+1] - v[i-1]) / 2 (the Catmull-Rom choice); next to a NaN node (land, cloud) or the
grid's edge they are one-sided, and zero with no neighbour: every node has one set of derivatives
whatever cell asks, so the surface is C1 across cells and its exact derivative at a node is the
grid's central difference (what the paper's reference code takes as the true gradient,
numpy.gradient).  A cell with a NaN corner is NaN, as with the bilinear interpolant: the data's
footprint does not shrink.  Bilinear: the bilinear interpolant, whose derivative jumps at every cell
edge (the world of the earlier sessions).  Both return the value and its derivatives per degree of
lon and lat; a point off the grid (beyond eps degrees) is NaN.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def _diff(v: np.ndarray, axis: int) -> np.ndarray:
    """Derivative along axis in index units: central where both neighbours are finite, one-sided where
    one is, zero where none is (and NaN at NaN nodes)."""
    fwd = np.full(v.shape, np.nan)
    bwd = np.full(v.shape, np.nan)
    sl = [slice(None)] * v.ndim
    a, b = list(sl), list(sl)
    a[axis], b[axis] = slice(0, -1), slice(1, None)
    fwd[tuple(a)] = v[tuple(b)] - v[tuple(a)]  # v[i+1] - v[i] at i
    bwd[tuple(b)] = v[tuple(b)] - v[tuple(a)]  # v[i] - v[i-1] at i
    out = np.where(
        np.isfinite(fwd) & np.isfinite(bwd),
        0.5 * (fwd + bwd),
        np.where(np.isfinite(fwd), fwd, np.where(np.isfinite(bwd), bwd, 0.0)),
    )
    return np.where(np.isfinite(v), out, np.nan)


def node_derivatives(values: np.ndarray) -> np.ndarray:
    """(4, n_lat, n_lon): the value, d/di (along lon), d/dj (along lat), d2/didj at every node."""
    v = np.asarray(values, dtype=float)
    fx = _diff(v, 1)
    fy = _diff(v, 0)
    fxy = _diff(fx, 0)
    return np.ascontiguousarray(np.stack([v, fx, fy, fxy]))


@njit(cache=True)
def _locate(axis, v, eps):
    """(i, t): the cell [axis[i], axis[i+1]] holding v and the fraction t in it; i = -1 off the axis."""
    n = axis.size
    if not (axis[0] - eps <= v <= axis[n - 1] + eps):
        return -1, 0.0
    i = min(max(np.searchsorted(axis, v, side="right") - 1, 0), n - 2)
    t = min(max((v - axis[i]) / (axis[i + 1] - axis[i]), 0.0), 1.0)
    return i, t


@njit(cache=True)
def _hermite(t):
    """The cubic Hermite basis at t and its derivative: (h00, h10, h01, h11), (d00, d10, d01, d11)."""
    t2 = t * t
    t3 = t2 * t
    return (
        2 * t3 - 3 * t2 + 1,
        t3 - 2 * t2 + t,
        -2 * t3 + 3 * t2,
        t3 - t2,
        6 * t2 - 6 * t,
        3 * t2 - 4 * t + 1,
        -6 * t2 + 6 * t,
        3 * t2 - 2 * t,
    )


@njit(cache=True)
def bicubic_at(lon_axis, lat_axis, D, lon, lat, eps):
    """(value, d/dlon, d/dlat) of the bicubic Hermite surface at one point (per degree); NaN off the grid
    or in a cell with a NaN corner."""
    i, tx = _locate(lon_axis, lon, eps)
    j, ty = _locate(lat_axis, lat, eps)
    if i < 0 or j < 0:
        return np.nan, np.nan, np.nan
    a00, a10, a01, a11, da00, da10, da01, da11 = _hermite(tx)
    b00, b10, b01, b11, db00, db10, db01, db11 = _hermite(ty)
    v = 0.0
    vx = 0.0
    vy = 0.0
    for cj in range(2):
        hy0 = b00 if cj == 0 else b01  # value basis in y at this corner row
        hy1 = b10 if cj == 0 else b11  # derivative basis in y
        gy0 = db00 if cj == 0 else db01
        gy1 = db10 if cj == 0 else db11
        for ci in range(2):
            hx0 = a00 if ci == 0 else a01
            hx1 = a10 if ci == 0 else a11
            gx0 = da00 if ci == 0 else da01
            gx1 = da10 if ci == 0 else da11
            f = D[0, j + cj, i + ci]
            fx = D[1, j + cj, i + ci]
            fy = D[2, j + cj, i + ci]
            fxy = D[3, j + cj, i + ci]
            v += f * hx0 * hy0 + fx * hx1 * hy0 + fy * hx0 * hy1 + fxy * hx1 * hy1
            vx += f * gx0 * hy0 + fx * gx1 * hy0 + fy * gx0 * hy1 + fxy * gx1 * hy1
            vy += f * hx0 * gy0 + fx * hx1 * gy0 + fy * hx0 * gy1 + fxy * hx1 * gy1
    return v, vx / (lon_axis[i + 1] - lon_axis[i]), vy / (lat_axis[j + 1] - lat_axis[j])


@njit(cache=True)
def bilinear_at(lon_axis, lat_axis, values, lon, lat, eps):
    """(value, d/dlon, d/dlat) of the bilinear interpolant at one point (per degree); NaN as bicubic_at."""
    i, tx = _locate(lon_axis, lon, eps)
    j, ty = _locate(lat_axis, lat, eps)
    if i < 0 or j < 0:
        return np.nan, np.nan, np.nan
    v00, v10 = values[j, i], values[j, i + 1]
    v01, v11 = values[j + 1, i], values[j + 1, i + 1]
    v = (1 - tx) * (1 - ty) * v00 + tx * (1 - ty) * v10 + (1 - tx) * ty * v01 + tx * ty * v11
    dlon = ((1 - ty) * (v10 - v00) + ty * (v11 - v01)) / (lon_axis[i + 1] - lon_axis[i])
    dlat = ((1 - tx) * (v01 - v00) + tx * (v11 - v10)) / (lat_axis[j + 1] - lat_axis[j])
    return v, dlon, dlat


@njit(cache=True)
def bicubic_many(lon_axis, lat_axis, D, lon, lat, eps, out):
    """bicubic_at at many points: out[0] value, out[1] d/dlon, out[2] d/dlat (per degree)."""
    for k in range(lon.size):
        r = bicubic_at(lon_axis, lat_axis, D, lon[k], lat[k], eps)
        out[0, k] = r[0]
        out[1, k] = r[1]
        out[2, k] = r[2]


@njit(cache=True)
def bilinear_many(lon_axis, lat_axis, values, lon, lat, eps, out):
    """bilinear_at at many points, as bicubic_many."""
    for k in range(lon.size):
        r = bilinear_at(lon_axis, lat_axis, values, lon[k], lat[k], eps)
        out[0, k] = r[0]
        out[1, k] = r[1]
        out[2, k] = r[2]


def many(lon_axis, lat_axis, grid, lon, lat, eps, bicubic: bool, out) -> None:
    """The interpolant at many points (bicubic: grid is node_derivatives' array; else the values)."""
    (bicubic_many if bicubic else bilinear_many)(lon_axis, lat_axis, grid, lon, lat, eps, out)
