"""Verification report: closed-form words against numerical optimal control.

For every case of a grid of (α, β, d) in the planning frame (R_min = 1):

* the restricted problems RS+R, RS-R (and, per (α, d), RS+, RS-, S+R, S-R) are
  solved numerically (:func:`analysis.ocp.solve_word`) and compared with
  :mod:`hybrid.planner`'s closed forms (relative error of the path length);
* the unrestricted problem is solved (:func:`analysis.ocp.solve_unrestricted`:
  word enumeration, relaxed grid OCP, CIA MILP, re-solved switching times) and
  every case where the closed-form choice (the cheaper of RS+R / RS-R, or the
  cheapest two-segment word when the heading is free) is beaten is listed, with
  the better sequence;
* every better sequence is re-checked by integrating its modes from the start
  with :func:`hybrid.modes.propagate`; a claim whose end misses the goal pose by
  more than :data:`RECHECK_TOLERANCE` is recorded as a failure (a bug);
* the cheapest sequence under the other objective is found by enumeration, to
  list where the fastest and the shortest sequences differ.

Each case is a pure function of its inputs (:func:`verify_case`,
:func:`verify_free_case`), so the grid can run on several processes.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from analysis.ocp import (
    Objective,
    OcpProblem,
    Solution,
    enumerate_words,
    integrate_word,
    solve_unrestricted,
    solve_word,
)
from hybrid.geometry import TWO_PI, check_finite
from hybrid.modes import PAPER_MODES
from hybrid.planner import (
    FREE_WORDS,
    PRESCRIBED_WORDS,
    free_word_lengths,
    parse_word,
    prescribed_word_lengths,
)

__all__ = [
    "GRIDS",
    "RECHECK_TOLERANCE",
    "CaseResult",
    "Grid",
    "Settings",
    "VerificationReport",
    "recheck",
    "run_verification",
    "verify_case",
    "verify_free_case",
]

_LOG = logging.getLogger(__name__)

#: A claimed better sequence must end this close to the goal pose (normalised, rad).
RECHECK_TOLERANCE = 1e-6

#: A numerical optimum beats the closed form only by more than this (relative).
IMPROVEMENT_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Grid:
    """A grid of planning-frame queries.

    Attributes
    ----------
    name : str
        Grid name.
    n_angles : int
        Points of the α and β grids on [0, 2π) (multiples of 2π / n_angles).
    distances : tuple of float
        Normalised distances d.
    """

    name: str
    n_angles: int
    distances: tuple[float, ...]

    @property
    def angles(self) -> np.ndarray:
        """The α (and β) grid, rad."""
        return np.arange(self.n_angles) * (TWO_PI / self.n_angles)

    def prescribed_cases(self) -> list[tuple[float, float, float]]:
        """Every (α, β, d)."""
        a = self.angles
        return [(float(x), float(y), d) for d in self.distances for x in a for y in a]

    def free_cases(self) -> list[tuple[float, float]]:
        """Every (α, d) of the free-heading problem."""
        return [(float(x), d) for d in self.distances for x in self.angles]


GRIDS: dict[str, Grid] = {
    "small": Grid("small", 4, (1.0, 5.0)),
    "default": Grid("default", 12, (1.0, 2.0, 5.0, 10.0, 20.0)),
    "fine": Grid("fine", 24, (0.5, 1.0, 2.0, 5.0, 10.0, 20.0)),
}


@dataclass(frozen=True)
class Settings:
    """Numerical settings of a verification run.

    Attributes
    ----------
    objective : {"length", "time"}
        Objective of the unrestricted problem.
    intervals : int
        Grid intervals of the relaxed problem.
    max_segments : int
        Longest word of the enumeration.
    word_starts, relaxed_starts : int
        Starting guesses of each restricted word and of the relaxed problem.
    restricted_starts : int
        Starting guesses of the closed-form words' restricted problems.
    other_max_segments : int
        Longest word of the enumeration under the other objective.
    seed : int
        Seed of all random starting guesses.
    """

    objective: Objective = "length"
    intervals: int = 20
    max_segments: int = 4
    word_starts: int = 4
    relaxed_starts: int = 1
    restricted_starts: int = 3
    other_max_segments: int = 3
    seed: int = 0

    def __post_init__(self) -> None:
        if self.objective not in ("length", "time"):
            raise ValueError(f"objective must be 'length' or 'time', got {self.objective!r}")

    @property
    def other(self) -> Objective:
        """The other objective."""
        return "time" if self.objective == "length" else "length"


@dataclass(frozen=True)
class CaseResult:
    """Verification of one query.

    Attributes
    ----------
    alpha, beta, d : float
        The query (β is None when the goal heading is free).
    closed_word : str
        The closed-form choice: cheapest of RS+R / RS-R, or of the two-segment
        words, under the objective.
    closed_length, closed_cost : float
        Its normalised length and its objective value.
    restricted_rel_err : dict of str to float
        Relative length error numeric vs closed form per closed-form word (0 when
        both agree that the word cannot reach the goal, inf when they disagree).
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
    restricted_rel_err: dict[str, float]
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
        """closed_cost - best_cost (> 0: the closed form is not optimal)."""
        return self.closed_cost - self.best_cost

    @property
    def not_optimal(self) -> bool:
        """Whether a better sequence than the closed-form word was found."""
        return self.improvement > IMPROVEMENT_TOLERANCE * max(1.0, self.closed_cost)

    def to_dict(self) -> dict[str, Any]:
        """All fields, plus ``improvement`` and ``not_optimal``."""
        out = asdict(self)
        out["best_lengths"] = list(self.best_lengths)
        out["improvement"] = self.improvement
        out["not_optimal"] = self.not_optimal
        out["fastest_differs"] = self.fastest_differs
        return out


