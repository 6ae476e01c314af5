"""Free-heading S±RS±: the arc that minimises a word's cost over the free goal heading.

The goal heading β = α - φ is free, so each S±RS± word is a one-parameter family in its
arc φ; its cost ``w1 |s1(φ)| + w_R φ + w2 |s2(φ)|`` (the length, or the time with each
mode's speed) is minimised over φ on (0, π) and (π, 2π) — poles at the parallel
headings φ = 0, π — by an exact one-dimensional search: a grid of :data:`_FREE_GRID`
points per interval, then golden-section refinement of the best bracket to
:data:`_FREE_TOL` rad.  No closed form: transversality (λ_θ(T) = 0) gives a quartic in
tan(φ/2) per sign pattern, and a search of a smooth function of one variable is simpler
to trust than its roots (docs/optimality.md, step 7).  Queries are searched in chunks
(vectorised), or one at a time in Python floats when there are few.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from hybrid.geometry import TWO_PI
from hybrid.words import _PARALLEL, _ZERO_STRAIGHT, SRS_WORDS, Rates, WordBatch, _batch

__all__ = ["free_srs_batches", "golden_section"]

#: Free-heading S±RS±: grid points per open interval of φ, and the golden-section
#: tolerance on φ, rad.
_FREE_GRID: Final = 512
_FREE_TOL: Final = 1e-12
#: Free-heading S±RS± queries searched at a time (bounds the grid's memory), and the
#: most queries refined one at a time in Python floats instead.
_FREE_CHUNK: Final = 256
_FREE_SCALAR: Final = 8


def _srs_rates(rates: Rates) -> NDArray[np.float64]:
    """Cost per unit length of each segment of each S±RS± word, shape (4, 3)."""
    return np.array([[rates[w[:2]], rates["R"], rates[w[3:]]] for w in SRS_WORDS])


def free_srs_batches(alpha: NDArray[np.float64], d: NDArray[np.float64],
                      two: dict[str, WordBatch], rates: Rates) -> dict[str, WordBatch]:
    """Free-heading S±RS±: per word, the arc φ that minimises its cost (its length, or
    its time with each mode's speed: ``rates``) by grid and golden section (see the
    module docstring), in chunks of queries — or the word's own end points, where a
    straight is zero and it is a two-segment word of ``two`` (RS± for s1 = 0, S±R for
    s2 = 0): a feasible window of φ narrower than the grid lies next to one of them."""
    a, dd = alpha.reshape(-1), d.reshape(-1)
    weights = _srs_rates(rates)
    search = _free_srs_chunk if a.size > _FREE_SCALAR else _free_srs_scalars
    parts = [search(a[lo:lo + _FREE_CHUNK], dd[lo:lo + _FREE_CHUNK], weights)
             for lo in range(0, max(a.size, 1), _FREE_CHUNK)]
    out = {}
    for i, w in enumerate(SRS_WORDS):
        inner = np.concatenate([p[w] for p in parts]).reshape((*alpha.shape, 3))
        rs, sr = two[f"R{w[3:]}"].segments, two[f"{w[:2]}R"].segments
        ends = (np.concatenate([np.zeros((*alpha.shape, 1)), rs], axis=-1),   # (0, t, p)
                np.concatenate([sr, np.zeros((*alpha.shape, 1))], axis=-1))   # (p, q, 0)
        best = inner
        for end in ends:
            cheaper = ~(np.nansum(best * weights[i], axis=-1)
                        <= np.nansum(end * weights[i], axis=-1)) | np.isnan(best[..., 0])
            best = np.where((cheaper & ~np.isnan(end[..., 0]))[..., None], end, best)
        out[w] = _batch(w, *(best[..., j] for j in range(3)))
    return out


def _free_srs_chunk(alpha: NDArray[np.float64], d: NDArray[np.float64],
                    weights: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    """Segments ``(n, 3)`` of each S±RS± word at its cheapest φ (costs per unit length
    ``weights``, shape (4, 3)), for ``n`` queries: the four sign patterns searched
    together, as arrays of shape (4, n, ·)."""
    signs = np.array([[1.0 if w[1] == "+" else -1.0, 1.0 if w[4] == "+" else -1.0]
                      for w in SRS_WORDS])[:, None, None, :]
    w1, wr, w2 = (weights[:, j, None, None] for j in range(3))
    a, dd = alpha[None, :, None], d[None, :, None]
    eps = 1e-6  # the poles φ = 0, π, 2π are left out
    grid = np.concatenate([np.linspace(eps, math.pi - eps, _FREE_GRID),
                           np.linspace(math.pi + eps, TWO_PI - eps, _FREE_GRID)])

    def length(phi: NDArray[np.float64]) -> NDArray[np.float64]:
        s1, s2 = _signed_straights(a, phi, dd)
        fits = (signs[..., 0] * s1 >= -_ZERO_STRAIGHT) & (signs[..., 1] * s2 >= -_ZERO_STRAIGHT)
        return np.where(fits, w1 * np.abs(s1) + wr * phi + w2 * np.abs(s2), np.inf)

    kernel = _compiled()  # the same bits, without the (4, n, grid) temporaries
    sign_rows = np.ascontiguousarray(signs.reshape(4, 2))
    alpha, d = np.array(alpha, dtype=np.float64), np.array(d, dtype=np.float64)  # writable
    if kernel is None:
        values = length(grid[None, None, :])
        k = np.argmin(values, axis=-1)[..., None]
        best = np.take_along_axis(values, k, axis=-1)
    else:
        k, best = (x[..., None] for x in kernel.grid_best(alpha, d, grid, sign_rows, weights,
                                                          _PARALLEL, _ZERO_STRAIGHT))
    on_grid = grid[k]
    lo, hi = grid[np.maximum(k - 1, 0)], grid[np.minimum(k + 1, grid.size - 1)]
    phi = (golden_section(length, lo, hi) if kernel is None else kernel.golden_best(
        alpha, d, lo[..., 0], hi[..., 0], sign_rows, weights, _FREE_TOL, _PARALLEL,
        _ZERO_STRAIGHT)[..., None])
    # the refinement never loses the grid's best point (a bracket may be part infeasible)
    phi = np.where(length(phi) <= best, phi, on_grid)
    s1, s2 = _signed_straights(a, phi, dd)
    found = np.isfinite(best)
    segments = np.where(found, np.concatenate([np.abs(s1), phi, np.abs(s2)], axis=-1), np.nan)
    return {w: segments[i] for i, w in enumerate(SRS_WORDS)}


def _compiled() -> Any:
    """:mod:`hybrid.free_srs_kernel` when it is compiled (or may be compiled now: see
    :mod:`hybrid.kernel_prepare`), else None: the NumPy search, which gives the same
    bits, while it compiles in the background; None also where numba is not installed."""
    try:
        from hybrid import free_srs_kernel
    except ImportError:  # pragma: no cover - numba missing
        return None
    from hybrid.kernel_prepare import ready_or_background

    return ready_or_background(free_srs_kernel)


def _free_srs_scalars(alpha: NDArray[np.float64], d: NDArray[np.float64],
                      weights: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    """As :func:`_free_srs_chunk`, the refinement in Python floats, one query at a time
    (a few queries: numpy's per-call overhead would dominate)."""
    eps = 1e-6
    grid = np.concatenate([np.linspace(eps, math.pi - eps, _FREE_GRID),
                           np.linspace(math.pi + eps, TWO_PI - eps, _FREE_GRID)])
    out = {w: np.full((alpha.size, 3), np.nan) for w in SRS_WORDS}
    for i, (a, dd) in enumerate(zip(alpha.tolist(), d.tolist(), strict=True)):
        s1, s2 = _signed_straights(np.full(1, a), grid, np.full(1, dd))
        for j, w in enumerate(SRS_WORDS):
            sign1, sign2 = (1.0 if w[1] == "+" else -1.0), (1.0 if w[4] == "+" else -1.0)
            w1, wr, w2 = (float(x) for x in weights[j])
            fits = (sign1 * s1 >= -_ZERO_STRAIGHT) & (sign2 * s2 >= -_ZERO_STRAIGHT)
            values = np.where(fits, w1 * np.abs(s1) + wr * grid + w2 * np.abs(s2), np.inf)
            k = int(np.argmin(values))
            if not math.isfinite(values[k]):
                continue

            def length(phi: float, a: float = a, dd: float = dd, sign1: float = sign1,
                       sign2: float = sign2, w1: float = w1, wr: float = wr,
                       w2: float = w2) -> float:
                t1, t2 = _signed_straight_floats(a, phi, dd)
                ok = sign1 * t1 >= -_ZERO_STRAIGHT and sign2 * t2 >= -_ZERO_STRAIGHT
                return w1 * abs(t1) + wr * phi + w2 * abs(t2) if ok else math.inf

            phi = _golden_floats(length, float(grid[max(k - 1, 0)]),
                                 float(grid[min(k + 1, grid.size - 1)]))
            phi = phi if length(phi) <= values[k] else float(grid[k])
            t1, t2 = _signed_straight_floats(a, phi, dd)
            out[w][i] = (abs(t1), phi, abs(t2))
    return out


def _golden_floats(f: Callable[[float], float], lo: float, hi: float) -> float:
    """:func:`golden_section` of one bracket, in Python floats."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    f1, f2 = f(x1), f(x2)
    while hi - lo > _FREE_TOL:
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - ratio * (hi - lo)
            f1 = f(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + ratio * (hi - lo)
            f2 = f(x2)
    return (lo + hi) / 2.0


def _signed_straight_floats(alpha: float, phi: float, d: float) -> tuple[float, float]:
    """:func:`_signed_straights` of one query, in Python floats (NaN when parallel)."""
    beta = alpha - phi
    sa, ca, sb, cb = math.sin(alpha), math.cos(alpha), math.sin(beta), math.cos(beta)
    det = ca * sb - sa * cb
    if abs(det) < _PARALLEL:
        return math.nan, math.nan
    rx, ry = d - sa + sb, ca - cb
    return (rx * sb - ry * cb) / det, (ca * ry - sa * rx) / det


def _signed_straights(alpha: NDArray[np.float64], phi: NDArray[np.float64],
                      d: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``s1, s2`` of :func:`straight_arc_straight` for β = α - φ, without its checks
    (NaN where the heading lines are parallel)."""
    beta = alpha - phi
    sa, ca, sb, cb = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    det = ca * sb - sa * cb
    det = np.where(np.abs(det) < _PARALLEL, np.nan, det)
    rx, ry = d - sa + sb, ca - cb
    return (rx * sb - ry * cb) / det, (ca * ry - sa * rx) / det


def golden_section(f: Any, lo: NDArray[np.float64], hi: NDArray[np.float64],
                   tol: float = _FREE_TOL) -> NDArray[np.float64]:
    """The minimiser of ``f`` on each bracket ``[lo, hi]`` (vectorised golden section:
    ``f`` maps an array of points, one per bracket, to their values), to ``tol``."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    f1, f2 = f(x1), f(x2)
    while np.max(hi - lo) > tol:
        left = f1 <= f2  # the minimum lies in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2n = np.where(left, x1, lo + ratio * (hi - lo))
        x1n = np.where(left, hi - ratio * (hi - lo), x2)
        fnew = f(np.where(left, x1n, x2n))
        f2, f1 = np.where(left, f1, fnew), np.where(left, fnew, f2)
        x1, x2 = x1n, x2n
    return (lo + hi) / 2.0
