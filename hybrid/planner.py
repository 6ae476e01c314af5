"""Modified Dubins paths of the three-mode robot (paper §III): the planner and its paths.

:func:`plan` picks the shortest word for a start pose and a goal (prescribed or free
heading) from the closed forms of :mod:`hybrid.words` (their derivation is there) and
returns a :class:`Path`: segments, durations with each mode's own speed, sampling with
the switch points.  By default it searches the complete family — RS+R, RS-R and S±RS±
for a prescribed heading; RS±, S±R and S±RS± for a free one — whose shortest word is
the shortest path (docs/optimality.md; checked by ``softdubins verify``); the paper's
choice (RS±R; its two-segment rule) stays available as ``family="paper"``.  With
``objective="time"`` it returns the fastest path instead, each mode at its own speed,
from the time-optimal family (the same words timed, plus :mod:`hybrid.time_words`).
Ties between words of equal length (within :data:`hybrid.words.TIE_TOLERANCE`) go to
the faster word, ties in time to the shorter.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from hybrid.checks import check_choice
from hybrid.geometry import (
    Pose,
    check_positive,
    mod2pi,
    planning_frame,
)
from hybrid.modes import PAPER_MODES, Mode, ModeSet, propagate
from hybrid.words import (
    FAMILIES,
    OBJECTIVES,
    SRS_WORDS,
    TIE_TOLERANCE,
    TIME_ONLY_WORDS,
    Family,
    Objective,
    WordBatch,
    parse_word,
    word_lengths,
)

__all__ = ["Path", "Segment", "paper_rule_word", "plan"]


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
    family: Family = "complete",
    objective: Objective = "length",
    modes: ModeSet = PAPER_MODES,
) -> Path:
    """Plan the shortest (or fastest) modified Dubins path from ``start`` to a goal.

    Parameters
    ----------
    start : Pose
        Start pose, world frame.
    goal_x, goal_y : float
        Goal position, world units.
    goal_theta : float or None, optional
        Goal heading φ in rad (world frame); ``None`` leaves it free.
    rmin : float, optional
        Minimum turning radius, world units.
    word : str or None, optional
        Force this word (any word of :data:`hybrid.words.WORDS` that fits the heading
        case) instead of choosing one.
    family : {"complete", "paper"}, optional
        ``"complete"``: the best word of the complete family (the shortest path, or the
        fastest).  ``"paper"``: the paper's choice — the better of RS+R and RS-R, or
        for a free heading its two-segment rule (:func:`paper_rule_word`).
    objective : {"length", "time"}, optional
        ``"length"``: the shortest path; ``"time"``: the fastest, each mode at its own
        speed from ``modes`` (the complete family then includes the words of
        :mod:`hybrid.time_words`, and free-heading S±RS± are timed, not measured).
    modes : ModeSet, optional
        Mode velocities, used for segment durations, the time objective and tie-breaks.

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
    check_choice("family", family, FAMILIES)
    free = goal_theta is None
    frame = planning_frame(start, goal_x, goal_y, 0.0 if free else goal_theta, rmin)  # type: ignore[arg-type]
    check_choice("objective", objective, OBJECTIVES)
    searched = family if word is None or word in SRS_WORDS + TIME_ONLY_WORDS else "paper"
    batches = word_lengths(frame.alpha, None if free else frame.beta, frame.d, family=searched,
                           objective="time" if word in TIME_ONLY_WORDS else objective,
                           modes=modes)
    if word is not None:
        parse_word(word)
        if word not in batches:
            kind = "free" if free else "prescribed"
            raise ValueError(
                f"word {word!r} does not fit a {kind} goal heading; use one of {', '.join(batches)}"
            )
        chosen = word
    elif free and family == "paper":
        chosen = paper_rule_word(frame.alpha)
    else:
        chosen = _best_word(batches, modes, objective)
    batch = batches[chosen]
    if not bool(batch.feasible):
        why = ("its straights point the other way here (one S±RS± word fits a goal), or "
               "the heading lines are parallel" if chosen in SRS_WORDS
               else "its arcs are fixed by the mode speeds and a straight would run "
               "backwards here" if chosen in TIME_ONLY_WORDS
               else "the goal lies inside the start turning circle")
        raise ValueError(f"word {chosen!r} cannot reach goal ({goal_x}, {goal_y}) from "
                         f"{start}: {why}")
    return _make_path(chosen, batch.segments.tolist(), start, frame.rmin, modes)


def _best_word(batches: dict[str, WordBatch], modes: ModeSet, objective: Objective) -> str:
    """The best feasible word of a single query under ``objective``.

    Near-ties in length go to the faster word and near-ties in time to the shorter one,
    then to the word with fewer segments: a longer word whose end segment has shrunk to
    rounding noise is the word it degenerates to.
    """
    lengths = {w: float(b.length) for w, b in batches.items()}

    def duration(word: str) -> float:
        segs = batches[word].segments.tolist()
        if not all(math.isfinite(n) for n in segs):
            return math.inf
        return sum(modes[m].duration(n) for m, n in zip(parse_word(word), segs, strict=True))

    durations = {w: duration(w) for w in batches}
    first, second = (lengths, durations) if objective == "length" else (durations, lengths)
    tied = _near_minimum(first)
    best = _near_minimum({w: second[w] for w in tied})
    return min(best, key=lambda w: len(parse_word(w)))


def _near_minimum(values: dict[str, float]) -> list[str]:
    """The keys whose value lies within :data:`TIE_TOLERANCE` (relative) of the minimum."""
    best = min(values.values())
    return [k for k, v in values.items() if v <= best + TIE_TOLERANCE * max(1.0, abs(best))]
