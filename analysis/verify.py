"""Verification report: the planner's closed forms against numerical optimal control.

For every case of a grid of (α, β, d) in the planning frame (R_min = 1):

* every word the closed forms call feasible, and the paper's words, is solved
  numerically as a restricted problem (:func:`analysis.ocp.solve_word`, from the
  closed form's own durations and from the solver's independent guesses) and compared
  with :mod:`hybrid.words` (relative error of the path length); a feasible word the
  solver cannot solve is a *solve failure*;
* the unrestricted problem is solved (:func:`analysis.ocp.solve_unrestricted`: word
  enumeration, relaxed grid OCP, CIA MILP, re-solved switching times), and the case
  counts as **planner optimal** when no sequence it finds is cheaper than the
  planner's choice (the cheapest word of the complete family, under the objective);
* the paper's choice (the cheaper of RS+R / RS-R, or the cheapest two-segment word
  when the heading is free) is checked the same way, and every case where it is beaten
  is listed with the better sequence;
* every better sequence is re-checked by integrating its modes from the start with
  :func:`hybrid.modes.propagate`; a claim whose end misses the goal pose by more than
  :data:`RECHECK_TOLERANCE` is recorded as a failure (a bug);
* the cheapest sequence under the other objective is found by enumeration, to list
  where the fastest and the shortest sequences differ.

Each case is a pure function of its inputs (:func:`verify_case`,
:func:`verify_free_case`), so the grid can run on several processes or a dask cluster
(:func:`analysis.parallel.mapper`).  The records and the report they make up are in
:mod:`analysis.verify_report`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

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
from analysis.parallel import Workers, check_workers, mapper
from analysis.verify_report import (
    RECHECK_TOLERANCE,
    CaseResult,
    VerificationReport,
    format_claims,
)
from hybrid.checks import check_choice, check_int
from hybrid.geometry import TWO_PI, check_finite
from hybrid.modes import PAPER_MODES
from hybrid.words import (
    PAPER_FREE_WORDS,
    PAPER_PRESCRIBED_WORDS,
    TIME_ONLY_WORDS,
    WordBatch,
    parse_word,
    word_lengths,
)

__all__ = [
    "GRIDS",
    "RECHECK_TOLERANCE",
    "CaseResult",
    "Grid",
    "RandomGrid",
    "Settings",
    "VerificationReport",
    "format_claims",
    "recheck",
    "run_verification",
    "verify_case",
    "verify_free_case",
]

_LOG = logging.getLogger(__name__)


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


@dataclass(frozen=True)
class RandomGrid:
    """Random planning-frame queries: α, β uniform on [0, 2π), d log-uniform.

    Attributes
    ----------
    cases : int
        Number of prescribed-heading queries; every twelfth one's (α, d) is also a
        free-heading query (the proportion of the default grid).
    seed : int
        Seed of the draws: the same seed gives the same cases on every machine.
    d_range : (float, float)
        Range of the normalised distance, > 0.
    """

    cases: int
    seed: int = 0
    d_range: tuple[float, float] = (0.05, 50.0)

    def __post_init__(self) -> None:
        check_int("cases", self.cases, 1)
        check_int("seed", self.seed, 0)

    @property
    def name(self) -> str:
        """Grid name, with its size and seed."""
        return f"random-{self.cases}-seed{self.seed}"

    def _draws(self) -> np.ndarray:
        rng = np.random.default_rng(self.seed)
        lo, hi = np.log(self.d_range)
        return np.column_stack([rng.uniform(0.0, TWO_PI, self.cases),
                                rng.uniform(0.0, TWO_PI, self.cases),
                                np.exp(rng.uniform(lo, hi, self.cases))])

    def prescribed_cases(self) -> list[tuple[float, float, float]]:
        """Every (α, β, d)."""
        return [(float(a), float(b), float(d)) for a, b, d in self._draws()]

    def free_cases(self) -> list[tuple[float, float]]:
        """(α, d) of every twelfth draw."""
        return [(float(a), float(d)) for a, _, d in self._draws()[::12]]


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
        check_choice("objective", self.objective, ("length", "time"))

    @property
    def other(self) -> Objective:
        """The other objective."""
        return "time" if self.objective == "length" else "length"



def recheck(problem: OcpProblem, solution: Solution) -> float:
    """End-pose error of a sequence integrated from the start with exact arcs."""
    return problem.end_error(integrate_word(problem, solution.word, solution.durations))


def _segment_durations(problem: OcpProblem, word: str, batch: WordBatch) -> list[float]:
    """Durations in s of a closed-form word's segments."""
    return [n / problem.modes[x].speed
            for x, n in zip(parse_word(word), np.ravel(batch.segments), strict=True)]


def _cost(problem: OcpProblem, word: str, durations: list[float]) -> float:
    """Objective value of a word driven for ``durations`` (s)."""
    return math.fsum(t * problem.cost_rate(x) for x, t in
                     zip(parse_word(word), durations, strict=True))


def _closed_choice(batches: dict[str, WordBatch], problem: OcpProblem) -> tuple[str, float, float]:
    """The closed-form word that is cheapest under the objective: (word, length, cost)."""
    best = ("", math.inf, math.inf)
    for word, batch in batches.items():
        length = float(batch.length)
        if not math.isfinite(length):
            continue
        cost = _cost(problem, word, _segment_durations(problem, word, batch))
        if cost < best[2]:
            best = (word, length, cost)
    return best