def recheck(problem: OcpProblem, solution: Solution) -> float:
    """End-pose error of a sequence integrated from the start with exact arcs."""
    return problem.end_error(integrate_word(problem, solution.word, solution.durations))


def _closed_choice(batches: dict[str, Any], problem: OcpProblem) -> tuple[str, float, float]:
    """The closed-form word that is cheapest under the objective: (word, length, cost)."""
    best = ("", math.inf, math.inf)
    for word, batch in batches.items():
        length = float(batch.length)
        if not math.isfinite(length):
            continue
        segs = np.ravel(batch.segments)
        cost = math.fsum(
            n * problem.cost_rate(x) / problem.modes[x].speed
            for x, n in zip(parse_word(word), segs, strict=True))
        if cost < best[2]:
            best = (word, length, cost)
    return best


def _restricted_errors(problem: OcpProblem, batches: dict[str, Any],
                       settings: Settings) -> dict[str, float]:
    out: dict[str, float] = {}
    for k, (word, batch) in enumerate(batches.items()):
        closed = float(batch.length)
        sol = solve_word(problem, parse_word(word), starts=settings.restricted_starts,
                         seed=settings.seed + 100 + k)
        numeric = math.inf if sol is None else math.fsum(sol.lengths)
        if not math.isfinite(closed) or not math.isfinite(numeric):
            out[word] = 0.0 if closed == numeric else math.inf
        else:
            out[word] = abs(numeric - closed) / max(closed, 1e-12)
    return out


def _case(problem: OcpProblem, batches: dict[str, Any], settings: Settings) -> CaseResult:
    closed_word, closed_length, closed_cost = _closed_choice(batches, problem)
    errors = _restricted_errors(problem, batches, settings)
    result = solve_unrestricted(
        problem, intervals=settings.intervals, max_segments=settings.max_segments,
        relaxed_starts=settings.relaxed_starts, word_starts=settings.word_starts,
        seed=settings.seed)
    best = result.best
    other_problem = OcpProblem(problem.alpha, problem.d, problem.beta, settings.other,
                               problem.modes)
    other, _ = enumerate_words(other_problem, max_segments=settings.other_max_segments,
                               starts=settings.word_starts, seed=settings.seed)
    if best is not None and len(best.word) >= (2 if problem.free_heading else 3):
        # the optimum of this objective is a candidate for the other one as well
        same = solve_word(other_problem, best.word, starts=0, guesses=[best.durations])
        if same is not None and (other is None or same.cost < other.cost):
            other = same
    return CaseResult(
        alpha=problem.alpha,
        beta=problem.beta,
        d=problem.d,
        closed_word=closed_word,
        closed_length=closed_length,
        closed_cost=closed_cost,
        restricted_rel_err=errors,
        best_sequence="" if best is None else best.name,
        best_length=math.inf if best is None else math.fsum(best.lengths),
        best_cost=result.upper_bound,
        best_lengths=() if best is None else best.lengths,
        relaxed_value=result.relaxed_value,
        certified_lower_bound=result.certified_lower_bound,
        bound_gap=result.gap,
        cia_sequence="" if result.cia is None else result.cia.compact().name,
        cia_cost=math.inf if result.cia is None else result.cia.cost,
        recheck_error=math.inf if best is None else recheck(problem, best),
        other_sequence="" if other is None else other.compact().name,
        other_cost=math.inf if other is None else _cost_of(other, settings.objective),
    )


