"""The closed forms of the words: RS+R, RS-R and S±RS± (prescribed heading); RS+, RS-,
S+R, S-R and S±RS± (free heading) — paper §III; why these words: docs/optimality.md.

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

**S±RS±** (the straight–arc–straight words, docs/optimality.md: the verifier found
them shorter than RS±R in 13 % of the default grid).  A straight along the start heading
line, one clockwise arc of φ = mod(α - β, 2π), a straight along the goal heading line.
With the arc's displacement A = (sin α - sin β, cos β - cos α) the straights s1, s2
(signed: > 0 forward) solve ``s1 u(α) + s2 u(β) = (d, 0) - A``, a 2×2 system with
determinant sin(β - α): one solution, whose signs name the word, unless the heading
lines are parallel (then RS±R covers every path of the family: no S±RS± is returned).

**Free heading S±RS±** (the cusp word S+RS- beats every two-segment word for some
starts, and under the time objective S-RS+ too): the goal heading β = α - φ is free,
and each word's cost is minimised over its arc by an exact one-dimensional search
(:mod:`hybrid.free_srs`).  The time objective adds the words of :mod:`hybrid.time_words`;
:mod:`hybrid.fast_path` computes only the shortest prescribed length, for large batches.
Ties between words (:data:`TIE_TOLERANCE`) are broken by :mod:`hybrid.planner`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_choice
from hybrid.geometry import (
    check_finite,
    mod2pi,
)
from hybrid.modes import MODE_LETTERS, PAPER_MODES, ModeSet

__all__ = [
    "FAMILIES",
    "FREE_WORDS",
    "OBJECTIVES",
    "PAPER_FREE_WORDS",
    "PAPER_PRESCRIBED_WORDS",
    "PRESCRIBED_WORDS",
    "SRS_WORDS",
    "TIE_TOLERANCE",
    "TIME_FREE_WORDS",
    "TIME_ONLY_WORDS",
    "TIME_PRESCRIBED_WORDS",
    "WORDS",
    "Family",
    "Objective",
    "Rates",
    "WordBatch",
    "cost_rates",
    "free_word_lengths",
    "parse_word",
    "prescribed_word_lengths",
    "straight_arc_straight",
    "word_cost",
    "word_lengths",
]

#: The paper's words: RS±R for a prescribed goal heading, RS± and S±R for a free one.
PAPER_PRESCRIBED_WORDS: Final = ("RS+R", "RS-R")
PAPER_FREE_WORDS: Final = ("RS+", "RS-", "S+R", "S-R")
#: The straight-arc-straight words, in either heading case.
SRS_WORDS: Final = ("S+RS+", "S+RS-", "S-RS+", "S-RS-")
#: A word family: every word (a shortest path is one of them) or the paper's.
Family = Literal["complete", "paper"]
FAMILIES: Final = ("complete", "paper")
#: What "best" means: the shortest or the fastest path.
Objective = Literal["length", "time"]
OBJECTIVES: Final = ("length", "time")
#: Cost per unit length of each mode letter.
Rates = dict[str, float]
#: The complete families: a shortest path is one of these words.
PRESCRIBED_WORDS: Final = PAPER_PRESCRIBED_WORDS + SRS_WORDS
FREE_WORDS: Final = PAPER_FREE_WORDS + SRS_WORDS
#: The words only the time objective needs (:mod:`hybrid.time_words`): for a prescribed
#: and for a free goal heading.
TIME_PRESCRIBED_WORDS: Final = ("S-RS+R", "RS+RS-")
TIME_FREE_WORDS: Final = ("S-RS+RS-",)
TIME_ONLY_WORDS: Final = TIME_PRESCRIBED_WORDS + TIME_FREE_WORDS
WORDS: Final = PAPER_PRESCRIBED_WORDS + PAPER_FREE_WORDS + SRS_WORDS + TIME_ONLY_WORDS

#: Two words whose normalised lengths differ by less than this (times max(1, L)) tie.
TIE_TOLERANCE: Final = 1e-9

#: Below this tangent length (normalised) the two circles of RS±R coincide and the
#: tangent direction is undefined; the first arc then does all the turning.
_COINCIDENT: Final = 1e-12

#: Tolerance on the squared-distance tests of the two-segment words: a goal this close
#: to the turning circle (|w|² - 1 or the S±R discriminant) counts as on it.
_ON_CIRCLE: Final = 1e-13

#: Start and goal heading lines closer to parallel than this (|sin(α - β)|) have no
#: S±RS± path of their own.
_PARALLEL: Final = 1e-9

#: A straight of S±RS± shorter than this (normalised) fits either sign: rounding may
#: leave a zero straight at -1e-17.
_ZERO_STRAIGHT: Final = 1e-12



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
        One entry per word of :data:`PRESCRIBED_WORDS`: RS±R with segments
        ``(t, p, q)``, S±RS± with ``(|s1|, φ, |s2|)`` (feasible for the one sign pattern
        of :func:`straight_arc_straight`).
    """
    alpha, beta, d = _checked_queries(alpha=alpha, beta=beta, d=d)
    return {**_rsr_lengths(alpha, beta, d), **_srs_batches(*straight_arc_straight(alpha, beta, d))}


def _rsr_lengths(alpha: NDArray[np.float64], beta: NDArray[np.float64],
                 d: NDArray[np.float64]) -> dict[str, WordBatch]:
    """RS+R and RS-R (paper eq. 6–14)."""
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


