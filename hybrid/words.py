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

**Free heading S±RS±** (the cusp words S+RS-, S-RS+ beat every two-segment word for
some starts).  The goal heading β = α - φ is free: the length
``L(φ) = |s1(φ)| + φ + |s2(φ)|`` is minimised over φ on (0, π) and (π, 2π) — poles at
the parallel headings φ = 0, π — by an exact one-dimensional search: a grid of
:data:`_FREE_GRID` points per interval, then golden-section refinement of the best
bracket to :data:`_FREE_TOL` rad.  No closed form: transversality (λ_θ(T) = 0) gives a
quartic in tan(φ/2) per sign pattern, and a search of a one-dimensional smooth function
is simpler to trust than its roots.

Ties between words of equal length (within :data:`TIE_TOLERANCE`) go to the
faster word, since the modes have different speeds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_choice, check_int
from hybrid.geometry import (
    TWO_PI,
    WRAP_SNAP,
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
    "TIME_ONLY_WORDS",
    "WORDS",
    "Family",
    "Objective",
    "Rates",
    "WordBatch",
    "cost_rates",
    "free_word_lengths",
    "parse_word",
    "prescribed_word_lengths",
    "shortest_prescribed_length",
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
#: The words only the time objective needs (:mod:`hybrid.time_words`).
TIME_ONLY_WORDS: Final = ("S-RS+R", "RS+RS-", "S-RS+RS-")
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

#: Free-heading S±RS±: grid points per open interval of φ, and the golden-section
#: tolerance on φ, rad.
_FREE_GRID: Final = 512
_FREE_TOL: Final = 1e-12
#: Free-heading S±RS± queries searched at a time (bounds the grid's memory), and the
#: most queries refined one at a time in Python floats instead.
_FREE_CHUNK: Final = 256
_FREE_SCALAR: Final = 8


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


def _srs_rates(rates: Rates) -> NDArray[np.float64]:
    """Cost per unit length of each segment of each S±RS± word, shape (4, 3)."""
    return np.array([[rates[w[:2]], rates["R"], rates[w[3:]]] for w in SRS_WORDS])


def _free_srs_batches(alpha: NDArray[np.float64], d: NDArray[np.float64],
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

    values = length(grid[None, None, :])
    k = np.argmin(values, axis=-1)[..., None]
    on_grid = grid[k]
    phi = _golden_section(length, grid[np.maximum(k - 1, 0)],
                          grid[np.minimum(k + 1, grid.size - 1)])
    # the refinement never loses the grid's best point (a bracket may be part infeasible)
    phi = np.where(length(phi) <= np.take_along_axis(values, k, axis=-1), phi, on_grid)
    s1, s2 = _signed_straights(a, phi, dd)
    found = np.isfinite(np.take_along_axis(values, k, axis=-1))
    segments = np.where(found, np.concatenate([np.abs(s1), phi, np.abs(s2)], axis=-1), np.nan)
    return {w: segments[i] for i, w in enumerate(SRS_WORDS)}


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
    """:func:`_golden_section` of one bracket, in Python floats."""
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


def _golden_section(f: Any, lo: NDArray[np.float64], hi: NDArray[np.float64]
                    ) -> NDArray[np.float64]:
    """The minimiser of ``f`` on each bracket ``[lo, hi]`` (vectorised golden section,
    to :data:`_FREE_TOL`)."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    f1, f2 = f(x1), f(x2)
    while np.max(hi - lo) > _FREE_TOL:
        left = f1 <= f2  # the minimum lies in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2n = np.where(left, x1, lo + ratio * (hi - lo))
        x1n = np.where(left, hi - ratio * (hi - lo), x2)
        fnew = f(np.where(left, x1n, x2n))
        f2, f1 = np.where(left, f1, fnew), np.where(left, fnew, f2)
        x1, x2 = x1n, x2n
    return (lo + hi) / 2.0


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
    result.update(_free_srs_batches(alpha, d, result, cost_rates(objective, modes)))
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
    workers = _available_cores() if threads is None else check_int("threads", threads, 1)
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


def _available_cores() -> int:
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
