"""The fastest (or shortest) path to a goal *disc*: the yardstick of a feedback law that
stops within ``goal_radius`` of its goal.

A path from a start outside the disc enters it through its boundary circle, so the best
path to the disc is the best free-heading path to the best point of that circle:

    T_disc(α, d, ρ) = min over ϑ of T*(start, goal + ρ (cos ϑ, sin ϑ)),

with T* the free-heading optimum of the complete family (:func:`hybrid.words.free_word_lengths`).
The minimum over ϑ is found on a grid of :data:`DISC_POINTS` boundary points and refined
by golden section between the best point's neighbours to 1e-10 rad.  This is exact up to
that tolerance *if* the minimiser's basin is wider than the grid step (2π / 256); the tests
compare it with a 4096-point grid and with the distance bound d − ρ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.free_srs import golden_section
from hybrid.geometry import TWO_PI, check_finite
from hybrid.modes import PAPER_MODES, ModeSet
from hybrid.words import (
    TIE_TOLERANCE,
    Objective,
    cost_rates,
    free_word_lengths,
    parse_word,
    word_cost,
)

__all__ = ["DISC_POINTS", "DiscPath", "best_to_disc", "time_to_disc", "time_to_pose"]

#: Boundary points of the first grid over ϑ.
DISC_POINTS: Final = 256
#: Golden-section tolerance on ϑ, rad.
_TOL: Final = 1e-10


@dataclass(frozen=True)
class DiscPath:
    """The best path to each goal disc of a batch.

    Attributes
    ----------
    cost : numpy.ndarray
        Its cost: time in s, or normalised length; 0 where the start is in the disc.
    word : numpy.ndarray of str
        Its word ("" where the start is in the disc).
    theta : numpy.ndarray
        Where it enters the disc: the boundary angle ϑ, rad, planning frame (NaN inside).
    """

    cost: NDArray[np.float64]
    word: NDArray[np.str_]
    theta: NDArray[np.float64]


def _to_point(alpha: NDArray[np.float64], d: NDArray[np.float64], radius: NDArray[np.float64],
              theta: NDArray[np.float64], objective: Objective, modes: ModeSet
              ) -> tuple[NDArray[np.float64], NDArray[np.str_]]:
    """Best free-heading cost (and word) to the boundary points ``theta``."""
    qx, qy = d + radius * np.cos(theta), radius * np.sin(theta)
    words = free_word_lengths(alpha - np.arctan2(qy, qx), np.hypot(qx, qy),
                              objective=objective, modes=modes)
    rates = cost_rates(objective, modes)
    names = sorted(words, key=lambda w: len(parse_word(w)))  # near-ties: fewest segments
    costs = np.stack([np.where(words[w].feasible,
                               word_cost(w, np.nan_to_num(words[w].segments), rates), np.inf)
                      for w in names])
    best = costs.min(axis=0)
    k = np.argmax(costs <= best + TIE_TOLERANCE * np.maximum(1.0, best), axis=0)
    return best, np.array(names)[k]


def best_to_disc(alpha: ArrayLike, d: ArrayLike, radius: ArrayLike, *,
                 objective: Objective = "time", modes: ModeSet = PAPER_MODES) -> DiscPath:
    """The fastest (or shortest) path from (0, 0, α) into the disc of ``radius`` around
    (d, 0), planning frame (R_min = 1; vectorised).

    Parameters
    ----------
    alpha : array_like
        Start heading, rad.
    d : array_like
        Normalised distance to the disc's centre, ≥ 0.
    radius : array_like
        Normalised radius of the disc, ≥ 0 (0: the point goal).
    objective : {"time", "length"}, optional
        Fastest (s, each mode at its speed from ``modes``) or shortest path.
    modes : ModeSet, optional
        Mode speeds.
    """
    a, dd, rr = np.broadcast_arrays(*(np.asarray(check_finite(n, v), dtype=float) for n, v in
                                      (("alpha", alpha), ("d", d), ("radius", radius))))
    if np.any(dd < 0) or np.any(rr < 0):
        raise ValueError(f"d and radius must be >= 0, got {d!r} and {radius!r}")
    shape = a.shape
    a, dd, rr = a.ravel(), dd.ravel(), rr.ravel()
    outside = dd > rr
    cost, word, theta = np.zeros(a.size), np.full(a.size, "", dtype="<U10"), np.full(a.size, np.nan)
    if outside.any():
        c, w, t = _search(a[outside], dd[outside], rr[outside], objective, modes)
        cost[outside], word[outside], theta[outside] = c, w, t
    return DiscPath(cost.reshape(shape), word.reshape(shape), theta.reshape(shape))


def _search(alpha: NDArray[np.float64], d: NDArray[np.float64], radius: NDArray[np.float64],
            objective: Objective, modes: ModeSet
            ) -> tuple[NDArray[np.float64], NDArray[np.str_], NDArray[np.float64]]:
    """Grid over the boundary, then golden section around each query's best point."""
    grid = np.arange(DISC_POINTS) * (TWO_PI / DISC_POINTS)
    n = alpha.size
    rep = (np.repeat(alpha, DISC_POINTS), np.repeat(d, DISC_POINTS), np.repeat(radius, DISC_POINTS))
    values = _to_point(*rep, np.tile(grid, n), objective, modes)[0].reshape(n, DISC_POINTS)
    k = np.argmin(values, axis=1)
    step = TWO_PI / DISC_POINTS
    lo, hi = grid[k] - step, grid[k] + step

    def f(theta: NDArray[np.float64]) -> NDArray[np.float64]:
        return _to_point(alpha, d, radius, theta, objective, modes)[0]

    refined = golden_section(f, lo, hi, _TOL)
    # keep the grid's best point where the refinement did not improve on it
    theta = np.where(f(refined) <= values[np.arange(n), k], refined, grid[k])
    cost, word = _to_point(alpha, d, radius, theta, objective, modes)
    return cost, word, np.mod(theta, TWO_PI)


def time_to_disc(alpha: ArrayLike, d: ArrayLike, radius: ArrayLike, *,
                 modes: ModeSet = PAPER_MODES) -> NDArray[np.float64]:
    """Time of the fastest path into the goal disc, s (see :func:`best_to_disc`)."""
    return best_to_disc(alpha, d, radius, objective="time", modes=modes).cost


def time_to_pose(alpha: ArrayLike, beta: ArrayLike, d: ArrayLike, *,
                 modes: ModeSet = PAPER_MODES) -> NDArray[np.float64]:
    """Time of the fastest path from (0, 0, α) to the pose (d, 0, β), s: the least time
    over the complete prescribed-heading family at the speeds of ``modes`` (closed forms,
    vectorised; 0 where the start is the pose).

    Parameters
    ----------
    alpha, beta : array_like
        Start and goal headings in the planning frame, rad.
    d : array_like
        Normalised distance to the goal, ≥ 0.
    modes : ModeSet, optional
        Mode speeds.
    """
    from hybrid.words import word_lengths

    words = word_lengths(alpha, beta, d, objective="time", modes=modes)
    rates = cost_rates("time", modes)
    costs = np.stack([np.where(b.feasible, word_cost(w, np.nan_to_num(b.segments), rates), np.inf)
                      for w, b in words.items()])
    return np.asarray(costs.min(axis=0))