def _cost_of(solution: Solution, objective: Objective) -> float:
    """A sequence's cost under an objective: normalised length or time in s."""
    return math.fsum(solution.lengths if objective == "length" else solution.durations)


def verify_case(alpha: float, beta: float, d: float, settings: Settings = Settings()) -> CaseResult:
    """Verify one prescribed-heading query (a pure function of its arguments).

    Parameters
    ----------
    alpha, beta : float
        Start and goal headings in the planning frame, rad.
    d : float
        Normalised distance, ≥ 0.
    settings : Settings, optional
        Objective and numerical settings.
    """
    problem = OcpProblem(alpha, d, beta, settings.objective, PAPER_MODES)
    batches = prescribed_word_lengths(alpha, beta, d)
    return _case(problem, {w: batches[w] for w in PRESCRIBED_WORDS}, settings)


def verify_free_case(alpha: float, d: float, settings: Settings = Settings()) -> CaseResult:
    """Verify one free-heading query against the two-segment words (pure function)."""
    problem = OcpProblem(alpha, d, None, settings.objective, PAPER_MODES)
    batches = free_word_lengths(alpha, d)
    return _case(problem, {w: batches[w] for w in FREE_WORDS}, settings)


def _run_one(job: tuple[str, tuple[float, ...], Settings]) -> CaseResult:
    kind, args, settings = job
    if kind == "free":
        return verify_free_case(args[0], args[1], settings)
    return verify_case(args[0], args[1], args[2], settings)


