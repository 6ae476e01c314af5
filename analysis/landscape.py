"""The length landscape of the closed-form words (the analysis of paper Fig. 3 and 5).

* :func:`critical_angles` — the goal headings β_c(α, d) at which the set of shortest
  prescribed-heading words changes (paper Fig. 3(a)–(b)).  Because the arcs of RS+R
  and RS-R differ by exactly ±π, the two lengths differ by -2π, 0 or +2π: the set
  of shortest words is {RS+R}, {RS-R} or both (a tie), and β_c are the boundaries.
* :func:`free_heading_optimum` — L*(α, d) = min over β of min(L_RS+R, L_RS-R), and the
  minimiser β* (paper Fig. 3(k)–(l)).
* :func:`two_segment_increase` — the extra length of a two-segment path over L*, for
  the paper's rule or the best of the four two-segment words (paper Fig. 5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_choice, check_int
from hybrid.geometry import TWO_PI, check_finite, check_positive, mod2pi
from hybrid.words import TIE_TOLERANCE, free_word_lengths, prescribed_word_lengths

__all__ = [
    "FreeHeadingOptimum",
    "critical_angles",
    "free_heading_optimum",
    "increase_summary",
    "shortest_word_label",
    "two_segment_increase",
]


def shortest_word_label(alpha: ArrayLike, beta: ArrayLike, d: ArrayLike) -> NDArray[np.int8]:
    """Which prescribed-heading word is shortest: +1 RS+R, -1 RS-R, 0 both (a tie).

    Parameters
    ----------
    alpha, beta : array_like
        Start and goal headings in the planning frame, rad.
    d : array_like
        Normalised distance, ≥ 0.
    """
    words = prescribed_word_lengths(alpha, beta, d)
    plus, minus = words["RS+R"].length, words["RS-R"].length
    tol = TIE_TOLERANCE * np.maximum(1.0, np.minimum(plus, minus))
    return np.where(plus < minus - tol, 1, np.where(minus < plus - tol, -1, 0)).astype(np.int8)


def critical_angles(alpha: float, d: float, *, resolution: int = 4096) -> list[float]:
    """Every β in [0, 2π) where the set of shortest prescribed-heading words changes.

    Parameters
    ----------
    alpha : float
        Start heading in the planning frame, rad.
    d : float
        Normalised distance, ≥ 0.
    resolution : int, optional
        Number of β samples used to bracket the changes before bisection; changes
        closer together than 2π/resolution may be missed.

    Returns
    -------
    list of float
        The critical angles β_c in rad, ascending, each to about 1e-12 rad.
    """
    alpha = float(check_finite("alpha", alpha))
    d = float(check_finite("d", d))
    if d < 0.0:
        raise ValueError(f"d must be >= 0, got {d!r}")
    check_int("resolution", resolution, 8)
    grid = np.linspace(0.0, TWO_PI, resolution + 1)
    labels = shortest_word_label(alpha, grid, d)
    changes = np.flatnonzero(labels[1:] != labels[:-1])
    roots = [_bisect_label(alpha, d, grid[k], grid[k + 1], labels[k]) for k in changes]
    return sorted({float(mod2pi(r)) for r in roots})


def _bisect_label(alpha: float, d: float, lo: float, hi: float, lo_label: int) -> float:
    while hi - lo > 1e-13:
        mid = 0.5 * (lo + hi)
        if shortest_word_label(alpha, mid, d) == lo_label:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class FreeHeadingOptimum:
    """The shortest prescribed-heading path over all goal headings.

    Attributes
    ----------
    alpha, d : numpy.ndarray
        The queries (planning-frame start heading in rad, normalised distance).
    length : numpy.ndarray
        L*(α, d), normalised.
    beta : numpy.ndarray
        β*(α, d) in [0, 2π) rad, the goal heading that attains it.
    """

    alpha: NDArray[np.float64]
    d: NDArray[np.float64]
    length: NDArray[np.float64]
    beta: NDArray[np.float64]

    def to_dict(self) -> dict[str, Any]:
        """Return the arrays as lists."""
        return {k: getattr(self, k).tolist() for k in ("alpha", "d", "length", "beta")}


def _shortest_over_words(alpha: NDArray[Any], beta: NDArray[Any], d: NDArray[Any]) -> NDArray[Any]:
    words = prescribed_word_lengths(alpha, beta, d)
    return np.minimum(words["RS+R"].length, words["RS-R"].length)


def free_heading_optimum(
    alpha: ArrayLike,
    d: ArrayLike,
    *,
    resolution: int = 1024,
    candidates: int = 4,
    zoom_points: int = 32,
    zooms: int = 7,
) -> FreeHeadingOptimum:
    """L*(α, d) and β*(α, d): minimise min(L_RS+R, L_RS-R) over the goal heading β.

    The objective is piecewise smooth with jumps of 2π where an arc wraps, and its
    minimum often sits right at such a jump, so bracketing methods (golden section,
    Brent) are unreliable.  Instead: a grid over β, then repeated zooms (a finer grid
    over ± one step) around the best ``candidates`` grid points, always keeping the
    best point seen.  Vectorised over all queries.

    Parameters
    ----------
    alpha : array_like
        Start headings in the planning frame, rad.
    d : array_like
        Normalised distances, ≥ 0; broadcast against ``alpha``.
    resolution : int, optional
        Number of points of the first β grid.
    candidates : int, optional
        How many of the best grid points are refined.
    zoom_points, zooms : int, optional
        Points per zoom grid and number of zooms; the final resolution is
        2π / resolution / (zoom_points / 2) ** zooms rad.
    """
    alpha, d = (check_finite(n, v) for n, v in (("alpha", alpha), ("d", d)))
    alpha, d = np.broadcast_arrays(alpha, d)
    if np.any(d < 0.0):
        raise ValueError(f"d must be >= 0, got {d!r}")
    a, dd = alpha[..., None], d[..., None]
    grid = np.linspace(0.0, TWO_PI, resolution, endpoint=False)
    lengths = _shortest_over_words(a, grid, dd)
    order = np.argsort(lengths, axis=-1)[..., :candidates]
    centre = grid[order]  # (..., candidates)
    best_len = np.take_along_axis(lengths, order, axis=-1)
    step = TWO_PI / resolution
    offsets = np.linspace(-1.0, 1.0, zoom_points + 1)
    for _ in range(zooms):
        trial = centre[..., None] + step * offsets  # (..., candidates, zoom_points + 1)
        values = _shortest_over_words(a[..., None], trial, dd[..., None])
        k = np.argmin(values, axis=-1)[..., None]
        found = np.take_along_axis(values, k, axis=-1)[..., 0]
        better = found < best_len
        centre = np.where(better, np.take_along_axis(trial, k, axis=-1)[..., 0], centre)
        best_len = np.minimum(found, best_len)
        step *= 2.0 / zoom_points
    pick = np.argmin(best_len, axis=-1)[..., None]
    return FreeHeadingOptimum(
        alpha=np.asarray(alpha, dtype=float),
        d=np.asarray(d, dtype=float),
        length=np.take_along_axis(best_len, pick, axis=-1)[..., 0],
        beta=mod2pi(np.take_along_axis(centre, pick, axis=-1)[..., 0]),
    )


def two_segment_increase(
    alpha: ArrayLike,
    d: ArrayLike,
    rule: Literal["paper", "best"] = "paper",
    *,
    optimum: FreeHeadingOptimum | None = None,
) -> NDArray[np.float64]:
    """Extra normalised length of a two-segment path over the optimum L*(α, d) (Fig. 5).

    Parameters
    ----------
    alpha, d : array_like
        Planning-frame start heading (rad) and normalised distance.
    rule : {"paper", "best"}
        ``"paper"``: RS+ for 0 ≤ α < π, else RS- (paper §III-C); ``"best"``: the
        shortest of RS+, RS-, S+R, S-R.
    optimum : FreeHeadingOptimum, optional
        A precomputed :func:`free_heading_optimum` for the same queries.

    Returns
    -------
    numpy.ndarray
        L_two-segment - L*; ``inf`` where the rule's word cannot reach the goal.
    """
    alpha, d = (check_finite(n, v) for n, v in (("alpha", alpha), ("d", d)))
    alpha, d = np.broadcast_arrays(alpha, d)
    check_choice("rule", rule, ("paper", "best"))
    words = free_word_lengths(alpha, d, family="paper")
    if rule == "paper":
        forward = mod2pi(alpha) < math.pi
        two = np.where(forward, words["RS+"].length, words["RS-"].length)
    else:
        two = np.min(np.stack([w.length for w in words.values()]), axis=0)
    opt = optimum if optimum is not None else free_heading_optimum(alpha, d)
    return np.asarray(two - opt.length)


def increase_summary(
    d_values: ArrayLike, *, n_alpha: int = 360, rule: Literal["paper", "best"] = "paper"
) -> list[dict[str, float]]:
    """Maximum and mean two-segment increase over α for each d (the numbers behind Fig. 5).

    Parameters
    ----------
    d_values : array_like
        Normalised distances, each > 0.
    n_alpha : int, optional
        Number of α grid points on [0, 2π).
    rule : {"paper", "best"}
        See :func:`two_segment_increase`.

    Returns
    -------
    list of dict
        Per d: ``max_increase`` and ``mean_increase`` (normalised, over the α where
        the rule's word reaches the goal), ``argmax_alpha`` (rad), ``relative_max``
        (max of increase / L*) and ``infeasible_fraction`` (share of α for which the
        rule's word cannot reach the goal: it lies inside the start turning circle).
    """
    ds = check_finite("d_values", d_values).ravel()
    for value in ds:
        check_positive("d_values", float(value))
    alpha = np.linspace(0.0, TWO_PI, n_alpha, endpoint=False)
    rows = []
    for d in ds:
        opt = free_heading_optimum(alpha, d)
        inc = two_segment_increase(alpha, d, rule, optimum=opt)
        feasible = np.isfinite(inc)
        finite = np.where(feasible, inc, -np.inf)
        k = int(np.argmax(finite))
        rows.append(
            {
                "d": float(d),
                "max_increase": float(inc[k]),
                "mean_increase": float(np.mean(inc[feasible])),
                "argmax_alpha": float(alpha[k]),
                "relative_max": float(np.max(finite / opt.length)),
                "infeasible_fraction": float(1.0 - np.mean(feasible)),
            }
        )
    return rows
