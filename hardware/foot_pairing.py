"""Which front/back candidate pair is the robot (:func:`choose_pair`).

A pair is *plausible* when its foot distance lies in ``foot_distance_mm`` and its two
blobs have similar areas (ratio at most ``max_area_ratio``: the markers are the same
size, so a foot merged with a touching red object is not a foot).

The *prediction* is a constant pose: the feet of the last good detection, for
``prediction_frames`` frames after it.  A foot can have moved from its predicted
position by at most ``max_step_mm`` per frame since then (the *step radius*).  A
plausible pair is then

- *consistent* if both its feet lie within the step radius: among these, the pair of
  smallest *prediction error* (front-foot plus back-foot distance from the predicted
  feet, mm) is chosen;
- *relocated* if neither does (the robot was moved, or the prediction is stale): used
  only when no pair is consistent, and chosen as without a prediction;
- *inconsistent* if one foot does and the other does not: one foot of the robot cannot
  jump while the other stays, so this is, e.g., a hidden front foot and a red object
  at a plausible distance from the back foot.  Never chosen (reason ``"foot_jump"``).

Without a prediction the pair whose distance is nearest the nominal one (the centre of
``foot_distance_mm``) is chosen.  Either way the choice is *ambiguous* (quality False,
reason ``"ambiguous"``) when the runner-up among the pairs considered scores within
``ambiguity_margin_mm`` of it (prediction error, or distance from the nominal): two
pairs that the prediction, or the spacing, cannot tell apart.  A second red object at
a plausible distance from the back foot therefore costs nothing while the robot is
tracked (its pair's prediction error exceeds the real pair's by about its distance
from the front foot) but stops acquisition without a prediction unless its distance
is clearly worse.  Left undetectable: a red object within the step radius of a hidden
front foot; and, while acquiring (no prediction), a red object of a foot's size at a
plausible distance from the back foot while the front foot is hidden (the one
plausible pair is taken, and then tracked).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from hardware.tracker import TrackerConfig

__all__ = ["PairChoice", "Prediction", "choose_pair"]


class Prediction(NamedTuple):
    """Where the feet are expected, and how far they may be from there.

    Attributes
    ----------
    front_mm, back_mm : numpy.ndarray, shape (2,)
        Predicted foot positions, world frame, mm.
    radius_mm : float
        Step radius: a foot farther than this from its prediction has moved too far.
    """

    front_mm: NDArray[np.float64]
    back_mm: NDArray[np.float64]
    radius_mm: float


class PairChoice(NamedTuple):
    """Result of :func:`choose_pair`: candidate indices, reason, plausible pairs."""

    front: int
    back: int
    reason: str
    pairs: int


def choose_pair(front_mm: ArrayLike, back_mm: ArrayLike, config: TrackerConfig,
                predicted: Prediction | None = None, *,
                areas: tuple[Sequence[float], Sequence[float]] | None = None) -> PairChoice:
    """Choose the front/back candidate pair that is the robot (rules in the module notes).

    Parameters
    ----------
    front_mm, back_mm : array_like, shape (n, 2) and (m, 2), n, m >= 1
        Candidate front and back feet, world frame, mm.
    config : TrackerConfig
        Foot distance range, area ratio and ambiguity margin.
    predicted : Prediction, optional
        Predicted feet and step radius (none: the robot is being acquired).
    areas : tuple of sequences of float, optional
        Blob areas of the front and back candidates (any unit; none: not checked).

    Returns
    -------
    PairChoice
        Indices of the chosen front and back candidates, the reason (``"ok"``,
        ``"no_pair_in_range"``, ``"unequal_feet"``, ``"foot_jump"`` or
        ``"ambiguous"``; for all but ``"ok"`` the best-scored pair is returned) and the
        number of plausible pairs.
    """
    pairs = _pairs(np.asarray(front_mm, float).tolist(), np.asarray(back_mm, float).tolist(),
                   config, predicted, areas)
    in_range = [p for p in pairs if p.in_range]
    plausible = [p for p in in_range if p.similar]
    if not plausible:
        reason = "unequal_feet" if in_range else "no_pair_in_range"
        best = min(in_range or pairs, key=lambda p: p.spacing_error)
        return PairChoice(best.front, best.back, reason, 0)
    margin, n = config.ambiguity_margin_mm, len(plausible)
    if predicted is None:
        return _best(plausible, lambda p: p.spacing_error, margin, n)
    consistent = [p for p in plausible if p.near_front and p.near_back]
    if consistent:
        return _best(consistent, lambda p: p.error, margin, n)
    relocated = [p for p in plausible if not p.near_front and not p.near_back]
    if relocated:
        return _best(relocated, lambda p: p.spacing_error, margin, n)
    best = min(plausible, key=lambda p: p.error)
    return PairChoice(best.front, best.back, "foot_jump", n)


class _Pair(NamedTuple):
    """One front/back candidate pair as :func:`choose_pair` sees it."""

    front: int
    back: int
    spacing_error: float  # |distance - nominal|, mm
    in_range: bool        # distance within foot_distance_mm
    similar: bool         # blob areas within max_area_ratio
    error: float          # prediction error (0 without a prediction), mm
    near_front: bool      # front foot within the step radius of its prediction
    near_back: bool       # back foot within the step radius of its prediction


def _pairs(fronts: list[list[float]], backs: list[list[float]], config: TrackerConfig,
           predicted: Prediction | None,
           areas: tuple[Sequence[float], Sequence[float]] | None) -> list[_Pair]:
    """Every front/back pair, front-major (plain Python: the usual case is one pair)."""
    lo, hi = config.foot_distance_mm
    nominal, ratio = config.nominal_distance_mm, config.max_area_ratio
    if predicted is None:
        ef, eb, r = [0.0] * len(fronts), [0.0] * len(backs), math.inf
    else:
        ef = [math.dist(f, predicted.front_mm) for f in fronts]
        eb = [math.dist(b, predicted.back_mm) for b in backs]
        r = predicted.radius_mm
    out = []
    for i, f in enumerate(fronts):
        for j, b in enumerate(backs):
            d = math.dist(f, b)
            similar = areas is None or (max(areas[0][i], areas[1][j])
                                        <= ratio * min(areas[0][i], areas[1][j]))
            out.append(_Pair(i, j, abs(d - nominal), lo <= d <= hi, similar, ef[i] + eb[j],
                             ef[i] <= r, eb[j] <= r))
    return out


def _best(pool: list[_Pair], score: Callable[[_Pair], float], margin: float,
          plausible: int) -> PairChoice:
    """The lowest-scored pair of ``pool``; ambiguous if the runner-up is within
    ``margin`` of it."""
    ranked = sorted(pool, key=score)
    clear = len(ranked) == 1 or score(ranked[1]) - score(ranked[0]) >= margin
    return PairChoice(ranked[0].front, ranked[0].back, "ok" if clear else "ambiguous",
                      plausible)

