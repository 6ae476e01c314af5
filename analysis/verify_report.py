"""Results of a verification run: per-case records and the report built from them.

:class:`CaseResult` is what :func:`analysis.verify.verify_case` returns for one
query; :class:`VerificationReport` gathers the cases of a grid and writes the
command's JSON summary, the full record and the markdown table.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from analysis.verify import Settings

__all__ = [
    "IMPROVEMENT_TOLERANCE",
    "RECHECK_TOLERANCE",
    "CaseResult",
    "VerificationReport",
    "format_claims",
]

#: A claimed better sequence must end this close to the goal pose (normalised, rad).
RECHECK_TOLERANCE = 1e-6

#: A numerical optimum beats the closed form only by more than this (relative).
IMPROVEMENT_TOLERANCE = 1e-6


@dataclass(frozen=True)
class CaseResult:
    """Verification of one query.

    Attributes
    ----------
    alpha, beta, d : float
        The query (β is None when the goal heading is free).
    closed_word : str
        The paper's closed-form choice: cheapest of RS+R / RS-R, or of the two-segment
        words, under the objective.
    closed_length, closed_cost : float
        Its normalised length and its objective value.
    planner_word : str
        The planner's choice: the cheapest word of the complete family
        (:data:`hybrid.words.PRESCRIBED_WORDS` or :data:`~hybrid.words.FREE_WORDS`).
    planner_length, planner_cost : float
        Its normalised length and its objective value.
    restricted_rel_err : dict of str to float
        Relative length error numeric vs closed form per word solved (every word the
        closed forms call feasible, and the paper's words): 0 when both agree that
        the word cannot reach the goal, inf when they disagree; for the time-only
        words the relative cost excess of the numerical solution over the candidate
        (:func:`analysis.verify._restricted_check`).
    solve_failures : tuple of str
        Words the closed forms call feasible but whose restricted solve found no path.
    best_sequence : str
        The best sequence found by the unrestricted solvers.
    best_length, best_cost : float
        Its normalised length and objective value.
    best_lengths : tuple of float
        Segment lengths of the best sequence.
    relaxed_value, certified_lower_bound : float
        Relaxed grid value and elementary lower bound (objective units).
    bound_gap : float
        best_cost - relaxed_value.
    cia_sequence : str
        Word obtained by CIA and re-solved ("" if none).
    cia_cost : float
        Its cost (inf if none).
    recheck_error : float
        End-pose error of the best sequence integrated from the start.
    other_sequence : str
        Cheapest sequence under the other objective (enumeration).
    other_cost : float
        That sequence's cost under the *main* objective (inf if none): above
        ``best_cost``, the fastest and the shortest paths differ.
    """

    alpha: float
    beta: float | None
    d: float
    closed_word: str
    closed_length: float
    closed_cost: float
    planner_word: str
    planner_length: float
    planner_cost: float
    restricted_rel_err: dict[str, float]
    solve_failures: tuple[str, ...]
    best_sequence: str
    best_length: float
    best_cost: float
    best_lengths: tuple[float, ...]
    relaxed_value: float
    certified_lower_bound: float
    bound_gap: float
    cia_sequence: str
    cia_cost: float
    recheck_error: float
    other_sequence: str
    other_cost: float

    @property
    def fastest_differs(self) -> bool:
        """Whether the optimum of the other objective is not optimal for this one."""
        return self.other_cost > self.best_cost + IMPROVEMENT_TOLERANCE * max(1.0, self.best_cost)

    @property
    def improvement(self) -> float:
        """closed_cost - best_cost (> 0: the paper's closed form is not optimal)."""
        return self.closed_cost - self.best_cost

    @property
    def not_optimal(self) -> bool:
        """Whether a better sequence than the paper's closed-form word was found."""
        return self.improvement > IMPROVEMENT_TOLERANCE * max(1.0, self.closed_cost)

    @property
    def planner_not_optimal(self) -> bool:
        """Whether a better sequence than the planner's word was found."""
        gap = self.planner_cost - self.best_cost
        return gap > IMPROVEMENT_TOLERANCE * max(1.0, self.planner_cost)

    def to_dict(self) -> dict[str, Any]:
        """All fields, plus ``improvement``, ``not_optimal`` and ``planner_not_optimal``."""
        out = asdict(self)
        out["best_lengths"] = list(self.best_lengths)
        out["solve_failures"] = list(self.solve_failures)
        out["improvement"] = self.improvement
        out["not_optimal"] = self.not_optimal
        out["planner_not_optimal"] = self.planner_not_optimal
        out["fastest_differs"] = self.fastest_differs
        return out


def _claim(case: CaseResult) -> dict[str, Any]:
    return {
        "alpha": case.alpha,
        "beta": case.beta,
        "d": case.d,
        "closed_word": case.closed_word,
        "closed_length": case.closed_length,
        "best_sequence": case.best_sequence,
        "best_length": case.best_length,
    }


def _planner_claim(case: CaseResult) -> dict[str, Any]:
    return {
        "alpha": case.alpha,
        "beta": case.beta,
        "d": case.d,
        "planner_word": case.planner_word,
        "planner_length": case.planner_length,
        "best_word": case.best_sequence,
        "best_length": case.best_length,
    }


@dataclass(frozen=True)
class VerificationReport:
    """Results of a verification run.

    Attributes
    ----------
    grid : str
        Grid name.
    settings : Settings
        Numerical settings.
    prescribed, free : tuple of CaseResult
        Per-case results (prescribed and free goal heading).
    seconds : float
        Wall-clock time of the run, s.
    processes : int
        Number of worker processes.
    """

    grid: str
    settings: Settings
    prescribed: tuple[CaseResult, ...]
    free: tuple[CaseResult, ...]
    seconds: float
    processes: int = 1

    @property
    def cases(self) -> int:
        """Number of prescribed-heading cases."""
        return len(self.prescribed)

    @property
    def restricted_max_rel_err(self) -> float:
        """Largest restricted relative error over every case and word."""
        errs = [e for c in self.prescribed + self.free for e in c.restricted_rel_err.values()]
        return max(errs, default=0.0)

    @property
    def recheck_failures(self) -> list[CaseResult]:
        """Better-sequence claims whose integrated end misses the goal (bugs)."""
        return [c for c in self.prescribed + self.free
                if c.not_optimal and not c.recheck_error <= RECHECK_TOLERANCE]

    def not_optimal(self, free: bool = False) -> list[CaseResult]:
        """Cases whose paper closed-form choice is beaten (and whose claim re-checks)."""
        cases = self.free if free else self.prescribed
        return [c for c in cases if c.not_optimal and c.recheck_error <= RECHECK_TOLERANCE]

    def planner_not_optimal(self) -> list[CaseResult]:
        """Cases (both heading kinds) where a sequence cheaper than the planner's re-checks."""
        return [c for c in self.prescribed + self.free
                if c.planner_not_optimal and c.recheck_error <= RECHECK_TOLERANCE]

    def planner_optimal(self) -> dict[str, int]:
        """How many prescribed and free-heading cases the planner's word is optimal in."""
        beaten = {id(c) for c in self.planner_not_optimal()}
        return {"prescribed": sum(id(c) not in beaten for c in self.prescribed),
                "free": sum(id(c) not in beaten for c in self.free)}

    def solve_failures(self) -> list[dict[str, Any]]:
        """Feasible words whose restricted solve found no path."""
        return [{"alpha": c.alpha, "beta": c.beta, "d": c.d, "word": w}
                for c in self.prescribed + self.free for w in c.solve_failures]

    def solver_missed(self) -> list[dict[str, Any]]:
        """Cases where the planner's path is cheaper than every numerical solution: the
        unrestricted solvers missed the optimum (a weakness of the numerics, listed so
        that a "planner optimal" count is read with it)."""
        return [{"alpha": c.alpha, "beta": c.beta, "d": c.d, "planner_word": c.planner_word,
                 "planner_cost": c.planner_cost, "numeric_sequence": c.best_sequence,
                 "numeric_cost": c.best_cost}
                for c in self.prescribed + self.free
                if c.best_cost - c.planner_cost > IMPROVEMENT_TOLERANCE * max(1.0, c.planner_cost)]

    def fastest_differs(self) -> list[CaseResult]:
        """Prescribed cases where the cheapest sequences of the two objectives differ."""
        return [c for c in self.prescribed if c.fastest_differs]

    def summary(self) -> dict[str, Any]:
        """The command-line JSON: the keys of the command's documentation, exactly."""
        return {
            "planner_optimal": self.planner_optimal(),
            "planner_not_optimal": [_planner_claim(c) for c in self.planner_not_optimal()],
            "solve_failures": self.solve_failures(),
            "cases": self.cases,
            "free_cases": len(self.free),
            "restricted_max_rel_err": self.restricted_max_rel_err,
            "unrestricted_not_optimal": [_claim(c) for c in self.not_optimal()],
            "free_heading_not_optimal": [_claim(c) for c in self.not_optimal(free=True)],
            "seconds": self.seconds,
        }

    def to_dict(self) -> dict[str, Any]:
        """Everything: summary, settings, statistics and every case."""
        words = Counter(c.best_sequence for c in self.not_optimal())
        free_words = Counter(c.best_sequence for c in self.not_optimal(free=True))
        gaps = [c.bound_gap for c in self.prescribed if math.isfinite(c.bound_gap)]
        return {
            "restricted_disagreements": [
                {"alpha": c.alpha, "beta": c.beta, "d": c.d, "word": w, "rel_err": e}
                for c in self.prescribed + self.free for w, e in c.restricted_rel_err.items()
                if not e <= IMPROVEMENT_TOLERANCE],
            "solver_missed": self.solver_missed(),
            **self.summary(),
            "grid": self.grid,
            "settings": asdict(self.settings),
            "processes": self.processes,
            "recheck_failures": [c.to_dict() for c in self.recheck_failures],
            "better_words": dict(words),
            "free_better_words": dict(free_words),
            "fastest_differs_from_shortest": [
                {"alpha": c.alpha, "beta": c.beta, "d": c.d,
                 f"{self.settings.objective}_best": c.best_sequence,
                 f"{self.settings.other}_best": c.other_sequence}
                for c in self.fastest_differs()],
            "bound_gap_min": min(gaps, default=math.nan),
            "bound_gap_max": max(gaps, default=math.nan),
            "prescribed_cases": [c.to_dict() for c in self.prescribed],
            "free_heading_cases": [c.to_dict() for c in self.free],
        }

    def facts(self) -> list[str]:
        """The summary's lines after :meth:`headline`, as markdown bullets."""
        return [
            f"- restricted max relative error: {self.restricted_max_rel_err:.3g}; "
            f"solve failures: {len(self.solve_failures())}",
            f"- the paper's closed form beaten (prescribed): {len(self.not_optimal())}; "
            f"(free heading): {len(self.not_optimal(free=True))}",
            f"- planner cheaper than every numerical solution: {len(self.solver_missed())}",
            f"- re-check failures: {len(self.recheck_failures)}",
            f"- fastest differs from shortest: {len(self.fastest_differs())} cases",
            f"- wall time: {self.seconds:.1f} s on {self.processes} process(es)",
        ]

    def to_markdown(self) -> str:
        """A markdown summary and the tables of cases where the planner or the paper's
        closed form is beaten."""
        obj = self.settings.objective
        lines = [f"# Verification ({self.grid} grid, objective {obj})", "",
                 f"- {self.headline()}", *self.facts(), ""]
        tables = (("Planner beaten", self.planner_not_optimal(), True),
                  ("Prescribed heading: the paper's closed form beaten", self.not_optimal(),
                   False),
                  ("Free heading: the paper's closed form beaten",
                   self.not_optimal(free=True), False))
        for title, cases, planner in tables:
            lines += [f"## {title}", "",
                      "| α (deg) | β (deg) | d | word | length | best sequence "
                      f"| best length | {obj} gain | relaxed |",
                      "|---|---|---|---|---|---|---|---|---|"]
            for c in cases:
                beta = "free" if c.beta is None else f"{math.degrees(c.beta):.0f}"
                word, length, cost = ((c.planner_word, c.planner_length, c.planner_cost)
                                      if planner else
                                      (c.closed_word, c.closed_length, c.closed_cost))
                lines.append(
                    f"| {math.degrees(c.alpha):.0f} | {beta} | {c.d:g} | {word} | "
                    f"{length:.4f} | {c.best_sequence} | {c.best_length:.4f} | "
                    f"{cost - c.best_cost:.4f} | {c.relaxed_value:.4f} |")
            lines.append("")
        return "\n".join(lines)

    def headline(self) -> str:
        """``planner optimal in N of N cases (...)``: the first line of every output."""
        ok = self.planner_optimal()
        return (f"planner optimal in {ok['prescribed'] + ok['free']} of "
                f"{self.cases + len(self.free)} cases ({ok['prescribed']} of {self.cases} "
                f"prescribed, {ok['free']} of {len(self.free)} free heading)")

    def gap_map(self, d: float) -> np.ndarray:
        """Improvement closed - best over (α, β) for one d: array (n_alpha, n_beta)."""
        cases = [c for c in self.prescribed if c.d == d]
        alphas = sorted({c.alpha for c in cases})
        betas = sorted({c.beta for c in cases if c.beta is not None})
        out = np.full((len(alphas), len(betas)), np.nan)
        for c in cases:
            if c.beta is not None:
                out[alphas.index(c.alpha), betas.index(c.beta)] = max(c.improvement, 0.0)
        return out


def format_claims(report: VerificationReport) -> list[str]:
    """One line per case where the planner is beaten or a restricted solve failed, for
    terminal output (the paper's beaten cases are in the report and the JSON)."""
    def beta(value: float | None) -> str:
        return "free" if value is None else f"{value:.4f}"

    return ([f"planner beaten: alpha={c.alpha:.4f} beta={beta(c.beta)} d={c.d:g}: "
             f"{c.planner_word} {c.planner_length:.4f} -> {c.best_sequence} "
             f"{c.best_length:.4f}" for c in report.planner_not_optimal()]
            + [f"solve failure: alpha={f['alpha']:.4f} beta={beta(f['beta'])} d={f['d']:g}: "
               f"{f['word']}" for f in report.solve_failures()])