# --------------------------------------------------------------------------- report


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
    notes: tuple[str, ...] = field(default_factory=tuple)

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
        """Cases whose closed-form choice is beaten (and whose claim re-checks)."""
        cases = self.free if free else self.prescribed
        return [c for c in cases if c.not_optimal and c.recheck_error <= RECHECK_TOLERANCE]

    def pmp_disagreements(self) -> list[dict[str, Any]]:
        """Length runs: cases whose numerical optimum differs from :mod:`analysis.pmp`'s family.

        The maximum-principle argument says the shortest length is
        min(RS+R, RS-R, SRS); any case listed here contradicts it (or the numerics).
        """
        if self.settings.objective != "length" or not self.prescribed:
            return []
        from analysis.pmp import family_shortest_length

        cases = self.prescribed
        family, words = family_shortest_length(
            np.array([c.alpha for c in cases]), np.array([c.beta for c in cases]),
            np.array([c.d for c in cases]))
        return [{"alpha": c.alpha, "beta": c.beta, "d": c.d, "numeric": c.best_length,
                 "numeric_sequence": c.best_sequence, "family": float(f), "family_word": str(w)}
                for c, f, w in zip(cases, family, words, strict=True)
                if abs(c.best_cost - f) > IMPROVEMENT_TOLERANCE * max(1.0, float(f))]

    def fastest_differs(self) -> list[CaseResult]:
        """Prescribed cases where the cheapest sequences of the two objectives differ."""
        return [c for c in self.prescribed if c.fastest_differs]

    def summary(self) -> dict[str, Any]:
        """The command-line JSON: the keys of the command's documentation, exactly."""
        return {
            "cases": self.cases,
            "restricted_max_rel_err": self.restricted_max_rel_err,
            "unrestricted_not_optimal": [_claim(c) for c in self.not_optimal()],
            "free_heading_not_optimal": [_claim(c) for c in self.not_optimal(free=True)],
            "seconds": self.seconds,
        }

    def to_dict(self) -> dict[str, Any]:
        """Everything: summary, settings, statistics and every case."""
        words: dict[str, int] = {}
        for c in self.not_optimal():
            words[c.best_sequence] = words.get(c.best_sequence, 0) + 1
        free_words: dict[str, int] = {}
        for c in self.not_optimal(free=True):
            free_words[c.best_sequence] = free_words.get(c.best_sequence, 0) + 1
        gaps = [c.bound_gap for c in self.prescribed if math.isfinite(c.bound_gap)]
        return {
            "restricted_disagreements": [
                {"alpha": c.alpha, "beta": c.beta, "d": c.d, "word": w, "rel_err": e}
                for c in self.prescribed + self.free for w, e in c.restricted_rel_err.items()
                if not e <= IMPROVEMENT_TOLERANCE],
            "pmp_family_disagreements": self.pmp_disagreements(),
            **self.summary(),
            "grid": self.grid,
            "settings": asdict(self.settings),
            "processes": self.processes,
            "free_cases": len(self.free),
            "recheck_failures": [c.to_dict() for c in self.recheck_failures],
            "better_words": words,
            "free_better_words": free_words,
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

    def to_markdown(self) -> str:
        """A markdown summary and the table of cases where the closed form is beaten."""
        obj = self.settings.objective
        lines = [
            f"# Verification ({self.grid} grid, objective {obj})",
            "",
            f"- prescribed-heading cases: {self.cases}; free-heading cases: {len(self.free)}",
            f"- restricted max relative error: {self.restricted_max_rel_err:.3g}",
            f"- closed form beaten (prescribed): {len(self.not_optimal())}; "
            f"(free heading): {len(self.not_optimal(free=True))}",
            f"- re-check failures: {len(self.recheck_failures)}",
            f"- fastest differs from shortest: {len(self.fastest_differs())} cases",
            f"- wall time: {self.seconds:.1f} s on {self.processes} process(es)",
            "",
        ]
        for title, cases in (("Prescribed heading", self.not_optimal()),
                             ("Free heading", self.not_optimal(free=True))):
            lines += [f"## {title}: closed form beaten", "",
                      "| α (deg) | β (deg) | d | closed word | closed length | best sequence "
                      f"| best length | {obj} gain | relaxed |",
                      "|---|---|---|---|---|---|---|---|---|"]
            for c in cases:
                beta = "free" if c.beta is None else f"{math.degrees(c.beta):.0f}"
                lines.append(
                    f"| {math.degrees(c.alpha):.0f} | {beta} | {c.d:g} | {c.closed_word} | "
                    f"{c.closed_length:.4f} | {c.best_sequence} | {c.best_length:.4f} | "
                    f"{c.improvement:.4f} | {c.relaxed_value:.4f} |")
            lines.append("")
        return "\n".join(lines)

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


def run_verification(
    grid: Grid | str = "default",
    settings: Settings = Settings(),
    *,
    processes: int = 2,
    progress: Callable[[int, int], None] | None = None,
) -> VerificationReport:
    """Verify every case of a grid.

    Parameters
    ----------
    grid : Grid or str
        A :class:`Grid` or a name of :data:`GRIDS`.
    settings : Settings, optional
        Objective and numerical settings.
    processes : int, optional
        Worker processes (1 runs in this process).
    progress : callable, optional
        Called as ``progress(done, total)`` after each case.

    Returns
    -------
    VerificationReport
    """
    if isinstance(grid, str):
        if grid not in GRIDS:
            raise ValueError(f"grid must be one of {', '.join(GRIDS)}, got {grid!r}")
        grid = GRIDS[grid]
    if processes < 1:
        raise ValueError(f"processes must be >= 1, got {processes!r}")
    check_finite("distances", grid.distances)
    jobs: list[tuple[str, tuple[float, ...], Settings]] = [
        ("free", c, settings) for c in grid.free_cases()]
    jobs += [("prescribed", c, settings) for c in grid.prescribed_cases()]
    start = time.perf_counter()
    results = list(_map(jobs, processes, progress))
    seconds = time.perf_counter() - start
    free = tuple(r for r in results if r.beta is None)
    prescribed = tuple(r for r in results if r.beta is not None)
    report = VerificationReport(grid.name, settings, prescribed, free, seconds, processes)
    _LOG.info("verified %d cases in %.1f s", len(results), seconds)
    return report


def _map(jobs: list[tuple[str, tuple[float, ...], Settings]], processes: int,
         progress: Callable[[int, int], None] | None) -> Iterable[CaseResult]:
    total = len(jobs)
    results: list[CaseResult | None] = [None] * total
    if processes == 1:
        for k, job in enumerate(jobs):
            results[k] = _run_one(job)
            if progress:
                progress(k + 1, total)
    else:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(processes) as pool:
            for done, (k, res) in enumerate(pool.imap_unordered(_indexed, enumerate(jobs)), 1):
                results[k] = res
                if progress:
                    progress(done, total)
    return [r for r in results if r is not None]


def _indexed(item: tuple[int, tuple[str, tuple[float, ...], Settings]]) -> tuple[int, CaseResult]:
    return item[0], _run_one(item[1])


def format_claims(report: VerificationReport) -> list[str]:
    """One line per better sequence, for terminal output."""
    return [f"alpha={c.alpha:.4f} beta={'free' if c.beta is None else f'{c.beta:.4f}'} "
            f"d={c.d:g}: {c.closed_word} {c.closed_length:.4f} -> {c.best_sequence} "
            f"{c.best_length:.4f}" for c in report.not_optimal() + report.not_optimal(free=True)]
