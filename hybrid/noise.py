"""Counter-based noise streams: common random numbers for every campaign size.

The noise for run i at sample k is a pure function of (key, i, k) — SplitMix64 of a
counter, no state carried between calls — so the same seed gives the same noise to
run i whatever the campaign size, the order in which runs finish, the chunking or the
number of processes, and every controller compared on a seed sees the same noise.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["state_noise", "stream_key"]


_GOLDEN: Final = np.uint64(0x9E3779B97F4A7C15)
_MIX1: Final = np.uint64(0xBF58476D1CE4E5B9)
_MIX2: Final = np.uint64(0x94D049BB133111EB)


def _mix(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64 finaliser (a bijection of uint64, wrapping arithmetic)."""
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


def _uniforms(key: int | NDArray[np.uint64], ids: NDArray[np.intp], step: int,
              count: int) -> NDArray[np.float64]:
    """``count`` uniforms in [0, 1) per run: a pure function of (key, run id, step)."""
    keys = np.asarray(key, dtype=np.uint64).reshape(-1)
    base = _mix(keys + np.array([step], dtype=np.uint64) * _GOLDEN)  # arrays wrap silently
    lanes = np.arange(count, dtype=np.uint64)
    counter = ids.astype(np.uint64)[:, None] * np.uint64(count) + lanes[None, :]
    z = _mix(counter + base[:, None])
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def state_noise(key: int | NDArray[np.uint64], ids: ArrayLike, step: int,
                kind: str) -> NDArray[np.float64]:
    """Unit-amplitude noise (n, 3) for runs ``ids`` at time step ``step``.

    Counter-based: the value for (key, run id, step) does not depend on how many runs
    there are or which are still going, which gives common random numbers across
    controllers and campaign sizes.  ``"gauss"``: N(0, 1) by Box–Muller;
    ``"uniform"``: U[-1, 1).

    Parameters
    ----------
    key : int or numpy.ndarray of uint64
        Stream key in [0, 2**64), derived from the seed; or one key per run (runs of
        several campaigns at once).
    ids : array_like of int
        Run indices ≥ 0.
    step : int
        Time step index ≥ 0.
    kind : {"gauss", "uniform"}
        Distribution.
    """
    idx = np.asarray(ids, dtype=np.intp).reshape(-1)
    if kind == "uniform":
        return 2.0 * _uniforms(key, idx, step, 3) - 1.0
    u = _uniforms(key, idx, step, 4)
    radius = np.sqrt(-2.0 * np.log1p(-u[:, :2]))   # 1 - u in (0, 1]
    angle = 2.0 * math.pi * u[:, 2:]
    out = np.empty((idx.size, 3))
    out[:, 0] = radius[:, 0] * np.cos(angle[:, 0])
    out[:, 1] = radius[:, 0] * np.sin(angle[:, 0])
    out[:, 2] = radius[:, 1] * np.cos(angle[:, 1])
    return out


def stream_key(seed: int | np.random.Generator | None) -> int:
    """A 64-bit noise stream key from a seed or Generator (None: fresh entropy)."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return int(rng.integers(0, 2**63, dtype=np.int64)) * 2 + int(rng.integers(0, 2))
