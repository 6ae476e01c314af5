"""The length landscape of the closed-form words (the analysis of paper Fig. 3 and 5).

* :func:`critical_angles` — the goal headings β_c(α, d) at which the set of shortest
  prescribed-heading words changes (paper Fig. 3(a)–(b)).  Because the arcs of RS+R
  and RS-R differ by exactly ±π, the two lengths differ by -2π, 0 or +2π: the set
  of shortest words is {RS+R}, {RS-R} or both (a tie), and β_c are the boundaries.
* :func:`free_heading_optimum` — L*(α, d) = min over β of min(L_RS+R, L_RS-R), and the
  minimiser β* (paper Fig. 3(k)–(l)).
* :func:`two_segment_increase` — the extra length of a two-segment path over the
  shortest path, for the paper's rule or the best of the four two-segment words (paper
  Fig. 5); :func:`sup_increase` its supremum over α, :func:`increase_summary` both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_choice, check_int
from hybrid.geometry import TWO_PI, check_finite, check_positive, mod2pi
from hybrid.words import TIE_TOLERANCE, WordBatch, free_word_lengths, prescribed_word_lengths

__all__ = [
    "MAX_ALPHA_POINTS",
    "FreeHeadingOptimum",
    "Supremum",
    "critical_angles",
    "free_heading_optimum",
    "increase_summary",
    "shortest_free_length",
    "shortest_word_label",
    "sup_increase",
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


def _shortest(batches: dict[str, WordBatch], words: Sequence[str] | None = None
              ) -> NDArray[np.float64]:
    """Per query, the shortest length among ``words`` (all of ``batches`` by default)."""
    return np.min(np.stack([batches[w].length for w in (words or batches)]), axis=0)


def shortest_free_length(alpha: ArrayLike, d: ArrayLike) -> NDArray[np.float64]:
    """The free-heading shortest length: the shortest word of the complete family
    (two-segment words and S±RS±, :func:`hybrid.words.free_word_lengths`)."""
    return _shortest(free_word_lengths(alpha, d))


def _rule_length(alpha: NDArray[np.float64], d: NDArray[np.float64],
                 rule: Literal["paper", "best"]) -> NDArray[np.float64]:
    """Length of the two-segment path a rule picks (inf where it cannot reach the goal)."""
    words = free_word_lengths(alpha, d, family="paper")
    if rule == "paper":
        forward = mod2pi(alpha) < math.pi
        return np.where(forward, words["RS+"].length, words["RS-"].length)
    return _shortest(words)


def two_segment_increase(
    alpha: ArrayLike,
    d: ArrayLike,
    rule: Literal["paper", "best"] = "paper",
    *,
    optimum: FreeHeadingOptimum | None = None,
) -> NDArray[np.float64]:
    """Extra normalised length of a two-segment path over the shortest path (Fig. 5).

    Parameters
    ----------
    alpha, d : array_like
        Planning-frame start heading (rad) and normalised distance.
    rule : {"paper", "best"}
        ``"paper"``: RS+ for 0 ≤ α < π, else RS- (paper §III-C); ``"best"``: the
        shortest of RS+, RS-, S+R, S-R.
    optimum : FreeHeadingOptimum, optional
        The reference length: by default the shortest path of the complete family
        (:func:`shortest_free_length`); pass :func:`free_heading_optimum` for the
        paper's L* (min over β of RS±R), as paper Fig. 5 does.

    Returns
    -------
    numpy.ndarray
        L_two-segment - L_reference; ``inf`` where the rule's word cannot reach the goal.
    """
    alpha, d = (check_finite(n, v) for n, v in (("alpha", alpha), ("d", d)))
    alpha, d = np.broadcast_arrays(alpha, d)
    check_choice("rule", rule, ("paper", "best"))
    reference = optimum.length if optimum is not None else shortest_free_length(alpha, d)
    return np.asarray(_rule_length(alpha, d, rule) - reference)


#: Largest α grid of :func:`increase_summary`; the supremum makes finer grids pointless.
MAX_ALPHA_POINTS: Final = 10_000_000
#: α points evaluated at a time (memory is bounded by this, not by the grid).
_ALPHA_CHUNK: Final = 1 << 14
#: Points per piece of the grid that brackets the supremum before it is refined.
_SUP_GRID: Final = 4097
#: Distance from a piece's open end at which the word's one-sided limit is evaluated,
#: rad: well above WRAP_SNAP (an arc within it of 2π is taken as 0); the limit is
#: extrapolated from there.
_LIMIT_STEP: Final = 1e-7


@dataclass(frozen=True)
class Supremum:
    """The supremum over α of a rule's increase, for one d.

    Attributes
    ----------
    value : float
        sup over α of the increase, normalised (R_min units).
    alpha : float
        Where it is reached, rad, or — if ``attained`` is False — the limit point it is
        approached at (from below).
    attained : bool
        False where the supremum is a one-sided limit at a jump (the paper's rule
        switches from RS+ to RS- at α = π, so its loss is largest just below π and never
        reached; the two-segment words' arcs wrap at α = 2π).
    """

    value: float
    alpha: float
    attained: bool


def sup_increase(d: float, rule: Literal["paper", "best"] = "paper") -> Supremum:
    """The supremum over α ∈ [0, 2π) of the two-segment increase, for one d.

    On each piece of α where the rule keeps its word or words (the paper's rule: RS+ on
    [0, π), RS- on [π, 2π); the best word: [0, 2π)) the increase is the word's length, a
    smooth closed form, minus the shortest length L*, which is continuous in α but
    climbs like a square root towards the piece's open end (the rule's loss just below
    α = π grows like sqrt(π - α) towards its limit, so grids understate it).  The
    supremum on a piece is therefore the larger of

    * the limit at its open end: the word's length extrapolated linearly from
      ``end -`` :data:`_LIMIT_STEP` and twice that (error of order step², below 1e-12)
      minus L* at the end itself, and
    * the interior maximum: a grid of :data:`_SUP_GRID` points, the best bracket refined
      by bounded Brent search to 1e-12 rad.

    Assumes no interior spike narrower than the grid step (2π / 8192 rad);
    `tests/test_landscape.py` checks the paper rule's supremum against its closed form
    π + 2 atan(1/d) and every supremum against a fine grid.

    Raises
    ------
    ValueError
        On a d that is not finite and > 0, or an unknown rule.
    """
    from scipy.optimize import minimize_scalar

    d = check_positive("d", float(check_finite("d", d)))
    check_choice("rule", rule, ("paper", "best"))
    pieces = ((("RS+",), 0.0, math.pi), (("RS-",), math.pi, TWO_PI)) if rule == "paper" else (
        (("RS+", "RS-", "S+R", "S-R"), 0.0, TWO_PI),)
    best = Supremum(-math.inf, math.nan, True)
    for words, lo, hi in pieces:
        def own(a: NDArray[np.float64], words: tuple[str, ...] = words) -> NDArray[np.float64]:
            return _shortest(free_word_lengths(a, np.full(a.shape, d), family="paper"), words)

        def increase(a: NDArray[np.float64]) -> NDArray[np.float64]:
            out = own(a) - shortest_free_length(a, np.full(a.shape, d))
            return np.where(np.isfinite(out), out, -np.inf)

        grid = np.linspace(lo, hi, _SUP_GRID, endpoint=False)
        values = increase(grid)
        k = int(np.argmax(values))
        candidate = Supremum(float(values[k]), float(grid[k]), True)
        if 0 < k < grid.size - 1 and np.isfinite(values[k]):
            res = minimize_scalar(lambda a: -float(increase(np.array([a]))[0]),
                                  bounds=(grid[k - 1], grid[k + 1]), method="bounded",
                                  options={"xatol": 1e-12})
            if -res.fun > candidate.value:
                candidate = Supremum(float(-res.fun), float(res.x), True)
        near = own(np.array([hi - _LIMIT_STEP, hi - 2 * _LIMIT_STEP]))
        limit = float(2 * near[0] - near[1]  # linear extrapolation: error O(step²)
                      - shortest_free_length(np.array([hi]), np.array([d]))[0])
        if math.isfinite(limit) and limit > candidate.value:
            candidate = Supremum(limit, hi, False)
        if candidate.value > best.value:
            best = candidate
    return best


def increase_summary(
    d_values: ArrayLike, *, n_alpha: int = 360, rule: Literal["paper", "best"] = "paper"
) -> list[dict[str, float | bool]]:
    """The two-segment increase over α for each d: grid statistics and the supremum (the
    numbers behind Fig. 5, against the shortest path of the complete family).

    Parameters
    ----------
    d_values : array_like
        Normalised distances, each > 0.
    n_alpha : int, optional
        Number of α grid points on [0, 2π), at most :data:`MAX_ALPHA_POINTS`; worked
        through in chunks, so memory does not grow with it.
    rule : {"paper", "best"}
        See :func:`two_segment_increase`.

    Returns
    -------
    list of dict
        Per d: ``max_increase`` and ``mean_increase`` (normalised, over the α grid points
        where the rule's word reaches the goal), ``argmax_alpha`` (rad), ``relative_max``
        (max of increase / shortest), ``infeasible_fraction`` (share of α for which the
        rule's word cannot reach the goal: it lies inside the start turning circle), and
        ``sup_increase``, ``sup_alpha``, ``sup_attained`` (:func:`sup_increase`).

    Raises
    ------
    ValueError
        On a d that is not finite and > 0, or an ``n_alpha`` outside [8, MAX_ALPHA_POINTS].
    """
    ds = check_finite("d_values", d_values).ravel()
    for value in ds:
        check_positive("d_values", float(value))
    check_int("n_alpha", n_alpha, 8)
    if n_alpha > MAX_ALPHA_POINTS:
        raise ValueError(f"n_alpha must be <= {MAX_ALPHA_POINTS:,} (the supremum is computed "
                         f"exactly; a finer grid adds nothing), got {n_alpha:,}")
    check_choice("rule", rule, ("paper", "best"))
    rows: list[dict[str, float | bool]] = []
    for d in ds:
        row = _grid_statistics(float(d), n_alpha, rule)
        sup = sup_increase(float(d), rule)
        row.update(sup_increase=sup.value, sup_alpha=sup.alpha, sup_attained=sup.attained)
        rows.append(row)
    return rows


def _grid_statistics(d: float, n_alpha: int, rule: Literal["paper", "best"]
                     ) -> dict[str, float | bool]:
    """Maximum, mean and infeasible share of the increase on an α grid, chunk by chunk."""
    best, best_alpha, rel, total, feasible = -math.inf, math.nan, -math.inf, 0.0, 0
    for lo in range(0, n_alpha, _ALPHA_CHUNK):
        alpha = np.arange(lo, min(lo + _ALPHA_CHUNK, n_alpha), dtype=float) * (TWO_PI / n_alpha)
        dd = np.full(alpha.shape, d)
        shortest = shortest_free_length(alpha, dd)
        inc = _rule_length(alpha, dd, rule) - shortest
        ok = np.isfinite(inc)
        if ok.any():
            k = int(np.argmax(np.where(ok, inc, -np.inf)))
            if inc[k] > best:
                best, best_alpha = float(inc[k]), float(alpha[k])
            rel = max(rel, float(np.max(inc[ok] / shortest[ok])))
            total += float(np.sum(inc[ok]))
            feasible += int(ok.sum())
    return {"d": d, "max_increase": best, "mean_increase": total / max(feasible, 1),
            "argmax_alpha": best_alpha, "relative_max": rel,
            "infeasible_fraction": 1.0 - feasible / n_alpha}
