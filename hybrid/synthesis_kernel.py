"""The synthesis layout's choice (:meth:`hybrid.synthesis.SynthesisLayout.guard_index`)
compiled with numba: one pass per observation instead of nine NumPy look-aheads.

The same look-ahead as the NumPy path, the chord factor sin(h)/h computed directly
(NumPy's ``sinc`` goes through π) and the heading-spread average summed in another
order: Q values agree to about 1e-12 s, so the two choose differently only where two
modes' Q tie to that precision (tested).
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
    n_g, n_k = velocities.shape[0], (3 if spread > 0.0 else 1)
    weights = np.array([1.0, 4.0, 1.0]) / 6.0 if spread > 0.0 else np.ones(1)
    chord, half = np.empty(n_g), np.empty(n_g)
    for g in range(n_g):
        half[g] = 0.5 * velocities[g, 1] * dt
        chord[g] = velocities[g, 0] * dt * (math.sin(half[g]) / half[g]
                                            if half[g] != 0.0 else 1.0)
    offsets = np.zeros(n_k)
    for q in range(s.size):
        if n_k == 3:  # the heading spread, fading at the rim as 1 - rho/s
            side = math.sqrt(3.0) * spread * max(1.0 - rho / s[q], 0.0)
            offsets[0], offsets[2] = -side, side
        best, index, q_prev = np.inf, 0, np.inf
        for g in range(n_g):
            total = 0.0
            for k in range(n_k):
                dev = v[q] + offsets[k]
                mean = dev + half[g]
                x, y = chord[g] * math.cos(mean), chord[g] * math.sin(mean)
                dx, dy = s[q] - x, -y
                v1 = _wrap_pi(dev + 2.0 * half[g] - math.atan2(dy, dx))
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
