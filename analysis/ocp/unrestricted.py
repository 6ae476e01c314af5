"""The unrestricted (free mode sequence) problem: decomposition, enumeration and bounds.

:func:`solve_unrestricted` runs the switched-system decomposition — relaxed
problem, CIA rounding, switching times re-solved for the rounded word — beside
the exhaustive word enumeration, and reports the best sequence with its bounds
(:class:`UnrestrictedResult`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from analysis.ocp.enumeration import enumerate_words
from analysis.ocp.problem import OcpProblem, Solution, elementary_lower_bound
from analysis.ocp.relaxed import (
    RelaxedSolution,
    _runs,
    combinatorial_integral_approximation,
    solve_relaxed,
)
from analysis.ocp.restricted import solve_word

__all__ = ["UnrestrictedResult", "solve_unrestricted"]


@dataclass(frozen=True)
class UnrestrictedResult:
    """The unrestricted (free mode sequence) problem: bounds and the best sequence.

    Attributes
    ----------
    best : Solution or None
        The best feasible mode sequence found (enumeration or CIA re-solve).
    upper_bound : float
        Its cost: an upper bound on the optimum (it is a checked feasible path).
    relaxed : RelaxedSolution or None
        The relaxed grid optimum (step 1).
    relaxed_value : float
        Its value (see the module notes: not certified; ≥ the true relaxed optimum
        up to local optimality).
    gap : float
        ``upper_bound - relaxed_value``.
    certified_lower_bound : float
        :func:`elementary_lower_bound`.
    cia : Solution or None
        The CIA word after re-solving its switching times (step 3).
    enumerated : Solution or None
        The best word of the exhaustive enumeration.
    words_tried : int
        Number of words enumerated.
    """

    best: Solution | None
    upper_bound: float
    relaxed: RelaxedSolution | None
    relaxed_value: float
    gap: float
    certified_lower_bound: float
    cia: Solution | None
    enumerated: Solution | None
    words_tried: int
    word_costs: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (weights of the relaxed solution left out)."""
        return {
            "best": None if self.best is None else self.best.to_dict(),
            "upper_bound": self.upper_bound,
            "relaxed_value": self.relaxed_value,
            "gap": self.gap,
            "certified_lower_bound": self.certified_lower_bound,
            "cia": None if self.cia is None else self.cia.to_dict(),
            "enumerated": None if self.enumerated is None else self.enumerated.to_dict(),
            "words_tried": self.words_tried,
            "word_costs": dict(self.word_costs),
        }


def solve_unrestricted(
    problem: OcpProblem,
    *,
    intervals: int = 20,
    max_segments: int = 4,
    relaxed_starts: int = 1,
    word_starts: int = 4,
    min_dwell: int = 2,
    max_switches: int = 4,
    seed: int = 0,
) -> UnrestrictedResult:
    """The free-mode-sequence problem: relaxed OCP, CIA, re-solve, and enumeration.

    Parameters
    ----------
    problem : OcpProblem
        Start, goal and objective.
    intervals : int, optional
        Grid intervals of the relaxed problem.
    max_segments : int, optional
        Longest word of the enumeration.
    relaxed_starts, word_starts : int, optional
        Cold starts of the relaxed problem and of each enumerated word.
    min_dwell, max_switches : int, optional
        Constraints of the CIA MILP (dwell in grid intervals).
    seed : int, optional
        Seed of every random starting guess.
    """
    enumerated, costs = enumerate_words(problem, max_segments=max_segments, starts=word_starts,
                                        seed=seed)
    warm = [enumerated] if enumerated is not None else []
    relaxed = solve_relaxed(problem, intervals=intervals, starts=relaxed_starts, seed=seed,
                            warm=warm)
    cia = None
    if relaxed is not None:
        choice = combinatorial_integral_approximation(
            relaxed.weights, relaxed.interval, min_dwell=min_dwell, max_switches=max_switches)
        word, durations = _runs(choice, relaxed.interval, problem)
        if len(word) >= (2 if problem.free_heading else 3):
            cia = solve_word(problem, word, starts=1, seed=seed, guesses=[durations])
    candidates = [s for s in (enumerated, cia) if s is not None]
    best = min(candidates, key=lambda s: s.cost) if candidates else None
    upper = math.inf if best is None else best.cost
    rv = math.nan if relaxed is None else relaxed.value
    return UnrestrictedResult(
        best=None if best is None else best.compact(),
        upper_bound=upper,
        relaxed=relaxed,
        relaxed_value=rv,
        gap=upper - rv,
        certified_lower_bound=elementary_lower_bound(problem),
        cia=cia,
        enumerated=enumerated,
        words_tried=len(costs),
        word_costs=costs,
    )
