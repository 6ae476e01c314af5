"""The fast path: the shortest prescribed-heading length of large batches of queries.

Shares the closed forms of :mod:`hybrid.words` but computes only the length, in
cache-sized chunks with in-place operations, on every core (NumPy releases the GIL in
its element-wise loops); ``tests/benchmarks/planner.py`` measures it against the
transcendental functions it needs and against OMPL.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_int
from hybrid.geometry import TWO_PI, WRAP_SNAP
from hybrid.words import _COINCIDENT, _PARALLEL, _checked_queries

__all__ = ["available_cores", "shortest_prescribed_length"]


def shortest_prescribed_length(
    alpha: ArrayLike, beta: ArrayLike, d: ArrayLike, *, chunk: int = 1 << 14,
    threads: int | None = None,
) -> NDArray[np.float64]:
    """Length of the shortest prescribed-heading path (RS+R, RS-R, S±RS±), for large
    batches (fast path).

    Uses the identity of the module docstring: the shorter of RS+R and RS-R is
    ``t + p + q - 2π [t ≥ π and q ≥ π]`` with (t, p, q) of RS+R; the S±RS± length
    ``|s1| + φ + |s2|`` shares its sines and cosines.  Works in cache-sized chunks
    with in-place operations, on several threads (NumPy releases the GIL in its
    element-wise loops, so the chunks run in parallel; the result does not depend on
    the thread count).

    Parameters
    ----------
    alpha, beta : array_like
        Start and goal headings in the planning frame, rad.
    d : array_like
        Normalised distances, ≥ 0.
    chunk : int, optional
        Number of queries processed at a time.
    threads : int or None, optional
        Worker threads; ``None``: the cores this process may use (at most 8).

    Returns
    -------
    numpy.ndarray
        Normalised lengths, shape of the broadcast inputs.
    """
    alpha, beta, d = (np.ravel(a) for a in _checked_queries(alpha=alpha, beta=beta, d=d))
    shape = np.broadcast_shapes(np.shape(alpha))
    check_int("chunk", chunk, 1)
    workers = available_cores() if threads is None else check_int("threads", threads, 1)
    out = np.empty(alpha.size)

    def work(lo: int) -> None:
        sl = slice(lo, lo + chunk)
        out[sl] = _shortest_chunk(alpha[sl], beta[sl], d[sl])

    starts = range(0, alpha.size, chunk)
    if workers == 1 or len(starts) < 4:
        for lo in starts:
            work(lo)
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(min(workers, len(starts))) as pool:
            list(pool.map(work, starts))
    return out.reshape(shape)


def available_cores() -> int:
    """Cores this process may run on, at most 8."""
    import os

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(cores or 1, 8))


def _wrap_in_place(angle: NDArray[np.float64], scratch: NDArray[np.float64]) -> None:
    """``angle <- mod2pi(angle)`` without temporaries (floor is cheaper than np.mod)."""
    np.multiply(angle, 1.0 / TWO_PI, out=scratch)
    np.floor(scratch, out=scratch)
    scratch *= TWO_PI
    angle -= scratch
    angle[angle >= TWO_PI - WRAP_SNAP] = 0.0


def _shortest_chunk(
    alpha: NDArray[np.float64], beta: NDArray[np.float64], d: NDArray[np.float64]
) -> NDArray[np.float64]:
    sa, ca, sb, cb = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    srs = _srs_length_chunk(alpha, beta, d, sa, ca, sb, cb)
    sb += d
    sb -= sa  # dx of eq. (7) and (10)
    ca -= cb  # dy
    dtheta = np.arctan2(ca, sb)
    sb *= sb
    ca *= ca
    sb += ca
    length = np.sqrt(sb)  # p, eq. (7)
    coincident = length < _COINCIDENT
    if coincident.any():
        dtheta[coincident] = alpha[coincident]
    t = alpha - dtheta
    _wrap_in_place(t, sa)
    dtheta -= beta  # becomes q
    _wrap_in_place(dtheta, sa)
    # Same snapping as mod2pi: an RS-R arc of 2π - WRAP_SNAP or more counts as 0.
    half_turn = math.pi - WRAP_SNAP
    both_long = (t >= half_turn) & (dtheta >= half_turn)
    length += t
    length += dtheta
    length -= TWO_PI * both_long
    return np.minimum(length, srs, out=length)


def _srs_length_chunk(alpha: NDArray[np.float64], beta: NDArray[np.float64],
                      d: NDArray[np.float64], sa: NDArray[np.float64],
                      ca: NDArray[np.float64], sb: NDArray[np.float64],
                      cb: NDArray[np.float64]) -> NDArray[np.float64]:
    """``|s1| + φ + |s2|`` of :func:`straight_arc_straight` from its sines and cosines;
    inf where the heading lines are parallel."""
    det = ca * sb - sa * cb
    rx = d - sa + sb
    ry = ca - cb
    parallel = np.abs(det) < _PARALLEL
    det[parallel] = 1.0
    s1 = rx * sb
    s1 -= ry * cb
    s2 = ca * ry
    s2 -= sa * rx
    np.abs(s1, out=s1)
    np.abs(s2, out=s2)
    s1 += s2
    s1 /= np.abs(det, out=det)
    phi = alpha - beta
    _wrap_in_place(phi, rx)
    s1 += phi
    s1[parallel] = np.inf
    return s1