def _restricted_check(problem: OcpProblem, batches: dict[str, WordBatch],
                      settings: Settings) -> tuple[dict[str, float], tuple[str, ...]]:
    """Restricted solve of every feasible word and of the paper's words.

    Each solve starts from the closed form's own durations as well as from the solver's
    independent guesses: a closed form that missed the goal could not survive the
    end-pose check, and a shorter local optimum would be found from the other starts.

    The closed form of a word with a unique geometry (or minimised over its free
    parameter) is the word's optimum, so the numerical length must equal it.  The
    time-only words (:data:`hybrid.words.TIME_ONLY_WORDS`) are different: their closed
    form is the maximum principle's candidate, one member of a family the restricted
    problem optimises over, and a cheaper member (often a degenerate one, another word
    of the family) is no contradiction; for them the error is how much *costlier* the
    numerical solution is than the candidate (0 when it is cheaper or equal).

    Returns
    -------
    (errors, failures)
        Relative error per word solved, and the feasible words whose solve found no path.
    """
    errors: dict[str, float] = {}
    failures: list[str] = []
    paper = PAPER_FREE_WORDS if problem.free_heading else PAPER_PRESCRIBED_WORDS
    for k, (word, batch) in enumerate(batches.items()):
        closed = float(batch.length)
        feasible = math.isfinite(closed)
        if not feasible and word not in paper:
            continue
        guesses = [_segment_durations(problem, word, batch)] if feasible else []
        sol = solve_word(problem, parse_word(word), starts=settings.restricted_starts,
                         seed=settings.seed + 100 + k, guesses=guesses)
        numeric = math.inf if sol is None else math.fsum(sol.lengths)
        if feasible and sol is None:
            failures.append(word)
        if not math.isfinite(closed) or not math.isfinite(numeric):
            errors[word] = 0.0 if closed == numeric else math.inf
        elif word in TIME_ONLY_WORDS:
            candidate = _cost(problem, word, guesses[0])
            assert sol is not None
            errors[word] = max(sol.cost - candidate, 0.0) / max(candidate, 1e-12)
        else:
            errors[word] = abs(numeric - closed) / max(closed, 1e-12)
    return errors, tuple(failures)


def _case(problem: OcpProblem, batches: dict[str, WordBatch], settings: Settings) -> CaseResult:
    paper = PAPER_FREE_WORDS if problem.free_heading else PAPER_PRESCRIBED_WORDS
    closed_word, closed_length, closed_cost = _closed_choice(
        {w: batches[w] for w in paper}, problem)
    planner_word, planner_length, planner_cost = _closed_choice(batches, problem)
    errors, failures = _restricted_check(problem, batches, settings)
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
        planner_word=planner_word,
        planner_length=planner_length,
        planner_cost=planner_cost,
        restricted_rel_err=errors,
        solve_failures=failures,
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
    return _case(problem, word_lengths(alpha, beta, d, objective=settings.objective), settings)


def verify_free_case(alpha: float, d: float, settings: Settings = Settings()) -> CaseResult:
    """Verify one free-heading query (pure function; see :func:`verify_case`)."""
    problem = OcpProblem(alpha, d, None, settings.objective, PAPER_MODES)
    return _case(problem, word_lengths(alpha, None, d, objective=settings.objective), settings)


def _run_one(job: tuple[str, tuple[float, ...], Settings]) -> CaseResult:
    kind, args, settings = job
    if kind == "free":
        return verify_free_case(args[0], args[1], settings)
    return verify_case(args[0], args[1], args[2], settings)


def run_verification(
    grid: Grid | RandomGrid | str = "default",
    settings: Settings = Settings(),
    *,
    processes: Workers = 2,
    progress: Callable[[int, int], None] | None = None,
) -> VerificationReport:
    """Verify every case of a grid.

    Parameters
    ----------
    grid : Grid, RandomGrid or str
        A :class:`Grid`, a :class:`RandomGrid` or a name of :data:`GRIDS`.
    settings : Settings, optional
        Objective and numerical settings.
    processes : int, Engine or Map, optional
        Worker processes (1 runs in this process), or where else to run the cases
        (:data:`analysis.parallel.Workers`).
    progress : callable, optional
        Called as ``progress(done, total)`` after each case.

    Returns
    -------
    VerificationReport
    """
    if isinstance(grid, str):
        grid = GRIDS[check_choice("grid", grid, tuple(GRIDS))]
    check_workers(processes, "processes")
    if isinstance(grid, Grid):
        check_finite("distances", grid.distances)
    jobs: list[tuple[str, tuple[float, ...], Settings]] = [
        ("free", c, settings) for c in grid.free_cases()]
    jobs += [("prescribed", c, settings) for c in grid.prescribed_cases()]
    start = time.perf_counter()
    # forkserver, not fork: a process that has already run a HiGHS MILP (its solver
    # threads) forks children that can spin forever inside HiGHS.
    with mapper(processes, start_method="forkserver") as pmap:
        results = pmap(_run_one, jobs, progress)
    seconds = time.perf_counter() - start
    free = tuple(r for r in results if r.beta is None)
    prescribed = tuple(r for r in results if r.beta is not None)
    report = VerificationReport(grid.name, settings, prescribed, free, seconds, pmap.workers)
    _LOG.info("verified %d cases in %.1f s", len(results), seconds)
    return report
