"""Tuning of the threshold schedule v_t(s/s0), the guard layout and the hysteresis.

:func:`tune` searches the space of :class:`analysis.tuning_space.SearchSpace` for the
controller with the lowest objective J on the training seeds
(:mod:`analysis.tuning_space` defines the space, the training starts and J).

**Optimiser**: :func:`scipy.optimize.differential_evolution` (``best1bin``,
deferred updating, integrality on the layout index, no polishing), started from a
Latin hypercube population that contains the paper's schedule under every layout,
so the result is never worse than the paper's controller on the training seeds.
Tuned on a robot (``robot``), every candidate and the paper's baseline are on that
robot's modes ``S+``, ``S-``, ``R`` and R_min, and the result records the robot
(:func:`analysis.tuning_space.paper_base`).
The budget is the number of candidate evaluations: population P (default 16) ×
(generations + 1).  Each evaluation decodes the optimiser's vector into one
:class:`hybrid.controller.Controller` and scores it
(:func:`analysis.tuning_space.evaluate_controller`); the vectors are mapped over
``workers`` (:func:`analysis.parallel.mapper`: local processes or a dask cluster).

The held-out comparison of the result is :mod:`analysis.comparison`; the exported
controller and its evidence are :mod:`analysis.evidence`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from analysis.parallel import Workers, check_workers, mapper
from analysis.stability import PAPER_CONDITIONS, TRAIN, NoiseCondition, Scenario
from analysis.tuning_space import (
    TRAINING_SCENARIOS,
    Candidate,
    EvaluationSpec,
    Score,
    SearchSpace,
    SynthesisCandidate,
    SynthesisSpace,
    candidate_of,
    evaluate_controller,
    paper_base,
)
from hybrid.checks import check_int
from hybrid.robot import Robot
from hybrid.robot_modes import modes_from_robot

__all__ = [
    "DEFAULT_BUDGET",
    "TuningProgress",
    "TuningResult",
    "runs_per_start",
    "tune",
]

_LOG = logging.getLogger(__name__)

#: Default number of candidate evaluations of :func:`tune`.
DEFAULT_BUDGET: Final = 192
#: Default search space of :func:`tune`.
_SPACE: Final = SearchSpace()


@dataclass(frozen=True)
class _Objective:
    """Picklable J(x) for the optimiser: decode the vector, score the controller."""

    space: SearchSpace | SynthesisSpace
    spec: EvaluationSpec

    def __call__(self, x: Sequence[float]) -> float:
        return evaluate_controller(self.space.decode(x, robot=self.spec.robot),
                                   self.spec).objective


@dataclass(frozen=True)
class TuningProgress:
    """Progress after one generation of the optimiser.

    Attributes
    ----------
    generation, evaluations, budget : int
        Generations done, candidate evaluations so far, planned evaluations.
    best_objective : float
        Best J so far.
    best_reach_rate : float
        Training reach rate (all runs) of the best candidate (exact, from J).
    best : Candidate or SynthesisCandidate
        The parameters of the best candidate so far.
    elapsed : float
        Seconds since the start.
    """

    generation: int
    evaluations: int
    budget: int
    best_objective: float
    best_reach_rate: float
    best: Candidate | SynthesisCandidate
    elapsed: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"generation": self.generation, "evaluations": self.evaluations,
                "budget": self.budget, "best_objective": self.best_objective,
                "best_reach_rate": self.best_reach_rate, "best": self.best.to_dict(),
                "elapsed": self.elapsed}


def _rate_from_objective(j: float, spec: EvaluationSpec) -> float:
    total = spec.campaigns * spec.runs
    return math.ceil((1.0 - j) * total - 1e-9) / total


@dataclass(frozen=True)
class TuningResult:
    """Outcome of :func:`tune`.

    Attributes
    ----------
    best : Score
        The winner on the training seeds; ``best.controller`` is named ``"tuned"``
        (on the robot's modes and recording it, when tuned on a robot).
    paper : Score
        The paper's controller on the same training seeds and modes (the robot's,
        when tuned on a robot: :func:`analysis.tuning_space.paper_base`).
    spec : EvaluationSpec
        The training spec (seeds included).
    space : SearchSpace or SynthesisSpace
        The search space.
    history : tuple of TuningProgress
        One entry per generation.
    evaluations : int
        Candidate evaluations done.
    seconds : float
        Wall time, s.
    workers : int
        Candidates evaluated at once (processes, or the dask cluster's worker threads).
    seed : int
        Tuning seed (optimiser and training seeds).
    budget : int
        Planned evaluations.
    """

    best: Score
    paper: Score
    spec: EvaluationSpec
    space: SearchSpace | SynthesisSpace
    history: tuple[TuningProgress, ...]
    evaluations: int
    seconds: float
    workers: int
    seed: int
    budget: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"best": self.best.to_dict(), "paper": self.paper.to_dict(),
                "train": self.spec.to_dict(), "evaluations": self.evaluations,
                "budget": self.budget, "seconds": self.seconds, "workers": self.workers,
                "seed": self.seed, "history": [h.to_dict() for h in self.history]}


def runs_per_start(runs: int, starts: int) -> int:
    """Training runs per (start, condition) campaign: ``ceil(runs / starts)``, at least 1."""
    check_int("runs", runs, 1)
    check_int("starts", starts, 1)
    return -(-runs // starts)


def tune(*, budget: int = DEFAULT_BUDGET, seed: int = 0, runs: int = 128,
         space: SearchSpace | SynthesisSpace = _SPACE,
         scenarios: Scenario | Sequence[Scenario] = TRAINING_SCENARIOS,
         conditions: Sequence[NoiseCondition] = PAPER_CONDITIONS, population: int = 16,
         robot: Robot | None = None, workers: Workers = 1,
         progress: Callable[[TuningProgress], None] | None = None) -> TuningResult:
    """Search the schedule family, hysteresis and layout by differential evolution.

    Parameters
    ----------
    budget : int, optional
        Candidate evaluations (≥ population); generations = budget // population - 1.
    seed : int, optional
        Seeds the optimiser and the training noise (role :data:`analysis.stability.TRAIN`).
    runs : int, optional
        Training runs per noise condition per candidate, split across the starts
        (:func:`runs_per_start` runs per start and condition).
    space : SearchSpace or SynthesisSpace, optional
        Bounds and layouts (default ``SearchSpace()``); a :class:`SynthesisSpace` tunes
        the synthesis layout's spread, hysteresis and dwell instead.
    scenarios : Scenario or sequence of Scenario, optional
        Training starts (default :data:`analysis.tuning_space.TRAINING_SCENARIOS`: the
        paper's start and one start per quadrant); they must share goal and time limit.
    conditions : optional
        Noise conditions of the objective.
    population : int, optional
        Population size P ≥ 5 (contains the paper's schedule under every layout).
    robot : Robot, optional
        The robot trained on; the candidates are on its modes ``S+``, ``S-``, ``R``
        (frequencies, u1, u2) and its R_min, and record it.  The conditions replace
        its process noise.  Default: each candidate's nominal robot, on the paper's
        modes.
    workers : int, Engine or Map, optional
        Processes evaluating candidates, or where else to evaluate them
        (:data:`analysis.parallel.Workers`).
    progress : callable, optional
        Called with a :class:`TuningProgress` after each generation.

    Returns
    -------
    TuningResult

    Raises
    ------
    ValueError
        For bad arguments, or a robot without usable modes (naming its file and the mode).
    """
    from scipy.optimize import differential_evolution

    check_workers(workers)
    check_int("population", population, 5)
    check_int("budget", budget, population)
    if robot is not None:
        modes_from_robot(robot)  # refused before any work
    scen = (scenarios,) if isinstance(scenarios, Scenario) else tuple(scenarios)
    spec = EvaluationSpec.make(seed, runs=runs_per_start(runs, max(len(scen), 1)), role=TRAIN,
                               scenarios=scen, conditions=conditions, robot=robot)
    rng = np.random.default_rng([seed, 7])
    init = space.initial_population(population, rng)
    generations = budget // population - 1
    objective = _Objective(space, spec)
    history: list[TuningProgress] = []
    start = time.perf_counter()

    def callback(intermediate_result: Any) -> None:
        intermediate = intermediate_result
        best = candidate_of(space.decode(intermediate.x))
        step = TuningProgress(len(history) + 1, population * (len(history) + 2), budget,
                              float(intermediate.fun), _rate_from_objective(intermediate.fun, spec),
                              best, time.perf_counter() - start)
        history.append(step)
        _LOG.info("generation %d: %d/%d evaluations, best J %.6f (reach %.4f) %s",
                  step.generation, step.evaluations, budget, step.best_objective,
                  step.best_reach_rate, best.to_dict())
        if progress is not None:
            progress(step)

    with mapper(workers) as pmap:
        res = differential_evolution(
            objective, space.bounds, init=init, maxiter=max(generations, 0), tol=0.0, atol=0.0,
            polish=False, updating="deferred", integrality=space.integrality, rng=rng,
            workers=pmap, callback=callback)
    best = evaluate_controller(space.decode(res.x, name="tuned", robot=robot), spec)
    paper = evaluate_controller(paper_base("paper", robot), spec)
    seconds = time.perf_counter() - start
    _LOG.info("tuning: %d evaluations in %.1f s; best J %.6f", res.nfev, seconds, best.objective)
    return TuningResult(best, paper, spec, space, tuple(history), int(res.nfev), seconds,
                        pmap.workers, seed, budget)
