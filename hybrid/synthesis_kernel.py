"""The synthesis layout's choice (:meth:`hybrid.synthesis.SynthesisLayout.guard_index`)
compiled with numba: one pass per observation instead of nine NumPy look-aheads.

The same look-ahead as the NumPy path, with the trigonometry of the successor by angle
addition (the sine and cosine of the observed heading once per observation) and the
heading-spread average summed in another order: Q values agree to about 1e-12 s, so
the two choose differently only where two modes' Q tie to that precision (tested).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

__all__ = ["choose", "signatures"]

_TWO_PI = 2.0 * math.pi


@njit(cache=True, error_model="numpy", inline="always")
def _wrap_pi(a):  # pragma: no cover - compiled
    wrapped = math.pi - (math.pi - a) % _TWO_PI
    return math.pi if wrapped <= -math.pi else wrapped


@njit(cache=True, error_model="numpy", inline="always")
def _optimal_time(s, v, values, log_d, rho):  # pragma: no cover - compiled
    """T*(s, v) from the table, as ``SynthesisLayout.optimal_time``."""
    if s <= rho:
        return 0.0
    n_d, n_v = values.shape
    ls = min(math.log(max(s, rho)), log_d[n_d - 1])
    i = min(max(np.searchsorted(log_d, ls, side="right") - 1, 0), n_d - 2)
    fu = max((ls - log_d[i]) / (log_d[i + 1] - log_d[i]), 0.0)
    x = (v + math.pi) * (n_v / _TWO_PI)
    j = math.floor(x)
    fv = x - j
    j0 = int(j) % n_v
    j1 = (j0 + 1) % n_v
    low = (1.0 - fv) * values[i, j0] + fv * values[i, j1]
    high = (1.0 - fv) * values[i + 1, j0] + fv * values[i + 1, j1]
    return (1.0 - fu) * low + fu * high


@njit(cache=True, error_model="numpy")
def choose(s, v, previous, held, values, log_d, velocities, dt, rho, spread, hysteresis,
           dwell, out):  # pragma: no cover - compiled
    """Guard index of each observation (s R_min, v rad) into ``out``; ``previous`` (−1:
    none) and ``held`` for hysteresis (s) and dwell (samples); ``velocities`` (G, 2)."""
    side = math.sqrt(3.0) * spread
    offsets = np.array([-side, 0.0, side]) if spread > 0.0 else np.zeros(1)
    weights = np.array([1.0, 4.0, 1.0]) / 6.0 if spread > 0.0 else np.ones(1)
    n_g, n_k = velocities.shape[0], offsets.size
    # per (mode, offset): the chord and the turn of one held sample, and the rotation
    # from the observed heading to the chord's mean heading (angle addition below)
    chord, turn = np.empty(n_g), np.empty((n_g, n_k))
    rot_c, rot_s = np.empty((n_g, n_k)), np.empty((n_g, n_k))
    for g in range(n_g):
        half = 0.5 * velocities[g, 1] * dt
        chord[g] = velocities[g, 0] * dt * (math.sin(half) / half if half != 0.0 else 1.0)
        for k in range(n_k):
            turn[g, k] = offsets[k] + 2.0 * half
            rot_c[g, k], rot_s[g, k] = math.cos(offsets[k] + half), math.sin(offsets[k] + half)
    for q in range(s.size):
        best, index, q_prev = np.inf, 0, np.inf
        cv, sv = math.cos(v[q]), math.sin(v[q])
        for g in range(n_g):
            total = 0.0
            for k in range(n_k):
                x = chord[g] * (cv * rot_c[g, k] - sv * rot_s[g, k])
                y = chord[g] * (sv * rot_c[g, k] + cv * rot_s[g, k])
                dx, dy = s[q] - x, -y
                v1 = _wrap_pi(v[q] + turn[g, k] - math.atan2(dy, dx))
                total += weights[k] * (dt + _optimal_time(math.hypot(dx, dy), v1, values,
                                                          log_d, rho))
            if total < best:
                best, index = total, g
            if g == previous[q]:
                q_prev = total
        keep = (hysteresis > 0.0 and q_prev <= best + hysteresis) or (
            dwell > 0 and held[q] < dwell)
        out[q] = previous[q] if previous[q] >= 0 and keep else index


def signatures() -> list[tuple[object, tuple[object, ...]]]:
    """The compiled function with the argument types :mod:`hybrid.synthesis` calls it with."""
    f1, i1 = types.Array(types.float64, 1, "C"), types.Array(types.int64, 1, "C")
    f2, number = types.Array(types.float64, 2, "C"), types.float64
    table = types.Array(types.float64, 2, "C", readonly=True)  # the layout's frozen values
    return [(choose, (f1, f1, i1, i1, table, f1, f2, number, number, number, number,
                      types.int64, i1))]
