"""Closed-form modified Dubins paths for the three-mode robot (paper §III).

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
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.geometry import (
    TWO_PI,
    WRAP_SNAP,
    Pose,
    check_finite,
    check_positive,
    mod2pi,
    planning_frame,
)
from hybrid.modes import MODE_LETTERS, PAPER_MODES, Mode, ModeSet, propagate

__all__ = [
    "FREE_WORDS",
    "PRESCRIBED_WORDS",
    "TIE_TOLERANCE",
    "WORDS",
    "Path",
    "Segment",
    "WordBatch",
    "free_word_lengths",
    "paper_rule_word",
    "parse_word",
    "plan",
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

Rule = Literal["best", "paper"]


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


# --------------------------------------------------------------------------- paths


@dataclass(frozen=True)
class Segment:
    """One segment of a path.

    Attributes
    ----------
    mode : Mode
        The motion mode driven along the segment.
    length : float
        Path length, world units.
    duration : float
        Time to drive it at the mode's speed, s.
    """

    mode: Mode
    length: float
    duration: float

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"mode", "length", "duration"}``."""
        return {"mode": self.mode.name, "length": self.length, "duration": self.duration}


@dataclass(frozen=True)
class Path:
    """A planned path: a word, its segments and the pose it starts from.

    Attributes
    ----------
    word : str
        The word, e.g. ``"RS+R"``.
    start : Pose
        Start pose, world frame.
    rmin : float
        Minimum turning radius, world units; R arcs have this radius.
    segments : tuple of Segment
        The segments in driving order (zero-length segments included).
    """

    word: str
    start: Pose
    rmin: float
    segments: tuple[Segment, ...] = field(default_factory=tuple)

    @property
    def length(self) -> float:
        """Total path length, world units."""
        return math.fsum(s.length for s in self.segments)

    @property
    def duration(self) -> float:
        """Total driving time, s (each mode at its own speed)."""
        return math.fsum(s.duration for s in self.segments)

    def __iter__(self) -> Iterator[Segment]:
        return iter(self.segments)

    def _geometry(self, segment: Segment) -> tuple[float, float]:
        """Unit-speed direction (+1/-1) and signed curvature (1/world units) of a segment."""
        return math.copysign(1.0, segment.mode.u1), segment.mode.curvature / self.rmin

    def _poses_at(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Poses at path lengths ``s`` (world units, sorted, within [0, length])."""
        out = np.empty((s.size, 3))
        pose = self.start.as_array()
        offset = 0.0
        bounds = np.cumsum([seg.length for seg in self.segments])
        for k, seg in enumerate(self.segments):
            last = k == len(self.segments) - 1
            mask = (s >= offset) & ((s <= bounds[k]) if last else (s < bounds[k]))
            direction, curvature = self._geometry(seg)
            out[mask] = propagate(pose, direction, curvature * direction, s[mask] - offset)
            pose = propagate(pose, direction, curvature * direction, seg.length)
            offset = bounds[k]
        return out

    def end_pose(self) -> Pose:
        """The pose reached at the end of the path, world frame (heading unwrapped)."""
        pose = self.start.as_array()
        for seg in self.segments:
            direction, curvature = self._geometry(seg)
            pose = propagate(pose, direction, curvature * direction, seg.length)
        return Pose.from_array(pose)

    def sample(
        self, step: float, *, by: Literal["length", "time"] = "length"
    ) -> NDArray[np.float64]:
        """Poses along the path at a fixed step, plus every mode switch and the end point.

        Parameters
        ----------
        step : float
            Spacing in world units (``by="length"``) or seconds (``by="time"``), > 0.
        by : {"length", "time"}
            What ``step`` measures.

        Returns
        -------
        numpy.ndarray, shape (n, 3)
            ``[x, y, theta]`` in the world frame, in driving order; the first row is the
            start and the last row is :meth:`end_pose`.
        """
        step = check_positive("step", step)
        if by == "length":
            s = np.arange(0.0, self.length, step)
        elif by == "time":
            s = self._length_at_time(np.arange(0.0, self.duration, step))
        else:
            raise ValueError(f"by must be 'length' or 'time', got {by!r}")
        # Switch points are included so that a cusp (S+ <-> S-, R -> S-) is a vertex of
        # the sampled polyline instead of being cut off by a chord.
        switches = np.cumsum([seg.length for seg in self.segments])
        s = np.unique(np.concatenate([s, switches, [0.0]]))
        poses = self._poses_at(s)
        poses[-1] = self.end_pose().as_array()
        return poses

    def _length_at_time(self, times: NDArray[np.float64]) -> NDArray[np.float64]:
        t_bounds = np.concatenate([[0.0], np.cumsum([seg.duration for seg in self.segments])])
        s_bounds = np.concatenate([[0.0], np.cumsum([seg.length for seg in self.segments])])
        return np.interp(times, t_bounds, s_bounds)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: word, segments, length, duration and final pose.

        The final heading is wrapped to (-π, π].
        """
        end = self.end_pose().wrapped()
        return {
            "word": self.word,
            "segments": [s.to_dict() for s in self.segments],
            "length": self.length,
            "duration": self.duration,
            "final_pose": end.to_dict(),
        }


def paper_rule_word(alpha: float) -> str:
    """The paper's two-segment rule (§III-C): RS+ when 0 ≤ α < π, else RS-."""
    return "RS+" if float(mod2pi(alpha)) < math.pi else "RS-"


def _make_path(
    word: str, lengths: Sequence[float], start: Pose, rmin: float, modes: ModeSet
) -> Path:
    segments = tuple(
        Segment(modes[letter], float(n) * rmin, modes[letter].duration(float(n)))
        for letter, n in zip(parse_word(word), lengths, strict=True)
    )
    return Path(word, start, rmin, segments)


def plan(
    start: Pose,
    goal_x: float,
    goal_y: float,
    goal_theta: float | None = None,
    *,
    rmin: float = 1.0,
    word: str | None = None,
    rule: Rule = "best",
    modes: ModeSet = PAPER_MODES,
) -> Path:
    """Plan the shortest modified Dubins path from ``start`` to a goal.

    Parameters
    ----------
    start : Pose
        Start pose, world frame.
    goal_x, goal_y : float
        Goal position, world units.
    goal_theta : float or None, optional
        Goal heading φ in rad (world frame); ``None`` leaves it free and plans a
        two-segment path.
    rmin : float, optional
        Minimum turning radius, world units.
    word : str or None, optional
        Force this word instead of choosing the shortest.
    rule : {"best", "paper"}, optional
        Free heading only: ``"best"`` takes the shortest of RS+, RS-, S+R, S-R;
        ``"paper"`` applies the paper's rule (:func:`paper_rule_word`).
    modes : ModeSet, optional
        Mode velocities, used for segment durations and tie-breaks.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        On non-finite input, ``rmin <= 0``, a word that does not fit the heading
        type, or a word that cannot reach the goal.
    """
    if not isinstance(start, Pose):
        raise TypeError(f"start must be a Pose, got {start!r}")
    if rule not in ("best", "paper"):
        raise ValueError(f"rule must be 'best' or 'paper', got {rule!r}")
    free = goal_theta is None
    frame = planning_frame(start, goal_x, goal_y, 0.0 if free else goal_theta, rmin)  # type: ignore[arg-type]
    batches = word_lengths(frame.alpha, None if free else frame.beta, frame.d)
    if word is not None:
        parse_word(word)
        if word not in batches:
            kind = "free" if free else "prescribed"
            raise ValueError(
                f"word {word!r} does not fit a {kind} goal heading; use one of {', '.join(batches)}"
            )
        chosen = word
    elif free and rule == "paper":
        chosen = paper_rule_word(frame.alpha)
    else:
        chosen = _shortest_word(batches, modes)
    batch = batches[chosen]
    if not bool(batch.feasible):
        raise ValueError(
            f"word {chosen!r} cannot reach goal ({goal_x}, {goal_y}) from {start}: "
            "the goal lies inside the start turning circle"
        )
    return _make_path(chosen, batch.segments.tolist(), start, frame.rmin, modes)


def _shortest_word(batches: dict[str, WordBatch], modes: ModeSet) -> str:
    """The shortest feasible word of a single query; near-ties go to the faster word."""
    lengths = {w: float(b.length) for w, b in batches.items()}
    best = min(lengths.values())
    tied = [w for w, n in lengths.items() if n <= best + TIE_TOLERANCE * max(1.0, best)]

    def duration(word: str) -> float:
        segs = batches[word].segments.tolist()
        return sum(modes[m].duration(n) for m, n in zip(parse_word(word), segs, strict=True))

    return min(tied, key=duration)
