"""The grid of the free-heading S±RS± search (:mod:`hybrid.free_srs`) compiled with numba.

:func:`grid_best` computes, for every word and query, the grid point of least cost and
that cost, with the float operations of ``free_srs._free_srs_chunk``'s NumPy grid in
their order (the same bits), fused into one pass: no (4, n, grid) temporaries.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

__all__ = ["golden_best", "grid_best", "signatures"]


@njit(cache=True, error_model="numpy")
def grid_best(alpha, d, grid, signs, weights, parallel_tol, zero_tol):  # pragma: no cover
    """(k, best): index (4, n) of each word's cheapest grid point (the first of equal
    ones, as ``np.argmin``) and its cost (inf where no grid point fits the word's signs).

    alpha, d : (n,) queries; grid : (G,) arcs φ, rad; signs : (4, 2) of the straights;
    weights : (4, 3) costs per unit length of the segments.
    """
    n, g = alpha.size, grid.size
    k = np.zeros((4, n), dtype=np.int64)
    best = np.full((4, n), np.inf)
    for q in range(n):
        a, dd = alpha[q], d[q]
        sa, ca = math.sin(a), math.cos(a)
        for j in range(g):
            phi = grid[j]
            beta = a - phi
            sb, cb = math.sin(beta), math.cos(beta)
            det = ca * sb - sa * cb
            if abs(det) < parallel_tol:
                continue  # NaN straights: no word fits
            rx, ry = dd - sa + sb, ca - cb
            s1 = (rx * sb - ry * cb) / det
            s2 = (ca * ry - sa * rx) / det
            for w in range(4):
                if signs[w, 0] * s1 >= -zero_tol and signs[w, 1] * s2 >= -zero_tol:
                    value = weights[w, 0] * abs(s1) + weights[w, 1] * phi + weights[w, 2] * abs(s2)
                    if value < best[w, q]:
                        best[w, q], k[w, q] = value, j
    return k, best


@njit(error_model="numpy")
def _cost(a, sa, ca, dd, phi, signs, weights, w, parallel_tol, zero_tol):
    """free_srs._free_srs_chunk's ``length`` of word ``w`` and one query at arc ``phi``."""
    beta = a - phi
    sb, cb = math.sin(beta), math.cos(beta)
    det = ca * sb - sa * cb
    if abs(det) < parallel_tol:
        return np.inf
    rx, ry = dd - sa + sb, ca - cb
    s1 = (rx * sb - ry * cb) / det
    s2 = (ca * ry - sa * rx) / det
    if signs[w, 0] * s1 >= -zero_tol and signs[w, 1] * s2 >= -zero_tol:
        return weights[w, 0] * abs(s1) + weights[w, 1] * phi + weights[w, 2] * abs(s2)
    return np.inf


@njit(cache=True, error_model="numpy")
def golden_best(alpha, d, lo, hi, signs, weights, tol, parallel_tol,
                zero_tol):  # pragma: no cover
    """free_srs.golden_section of every word's bracket [lo, hi] (4, n) at once, in
    lockstep as the NumPy version runs them (until the widest bracket is below ``tol``),
    with the same float operations: the same bits."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    n = alpha.size
    lo, hi = lo.copy(), hi.copy()
    x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    f1, f2 = np.empty((4, n)), np.empty((4, n))
    sa, ca = np.sin(alpha), np.cos(alpha)
    tols = (parallel_tol, zero_tol)
    for w in range(4):
        for q in range(n):
            f1[w, q] = _cost(alpha[q], sa[q], ca[q], d[q], x1[w, q], signs, weights, w, *tols)
            f2[w, q] = _cost(alpha[q], sa[q], ca[q], d[q], x2[w, q], signs, weights, w, *tols)
    while np.max(hi - lo) > tol:
        for w in range(4):
            for q in range(n):
                if f1[w, q] <= f2[w, q]:  # the minimum lies in [lo, x2]
                    hi[w, q] = x2[w, q]
                    x2[w, q], f2[w, q] = x1[w, q], f1[w, q]
                    x1[w, q] = hi[w, q] - ratio * (hi[w, q] - lo[w, q])
                    f1[w, q] = _cost(alpha[q], sa[q], ca[q], d[q], x1[w, q], signs, weights, w,
                                     *tols)
                else:
                    lo[w, q] = x1[w, q]
                    x1[w, q], f1[w, q] = x2[w, q], f2[w, q]
                    x2[w, q] = lo[w, q] + ratio * (hi[w, q] - lo[w, q])
                    f2[w, q] = _cost(alpha[q], sa[q], ca[q], d[q], x2[w, q], signs, weights, w,
                                     *tols)
    return (lo + hi) / 2.0


def signatures() -> list[tuple[object, tuple[object, ...]]]:
    """Each compiled function with the argument types :mod:`hybrid.free_srs` calls it with."""
    vector, table = types.Array(types.float64, 1, "C"), types.Array(types.float64, 2, "C")
    number = types.float64
    return [(grid_best, (vector, vector, vector, table, table, number, number)),
            (golden_best, (vector, vector, table, table, table, table, number, number, number))]
