"""The closed forms of the words: lengths of RS+R, RS-R, RS+, RS-, S+R, S-R (paper §III).

Vectorised over queries (:class:`WordBatch`); :mod:`hybrid.planner` turns a word into a
:class:`~hybrid.planner.Path`.

Derivation in the planning frame (R_min = 1, start at the origin with heading α,
goal at (d, 0) with heading β).  A right (clockwise) arc keeps the robot on a circle
whose centre lies to its right: for heading h at position p the centre is
``p + (sin h, -cos h)``.  The start and goal circles have centres

    c0 = (sin α, -cos α),        c1 = (d + sin β, -cos β).

**RS+R** (paper eq. 6–10).  Both arcs turn clockwise, so the straight segment is the
outer common tangent, parallel to c1 - c0.  Its length and direction are

    p  = |c1 - c0| = sqrt(2 + d² - 2 cos(α - β) + 2 d (sin β - sin α))       (eq. 7)
    Δθ = atan2(cos α - cos β, d + sin β - sin α)                             (eq. 10)

and the arcs are t = mod(α - Δθ, 2π), q = mod(Δθ - β, 2π) (eq. 8–9).  Eq. (10) of
the paper prints the numerator as cos β - cos α and uses arctan: in our y-up frame
with a clockwise R that sign is wrong, and the quadrant must come from atan2.  The
property tests (every sampled path ends on its goal pose) decide this.

**RS-R** (eq. 11–14).  The robot drives the same tangent line backwards, so its
heading on it is Δθ + π: t = mod(α - π - Δθ, 2π), q = mod(π + Δθ - β, 2π), same p.

Because t and q of the two words differ by exactly ±π, their lengths differ by
-2π, 0 or +2π: RS-R is strictly shorter iff t ≥ π and q ≥ π of RS+R, strictly longer
iff both are < π, and the two tie otherwise.

**Free goal heading** (paper §III-C): the two-segment words RS+, RS-, S+R, S-R.  With
w = (d - sin α, cos α) the goal seen from c0, RS± needs |w| ≥ 1 (goal not inside the
start circle), p = sqrt(|w|² - 1) and final heading atan2(w) - atan2(1, ±p).  S±R
needs 0 ≤ d sin α ≤ 2 and p = ±d cos α ± sqrt(d sin α (2 - d sin α)) ≥ 0.

Ties between words of equal length (within :data:`TIE_TOLERANCE`) go to the
faster word, since the modes have different speeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.geometry import (
    TWO_PI,
    WRAP_SNAP,
    check_finite,
    mod2pi,
)
from hybrid.modes import MODE_LETTERS

__all__ = [
    "FREE_WORDS",
    "PRESCRIBED_WORDS",
    "TIE_TOLERANCE",
    "WORDS",
    "WordBatch",
    "free_word_lengths",
    "parse_word",
    "prescribed_word_lengths",
    "shortest_prescribed_length",
    "word_lengths",
]

PRESCRIBED_WORDS: Final = ("RS+R", "RS-R")
FREE_WORDS: Final = ("RS+", "RS-", "S+R", "S-R")
WORDS: Final = PRESCRIBED_WORDS + FREE_WORDS

#: Two words whose normalised lengths differ by less than this (times max(1, L)) tie.
TIE_TOLERANCE: Final = 1e-9

#: Below this tangent length (normalised) the two circles of RS±R coincide and the
#: tangent direction is undefined; the first arc then does all the turning.
_COINCIDENT: Final = 1e-12

#: Tolerance on the squared-distance tests of the two-segment words: a goal this close
#: to the turning circle (|w|² - 1 or the S±R discriminant) counts as on it.
_ON_CIRCLE: Final = 1e-13



def parse_word(word: str) -> tuple[str, ...]:
    """Split a word such as ``"RS+R"`` into its mode letters ``("R", "S+", "R")``.

    Raises
    ------
    ValueError
        If ``word`` is not one of :data:`WORDS`.
    """
    if word not in WORDS:
        raise ValueError(f"word must be one of {', '.join(WORDS)}; got {word!r}")
    letters: list[str] = []
    rest = word
    while rest:
        letter = next(m for m in MODE_LETTERS if rest.startswith(m))
        letters.append(letter)
        rest = rest[len(letter) :]
    return tuple(letters)


# --------------------------------------------------------------------------- batch API


@dataclass(frozen=True)
class WordBatch:
    """Segment lengths of one word for a batch of queries (normalised units).

    Attributes
    ----------
    word : str
        The word, e.g. ``"RS+R"``.
    segments : numpy.ndarray, shape (..., n_segments)
        Length of each segment in word order; NaN where the word cannot reach the goal.
    length : numpy.ndarray, shape (...)
        Total length; ``inf`` where the word cannot reach the goal.
    """

    word: str
    segments: NDArray[np.float64]
    length: NDArray[np.float64]

    @property
    def feasible(self) -> NDArray[np.bool_]:
        """Where the word reaches the goal."""
        return np.isfinite(self.length)


def _batch(word: str, *segments: NDArray[np.float64]) -> WordBatch:
    stacked = np.stack(segments, axis=-1)
    length = stacked.sum(axis=-1)
    return WordBatch(word, stacked, np.where(np.isnan(length), np.inf, length))


def _checked_queries(**arrays: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    checked = [check_finite(name, value) for name, value in arrays.items()]
    d = checked[-1]
    if np.any(d < 0.0):
        raise ValueError(f"d must be >= 0, got {arrays['d']!r}")
    return tuple(np.broadcast_arrays(*checked))


def prescribed_word_lengths(
    alpha: ArrayLike, beta: ArrayLike, d: ArrayLike
) -> dict[str, WordBatch]:
    """Segment lengths of RS+R and RS-R for arrays of queries (paper eq. 6–14).

    Parameters
    ----------
    alpha, beta : array_like
        Start and goal headings in the planning frame, rad (any real value).
    d : array_like
        Normalised start–goal distance, ≥ 0.  The three are broadcast together.

    Returns
    -------
    dict of str to WordBatch
        ``{"RS+R": ..., "RS-R": ...}``, segments ``(t, p, q)``.
    """
    alpha, beta, d = _checked_queries(alpha=alpha, beta=beta, d=d)
    sa, ca, sb, cb = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    dx = d + sb - sa
    dy = ca - cb
    p = np.hypot(dx, dy)
    tangent = np.arctan2(dy, dx)
    # Coincident circles: the straight has length 0 and any direction; choose it so
    # that the first arc of each word is 0 and the last does all the turning.
    coincident = p < _COINCIDENT
    plus = np.where(coincident, alpha, tangent)
    minus = np.where(coincident, alpha - math.pi, tangent)
    return {
        "RS+R": _batch("RS+R", mod2pi(alpha - plus), p, mod2pi(plus - beta)),
        "RS-R": _batch(
            "RS-R", mod2pi(alpha - math.pi - minus), p, mod2pi(math.pi + minus - beta)
        ),
    }


def free_word_lengths(alpha: ArrayLike, d: ArrayLike) -> dict[str, WordBatch]:
    """Segment lengths of the two-segment words RS+, RS-, S+R, S-R (free goal heading).

    Parameters
    ----------
    alpha : array_like
        Start heading in the planning frame, rad.
    d : array_like
        Normalised start–goal distance, ≥ 0.

    Returns
    -------
    dict of str to WordBatch
        One entry per word of :data:`FREE_WORDS`; segments in word order
        (arc then straight for RS±, straight then arc for S±R).
    """
    alpha, d = _checked_queries(alpha=alpha, d=d)
    sa, ca = np.sin(alpha), np.cos(alpha)
    result: dict[str, WordBatch] = {}

    # RS±: turn on the start circle, then a tangent line through the goal.
    wx, wy = d - sa, ca
    excess = wx * wx + wy * wy - 1.0
    with np.errstate(invalid="ignore"):
        p = np.sqrt(np.where(excess > -_ON_CIRCLE, np.maximum(excess, 0.0), np.nan))
    bearing = np.arctan2(wy, wx)
    for word, sign in (("RS+", 1.0), ("RS-", -1.0)):
        heading = bearing - np.arctan2(1.0, sign * p)
        t = np.where(np.isnan(p), np.nan, mod2pi(alpha - heading))
        result[word] = _batch(word, t, p)

    # S±R: a straight line, then an arc of the circle through the goal.
    dsa = d * sa
    disc = dsa * (2.0 - dsa)
    with np.errstate(invalid="ignore"):
        root = np.sqrt(np.where(disc > -_ON_CIRCLE, np.maximum(disc, 0.0), np.nan))
    for word, sign in (("S+R", 1.0), ("S-R", -1.0)):
        best_p = np.full(alpha.shape, np.nan)
        best_q = np.full(alpha.shape, np.nan)
        for branch in (-1.0, 1.0):
            straight = sign * d * ca + branch * root
            straight = np.where(straight > -_ON_CIRCLE, np.maximum(straight, 0.0), np.nan)
            cx, cy = sign * straight * ca + sa, sign * straight * sa - ca
            heading = np.arctan2(-(d - cx), -cy)
            q = mod2pi(alpha - heading)
            better = np.isfinite(straight) & ~(best_p + best_q <= straight + q)
            best_p = np.where(better, straight, best_p)
            best_q = np.where(better, q, best_q)
        result[word] = _batch(word, best_p, best_q)
    return result


def word_lengths(
    alpha: ArrayLike, beta: ArrayLike | None, d: ArrayLike
) -> dict[str, WordBatch]:
    """Lengths of every word that applies: prescribed words if ``beta`` is given, else free."""
    if beta is None:
        return free_word_lengths(alpha, d)
    return prescribed_word_lengths(alpha, beta, d)


def shortest_prescribed_length(
    alpha: ArrayLike, beta: ArrayLike, d: ArrayLike, *, chunk: int = 1 << 14
) -> NDArray[np.float64]:
    """Length of the shorter of RS+R and RS-R, for large batches (fast path).

    Uses the identity of the module docstring: the shorter length is
    ``t + p + q - 2π [t ≥ π and q ≥ π]`` with (t, p, q) of RS+R.  Works in
    cache-sized chunks with in-place operations.

    Parameters
    ----------
    alpha, beta : array_like
        Start and goal headings in the planning frame, rad.
    d : array_like
        Normalised distances, ≥ 0.
    chunk : int, optional
        Number of queries processed at a time.

    Returns
    -------
    numpy.ndarray
        Normalised lengths, shape of the broadcast inputs.
    """
    alpha, beta, d = (np.ravel(a) for a in _checked_queries(alpha=alpha, beta=beta, d=d))
    shape = np.broadcast_shapes(np.shape(alpha))
    out = np.empty(alpha.size)
    for lo in range(0, alpha.size, chunk):
        sl = slice(lo, lo + chunk)
        out[sl] = _shortest_chunk(alpha[sl], beta[sl], d[sl])
    return out.reshape(shape)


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
    return length