def straight_arc_straight(
    alpha: ArrayLike, beta: ArrayLike, d: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Signed straights and arc of the S±RS± path (vectorised; see the module docstring).

    Parameters
    ----------
    alpha, beta : array_like
        Start and goal headings in the planning frame, rad.
    d : array_like
        Normalised distance, ≥ 0.

    Returns
    -------
    (s1, phi, s2) : tuple of numpy.ndarray
        First straight (signed: > 0 is S+, < 0 is S-), arc angle in [0, 2π) rad
        (clockwise), second straight (signed); NaN where the heading lines are
        parallel.
    """
    a, b, dd = np.broadcast_arrays(*(check_finite(n, v) for n, v in
                                     (("alpha", alpha), ("beta", beta), ("d", d))))
    phi = mod2pi(a - b)
    ax, ay = np.sin(a) - np.sin(b), np.cos(b) - np.cos(a)  # the arc's displacement
    det = np.cos(a) * np.sin(b) - np.sin(a) * np.cos(b)
    parallel = np.abs(det) < _PARALLEL
    safe = np.where(parallel, 1.0, det)
    rx, ry = dd - ax, -ay
    s1 = (rx * np.sin(b) - ry * np.cos(b)) / safe
    s2 = (np.cos(a) * ry - np.sin(a) * rx) / safe
    nan = np.full(a.shape, np.nan)
    return np.where(parallel, nan, s1), np.where(parallel, nan, phi), np.where(parallel, nan, s2)


def _srs_batches(s1: NDArray[np.float64], phi: NDArray[np.float64],
                 s2: NDArray[np.float64]) -> dict[str, WordBatch]:
    """The four S±RS± words from signed straights: each feasible where the signs match
    (a zero straight matches both)."""
    out = {}
    for word in SRS_WORDS:
        first, second = (1.0 if word[1] == "+" else -1.0), (1.0 if word[4] == "+" else -1.0)
        fits = (first * s1 >= -_ZERO_STRAIGHT) & (second * s2 >= -_ZERO_STRAIGHT)
        nan = np.full(np.shape(phi), np.nan)
        out[word] = _batch(word, np.where(fits, np.abs(s1), nan), np.where(fits, phi, nan),
                           np.where(fits, np.abs(s2), nan))
    return out


def free_word_lengths(alpha: ArrayLike, d: ArrayLike, *, family: Family = "complete",
                      objective: Objective = "length", modes: ModeSet = PAPER_MODES
                      ) -> dict[str, WordBatch]:
    """Segment lengths of the free-heading words: RS+, RS-, S+R, S-R and S±RS±.

    Parameters
    ----------
    alpha : array_like
        Start heading in the planning frame, rad.
    d : array_like
        Normalised start–goal distance, ≥ 0.
    family : {"complete", "paper"}
        Every word of :data:`FREE_WORDS`, or the paper's two-segment words only
        (:data:`PAPER_FREE_WORDS`, without the search the S±RS± words need).
    objective : {"length", "time"}, optional
        What the S±RS± search minimises over the free goal heading: the length, or the
        time with each mode's speed from ``modes``.  The time objective adds
        S-RS+RS- to the complete family (:mod:`hybrid.time_words`).
    modes : ModeSet, optional
        Mode speeds, for the time objective.

    Returns
    -------
    dict of str to WordBatch
        One entry per word of the family; segments in word order
        (arc then straight for RS±, straight then arc for S±R, straight, arc,
        straight for S±RS± at its best goal heading).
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
    check_choice("objective", objective, OBJECTIVES)
    if check_choice("family", family, FAMILIES) == "paper":
        return result
    from hybrid.free_srs import free_srs_batches

    result.update(free_srs_batches(alpha, d, result, cost_rates(objective, modes)))
    if objective == "time":
        from hybrid.time_words import time_word_lengths

        result.update(time_word_lengths(alpha, None, d, modes))
    return result


def cost_rates(objective: Objective, modes: ModeSet = PAPER_MODES) -> Rates:
    """Cost per unit length of each mode: 1 for the length, 1 / speed (s per R_min) for
    the time."""
    check_choice("objective", objective, OBJECTIVES)
    return {m: 1.0 if objective == "length" else 1.0 / modes[m].speed for m in MODE_LETTERS}


def word_cost(word: str, segments: ArrayLike, rates: Rates) -> NDArray[np.float64]:
    """Cost of a word's segments (shape (..., n_segments)) at ``rates``; NaN segments
    give NaN."""
    weights = np.array([rates[m] for m in parse_word(word)])
    return np.asarray(np.asarray(segments, dtype=float) @ weights)


def word_lengths(
    alpha: ArrayLike, beta: ArrayLike | None, d: ArrayLike, *, family: Family = "complete",
    objective: Objective = "length", modes: ModeSet = PAPER_MODES,
) -> dict[str, WordBatch]:
    """Every word of ``family`` that applies: prescribed words if ``beta`` is given, else
    free; under the time objective the complete family also holds the words of
    :mod:`hybrid.time_words`."""
    if beta is None:
        return free_word_lengths(alpha, d, family=family, objective=objective, modes=modes)
    batches = prescribed_word_lengths(alpha, beta, d)
    check_choice("objective", objective, OBJECTIVES)
    if check_choice("family", family, FAMILIES) == "paper":
        return {w: batches[w] for w in PAPER_PRESCRIBED_WORDS}
    if objective == "time":
        from hybrid.time_words import time_word_lengths

        a, b, dd = np.broadcast_arrays(*_checked_queries(alpha=alpha, beta=beta, d=d))
        batches.update(time_word_lengths(a, b, dd, modes))
    return batches
