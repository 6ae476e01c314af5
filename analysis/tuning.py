"""Tuning of the threshold schedule v_t(s/s0), the guard layout and the hysteresis.

**Search space** (:class:`SearchSpace`): the power family of
:class:`hybrid.guards.PowerSchedule` — ``far`` (v_t for s/s0 > knee), ``near``
(v_t at the goal), ``knee`` and ``exponent`` — plus the controller's hysteresis
margin and the guard layout (an integer index into ``layouts``).  The paper's
controller is the point (0.1, 0.2, 0.9, ln2/ln10, 0, "paper").

**Training scenarios** (:data:`TRAINING_SCENARIOS`).  The paper's start (0, 0, π/6)
has the goal (10, 0) on the robot's right, where the literal ``paper`` layout works;
from a start with the goal on its left that layout backs up to v = -v_t and then
chatters S+/S- on a line (:mod:`hybrid.guards`).  So candidates are scored from
five starts towards the same goal: the paper's, and headings 45°, 135°, 225° and
315° at the origin, one in each quadrant relative to the goal bearing (the goal is
on the right for 45° and 135°, on the left for 225° and 315°; the twin's
``quadrants`` scenario).  All share the goal, the integrator and the time limit, so
the 5 × C campaigns run in one time loop.  The training runs per noise condition
are split across the starts (``ceil(runs / 5)`` each), so a candidate costs about
what one start with ``runs`` runs did.

**Objective** (lexicographic, as a scalar that respects the order).  A candidate is
scored on G = (starts × noise conditions) campaigns (default noise: the paper's
Gaussian 0.01–0.05 and uniform 0.01) with n runs each and the same seeds for every
candidate (common random numbers).  With k reaching runs in total, R = k / (G n) the
reach rate over all training runs, T the mean over campaigns of the mean time to
reach (the time limit for a campaign where no run reaches), divided by the time
limit, and S the mean over campaigns of the mean number of mode switches,

    J = (1 - R) + (T + 10⁻³ · S / (1 + S)) / (2 G n).

The second term is below half of one run's worth of reach rate, 1 / (G n), so a
candidate that reaches with more runs always has the smaller J (exactly
lexicographic in R); among equal R, J orders by T, and S breaks ties among times
that differ by less than 10⁻³ of the time limit (0.18 s for the paper scenario).

**Optimiser**: :func:`scipy.optimize.differential_evolution` (``best1bin``,
deferred updating, integrality on the layout index, no polishing), started from a
Latin hypercube population that contains the paper's schedule under every layout,
so the result is never worse than the paper's controller on the training seeds.
The budget is the number of candidate evaluations: population P (default 16) ×
(generations + 1).

**Purity**: :func:`evaluate_candidate` is a pure function of (parameters, spec),
where the spec holds the scenarios, conditions, runs and integer seeds; the
optimiser maps it over a process pool (``workers``), and could map it over any
distributed engine.

**Held-out evaluation**: the final comparison (:func:`compare`) uses different
seeds (role :data:`analysis.stability.HELD_OUT`) and more runs than the search; it
adds one row per quadrant start (:data:`QUADRANT_SCENARIOS`, under the robustness
noise, seed role :data:`QUADRANT_ROLE`).
"""

from __future__ import annotations

import functools
import logging
import math
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Final

import numpy as np

from analysis.batchsim import NoiseGroup, noise_table, simulate_groups
from analysis.parallel import check_workers, mapper
from analysis.robustness import (
    ROBUSTNESS_CASES,
    ROBUSTNESS_NOISE,
    RobustnessCase,
    run_robustness,
)
from analysis.stability import (
    HELD_OUT,
    PAPER_CONDITIONS,
    PAPER_SCENARIO,
    TRAIN,
    NoiseCondition,
    RateRow,
    Scenario,
    StabilityResult,
    condition_seed,
    rate_row,
    run_stability,
)
from hybrid.controller import Controller, paper_controller, save_controller
from hybrid.guards import LAYOUTS, PAPER_EXPONENT, PowerSchedule

__all__ = [
    "DEFAULT_BUDGET",
    "PAPER_CANDIDATE",
    "QUADRANT_SCENARIOS",
    "TRAINING_SCENARIOS",
    "Candidate",
    "Comparison",
    "EvaluationSpec",
    "Score",
    "SearchSpace",
    "TuningProgress",
    "TuningResult",
    "compare",
    "evaluate_candidate",
    "export_controller",
    "objective_value",
    "package_versions",
    "runs_per_start",
    "tune",
    "tuned_controller",
]

_LOG = logging.getLogger(__name__)

#: Default number of candidate evaluations of :func:`tune`.
DEFAULT_BUDGET: Final = 128
#: Weight of the switch term inside the secondary term of J.
SWITCH_WEIGHT: Final = 1e-3
#: Start headings of the quadrant scenarios, degrees CCW from the goal bearing (+x).
QUADRANT_HEADINGS: Final = (45.0, 135.0, 225.0, 315.0)
#: One start in each quadrant relative to the goal bearing, towards the paper's goal.
QUADRANT_SCENARIOS: Final = tuple(
    Scenario(start=(0.0, 0.0, math.radians(h)), goal=PAPER_SCENARIO.goal)
    for h in QUADRANT_HEADINGS)
#: The training starts of :func:`tune`: the paper's and the four quadrant starts.
TRAINING_SCENARIOS: Final = (PAPER_SCENARIO, *QUADRANT_SCENARIOS)
#: Seed role of the held-out quadrant rows (see :func:`analysis.stability.condition_seed`).
QUADRANT_ROLE: Final = 4


@dataclass(frozen=True)
class Candidate:
    """One point of the search space: a schedule, a hysteresis and a layout.

    Parameters
    ----------
    layout : str
        Name of a built-in layout (:data:`hybrid.guards.LAYOUTS`).
    far, near, knee, exponent : float
        :class:`hybrid.guards.PowerSchedule` parameters (rad, rad, -, -).
    hysteresis : float
        Guard widening of the previous mode, rad.
    """

    layout: str
    far: float
    near: float
    knee: float
    exponent: float
    hysteresis: float = 0.0

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {sorted(LAYOUTS)}, got {self.layout!r}")
        PowerSchedule(self.far, self.near, self.knee, self.exponent)  # validates
        if not (math.isfinite(self.hysteresis) and 0.0 <= self.hysteresis < math.pi / 2):
            raise ValueError(f"hysteresis must be in [0, pi/2) rad, got {self.hysteresis!r}")

    @property
    def schedule(self) -> PowerSchedule:
        """The threshold schedule."""
        return PowerSchedule(self.far, self.near, self.knee, self.exponent)

    def controller(self, base: Controller | None = None, **fields: Any) -> Controller:
        """A controller with this candidate's law on ``base``'s modes (default: the paper's)."""
        ctrl = base if base is not None else paper_controller(layout=self.layout)
        return ctrl.replace(layout=self.layout, schedule=self.schedule,
                            hysteresis=self.hysteresis, **fields)

    def to_dict(self) -> dict[str, Any]:
        """Return the parameters."""
        return {"layout": self.layout, "far": self.far, "near": self.near, "knee": self.knee,
                "exponent": self.exponent, "hysteresis": self.hysteresis}


#: The paper's controller as a candidate.
PAPER_CANDIDATE: Final = Candidate("paper", 0.1, 0.2, 0.9, PAPER_EXPONENT, 0.0)


@dataclass(frozen=True)
class SearchSpace:
    """Box bounds of the continuous parameters and the layouts searched.

    Parameters
    ----------
    far, near : tuple of float
        Bounds of the far/near thresholds, rad, within [0, π/2).
    knee : tuple of float
        Bounds of the knee, within (0, 1).
    exponent : tuple of float
        Bounds of the exponent, ≥ 0.
    hysteresis : tuple of float
        Bounds of the hysteresis, rad.
    layouts : tuple of str
        Layout names; the optimiser sees their index.
    """

    far: tuple[float, float] = (0.02, 0.8)
    near: tuple[float, float] = (0.02, 0.8)
    knee: tuple[float, float] = (0.05, 0.95)
    exponent: tuple[float, float] = (0.0, 3.0)
    hysteresis: tuple[float, float] = (0.0, 0.3)
    layouts: tuple[str, ...] = ("paper", "rsminus", "forward")

    def __post_init__(self) -> None:
        for name in ("far", "near", "knee", "exponent", "hysteresis"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"{name} bounds must be finite with low <= high, got {(lo, hi)}")
        if not self.layouts or any(n not in LAYOUTS for n in self.layouts):
            raise ValueError(f"layouts must be names among {sorted(LAYOUTS)}, got {self.layouts}")

    @property
    def bounds(self) -> list[tuple[float, float]]:
        """Bounds of the vector (far, near, knee, exponent, hysteresis, layout index)."""
        return [self.far, self.near, self.knee, self.exponent, self.hysteresis,
                (0.0, float(len(self.layouts) - 1))]

    @property
    def integrality(self) -> list[bool]:
        """Which vector entries are integers (the layout index)."""
        return [False] * 5 + [True]

    def decode(self, x: Sequence[float]) -> Candidate:
        """The candidate of a parameter vector (values clipped into the bounds)."""
        vec = np.asarray(x, dtype=float).ravel()
        if vec.shape != (6,) or not np.isfinite(vec).all():
            raise ValueError(f"x must be 6 finite numbers, got {x!r}")
        lo, hi = np.array(self.bounds).T
        vec = np.clip(vec, lo, hi)
        layout = self.layouts[round(float(vec[5]))]
        return Candidate(layout, *(float(v) for v in vec[:5]))

    def encode(self, candidate: Candidate) -> list[float]:
        """The parameter vector of a candidate whose layout is in :attr:`layouts`."""
        return [candidate.far, candidate.near, candidate.knee, candidate.exponent,
                candidate.hysteresis, float(self.layouts.index(candidate.layout))]


@dataclass(frozen=True)
class EvaluationSpec:
    """Everything a candidate's score depends on besides its parameters.

    Campaign g = i·C + j is start i under noise condition j.

    Parameters
    ----------
    scenarios : tuple of Scenario
        Starts; all share the goal, the integrator and the time limit.
    conditions : tuple of NoiseCondition
        Noise conditions (C of them).
    runs : int
        Runs per campaign (start × condition).
    seeds : tuple of int
        One integer seed per campaign (the same for every candidate: CRN).
    """

    scenarios: tuple[Scenario, ...]
    conditions: tuple[NoiseCondition, ...]
    runs: int
    seeds: tuple[int, ...]

    def __post_init__(self) -> None:
        if isinstance(self.scenarios, Scenario):
            object.__setattr__(self, "scenarios", (self.scenarios,))
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        object.__setattr__(self, "conditions", tuple(self.conditions))
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        if not self.scenarios or any(not isinstance(s, Scenario) for s in self.scenarios):
            raise TypeError(f"scenarios must be a non-empty sequence of Scenario, got "
                            f"{self.scenarios!r}")
        first = self.scenarios[0]
        if any((s.goal, s.integrator, s.limit) != (first.goal, first.integrator, first.limit)
               for s in self.scenarios):
            raise ValueError("training scenarios must share the goal, integrator and time "
                             f"limit, got {[s.to_dict() for s in self.scenarios]}")
        if not self.conditions or len(self.seeds) != self.campaigns:
            raise ValueError(f"need one seed per (scenario, condition), got {len(self.seeds)} "
                             f"seeds for {len(self.scenarios)} scenarios x "
                             f"{len(self.conditions)} conditions")
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs < 1:
            raise ValueError(f"runs must be an integer >= 1, got {self.runs!r}")

    @property
    def scenario(self) -> Scenario:
        """The first scenario (the paper's start in the default training set)."""
        return self.scenarios[0]

    @property
    def campaigns(self) -> int:
        """Number of campaigns G = scenarios × conditions."""
        return len(self.scenarios) * len(self.conditions)

    @classmethod
    def make(cls, seed: int, *, runs: int, role: int = TRAIN,
             scenarios: Scenario | Sequence[Scenario] = TRAINING_SCENARIOS,
             conditions: Sequence[NoiseCondition] = PAPER_CONDITIONS) -> EvaluationSpec:
        """Spec whose campaign g uses ``condition_seed(seed, role, g)``.

        ``runs`` is per campaign; the first scenario's campaigns get the seeds a
        one-scenario spec would.
        """
        scen = (scenarios,) if isinstance(scenarios, Scenario) else tuple(scenarios)
        n = len(scen) * len(conditions)
        return cls(scen, tuple(conditions), runs,
                   tuple(condition_seed(seed, role, g) for g in range(n)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"scenarios": [s.to_dict() for s in self.scenarios],
                "conditions": [c.to_dict() for c in self.conditions], "runs": self.runs,
                "seeds": list(self.seeds)}

    def campaign_conditions(self) -> list[NoiseCondition]:
        """The noise condition of every campaign, in campaign order."""
        return [c for _ in self.scenarios for c in self.conditions]

    def groups(self) -> list[NoiseGroup]:
        """The noise group of every campaign, in campaign order."""
        return [NoiseGroup(c.noise, c.amplitude, s) for c, s in
                zip(self.campaign_conditions(), self.seeds, strict=True)]


def objective_value(reached: Sequence[int], runs: int, mean_times: Sequence[float],
                    mean_switches: Sequence[float], time_limit: float) -> float:
    """The scalarised lexicographic objective J (see the module docstring); lower is better.

    Parameters
    ----------
    reached : sequence of int
        Reaching runs per condition.
    runs : int
        Runs per condition.
    mean_times : sequence of float
        Mean time to reach per condition, s (NaN where none reached).
    mean_switches : sequence of float
        Mean mode switches per condition (NaN where none reached).
    time_limit : float
        s, > 0.
    """
    c = len(reached)
    if c == 0 or len(mean_times) != c or len(mean_switches) != c:
        raise ValueError("reached, mean_times and mean_switches must have the same non-zero length")
    if runs < 1 or any(not 0 <= k <= runs for k in reached) or not time_limit > 0:
        raise ValueError(f"need runs >= 1, 0 <= reached <= runs, time_limit > 0; got "
                         f"{runs!r}, {list(reached)!r}, {time_limit!r}")
    rate = sum(reached) / (c * runs)
    times = [min(t, time_limit) if math.isfinite(t) else time_limit for t in mean_times]
    t_norm = sum(times) / (c * time_limit)
    sw = [s for s in mean_switches if math.isfinite(s)]
    s_mean = sum(sw) / len(sw) if sw else 0.0
    secondary = t_norm + SWITCH_WEIGHT * s_mean / (1.0 + s_mean)
    return (1.0 - rate) + secondary / (2.0 * c * runs)


@dataclass(frozen=True)
class Score:
    """A candidate's evaluation on an :class:`EvaluationSpec`.

    Attributes
    ----------
    candidate : Candidate
        The parameters.
    rows : tuple of RateRow
        One per campaign (start i, condition j at i·C + j).
    objective : float
        J (lower is better).
    """

    candidate: Candidate
    rows: tuple[RateRow, ...]
    objective: float

    @property
    def reach_rate(self) -> float:
        """Reach rate over all training runs."""
        return sum(r.reached for r in self.rows) / sum(r.runs for r in self.rows)

    @property
    def mean_time(self) -> float:
        """Mean over campaigns of the mean time to reach, s (NaN if none reached)."""
        times = [r.mean_time for r in self.rows if math.isfinite(r.mean_time)]
        return sum(times) / len(times) if times else math.nan

    @property
    def mean_switches(self) -> float:
        """Mean over campaigns of the mean number of switches (NaN if none reached)."""
        sw = [r.mean_switches for r in self.rows if math.isfinite(r.mean_switches)]
        return sum(sw) / len(sw) if sw else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"candidate": self.candidate.to_dict(), "objective": self.objective,
                "reach_rate": self.reach_rate,
                "mean_time": self.mean_time if math.isfinite(self.mean_time) else None,
                "mean_switches": self.mean_switches if math.isfinite(self.mean_switches) else None,
                "rows": [r.to_dict() for r in self.rows]}


@functools.lru_cache(maxsize=2)
def _noise_of(spec: EvaluationSpec, dt: float) -> np.ndarray:
    """The noise table of a spec (a memo of a pure function: identical for every candidate)."""
    steps = math.ceil(spec.scenario.limit / dt - 1e-9)
    return noise_table(spec.groups(), spec.runs, steps)


def evaluate_candidate(candidate: Candidate, spec: EvaluationSpec) -> Score:
    """Score one candidate: a pure function of (candidate, spec).

    All campaigns (every start under every condition) run in one loop
    (:func:`analysis.batchsim.simulate_groups`, which reproduces
    :func:`hybrid.simulate.simulate` run by run).

    Parameters
    ----------
    candidate : Candidate
        The parameters.
    spec : EvaluationSpec
        Scenarios, conditions, runs and seeds.
    """
    ctrl = candidate.controller(name="candidate")
    scen = spec.scenario
    starts = [s.start for s in spec.scenarios for _ in spec.conditions]
    results = simulate_groups(ctrl, starts, scen.goal, spec.groups(), runs=spec.runs,
                              time_limit=scen.limit, integrator=scen.integrator,
                              table=_noise_of(spec, ctrl.sample_time))
    rows = [rate_row(r, c, s) for r, c, s in
            zip(results, spec.campaign_conditions(), spec.seeds, strict=True)]
    j = objective_value([r.reached for r in rows], spec.runs, [r.mean_time for r in rows],
                        [r.mean_switches for r in rows], spec.scenario.limit)
    return Score(candidate, tuple(rows), j)


@dataclass(frozen=True)
class _Objective:
    """Picklable J(x) for the optimiser."""

    space: SearchSpace
    spec: EvaluationSpec

    def __call__(self, x: Sequence[float]) -> float:
        return evaluate_candidate(self.space.decode(x), self.spec).objective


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
    best : Candidate
        The best candidate so far.
    elapsed : float
        Seconds since the start.
    """

    generation: int
    evaluations: int
    budget: int
    best_objective: float
    best_reach_rate: float
    best: Candidate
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
        The winner on the training seeds.
    paper : Score
        The paper's controller on the same training seeds.
    spec : EvaluationSpec
        The training spec (seeds included).
    space : SearchSpace
        The search space.
    history : tuple of TuningProgress
        One entry per generation.
    evaluations : int
        Candidate evaluations done.
    seconds : float
        Wall time, s.
    workers : int
        Processes used.
    seed : int
        Tuning seed (optimiser and training seeds).
    budget : int
        Planned evaluations.
    """

    best: Score
    paper: Score
    spec: EvaluationSpec
    space: SearchSpace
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


def _initial_population(space: SearchSpace, size: int, rng: np.random.Generator) -> np.ndarray:
    from scipy.stats import qmc

    lo, hi = np.array(space.bounds).T
    sample = qmc.LatinHypercube(d=6, seed=rng).random(size)
    pop = lo + sample * (hi - lo)
    pop[:, 5] = np.floor(sample[:, 5] * len(space.layouts)).clip(0, len(space.layouts) - 1)
    seeded = [Candidate(n, PAPER_CANDIDATE.far, PAPER_CANDIDATE.near, PAPER_CANDIDATE.knee,
                        PAPER_CANDIDATE.exponent, 0.0) for n in space.layouts]
    for i, cand in enumerate(seeded[:size]):
        pop[i] = np.clip(space.encode(cand), lo, hi)
    return pop


def runs_per_start(runs: int, starts: int) -> int:
    """Training runs per (start, condition) campaign: ``ceil(runs / starts)``, at least 1."""
    for name, value in (("runs", runs), ("starts", starts)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return -(-runs // starts)


def tune(*, budget: int = DEFAULT_BUDGET, seed: int = 0, runs: int = 128,
         space: SearchSpace = SearchSpace(),
         scenarios: Scenario | Sequence[Scenario] = TRAINING_SCENARIOS,
         conditions: Sequence[NoiseCondition] = PAPER_CONDITIONS, population: int = 16,
         workers: int = 1, progress: Callable[[TuningProgress], None] | None = None
         ) -> TuningResult:
    """Search the schedule family, hysteresis and layout by differential evolution.

    Parameters
    ----------
    budget : int, optional
        Candidate evaluations (≥ population); generations = budget // population - 1.
    seed : int, optional
        Seeds the optimiser and the training noise (role :data:`TRAIN`).
    runs : int, optional
        Training runs per noise condition per candidate, split across the starts
        (:func:`runs_per_start` runs per start and condition).
    space : SearchSpace, optional
        Bounds and layouts.
    scenarios : Scenario or sequence of Scenario, optional
        Training starts (default :data:`TRAINING_SCENARIOS`: the paper's start and one
        start per quadrant); they must share goal, integrator and time limit.
    conditions : optional
        Noise conditions of the objective.
    population : int, optional
        Population size P ≥ 5 (contains the paper's schedule under every layout).
    workers : int, optional
        Processes evaluating candidates.
    progress : callable, optional
        Called with a :class:`TuningProgress` after each generation.

    Returns
    -------
    TuningResult
    """
    from scipy.optimize import differential_evolution

    check_workers(workers)
    if isinstance(population, bool) or not isinstance(population, int) or population < 5:
        raise ValueError(f"population must be an integer >= 5, got {population!r}")
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < population:
        raise ValueError(f"budget must be an integer >= population ({population}), got {budget!r}")
    scen = (scenarios,) if isinstance(scenarios, Scenario) else tuple(scenarios)
    spec = EvaluationSpec.make(seed, runs=runs_per_start(runs, max(len(scen), 1)), role=TRAIN,
                               scenarios=scen, conditions=conditions)
    rng = np.random.default_rng([seed, 7])
    init = _initial_population(space, population, rng)
    generations = budget // population - 1
    objective = _Objective(space, spec)
    history: list[TuningProgress] = []
    start = time.perf_counter()

    def callback(intermediate_result: Any) -> None:
        intermediate = intermediate_result
        best = space.decode(intermediate.x)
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
            workers=pmap if workers > 1 else 1, callback=callback)
    best = evaluate_candidate(space.decode(res.x), spec)
    paper = evaluate_candidate(PAPER_CANDIDATE, spec)
    seconds = time.perf_counter() - start
    _LOG.info("tuning: %d evaluations in %.1f s; best J %.6f", res.nfev, seconds, best.objective)
    return TuningResult(best, paper, spec, space, tuple(history), int(res.nfev), seconds,
                        workers, seed, budget)


# ------------------------------------------------------------ before / after


@dataclass(frozen=True)
class Comparison:
    """The paper's and the tuned controller on held-out seeds.

    Attributes
    ----------
    names : tuple of str
        Controller labels, e.g. ("paper", "tuned").
    stability : tuple of StabilityResult
        Held-out noise study of each controller (same seeds).
    robustness : tuple of tuple of RateRow
        ``robustness[i][j]``: controller i, case j (same seeds).
    cases : tuple of RobustnessCase
        The robustness cases.
    objectives : tuple of float
        Held-out J of each controller (on the noise study).
    seconds : float
        Wall time, s.
    robustness_noise : NoiseCondition
        Base noise of the robustness cases and of the quadrant rows.
    quadrants : tuple of tuple of RateRow
        ``quadrants[i][j]``: controller i from start j of :attr:`quadrant_scenarios`.
    quadrant_scenarios : tuple of Scenario
        The quadrant starts.
    """

    names: tuple[str, ...]
    stability: tuple[StabilityResult, ...]
    robustness: tuple[tuple[RateRow, ...], ...]
    cases: tuple[RobustnessCase, ...]
    objectives: tuple[float, ...]
    seconds: float
    robustness_noise: NoiseCondition = field(default=ROBUSTNESS_NOISE)
    quadrants: tuple[tuple[RateRow, ...], ...] = ()
    quadrant_scenarios: tuple[Scenario, ...] = ()

    def quadrant_label(self, j: int) -> str:
        """Row label of quadrant start j, e.g. ``"start 225° (gauss 0.02)"``."""
        heading = math.degrees(self.quadrant_scenarios[j].start[2]) % 360.0
        return f"start {heading:.0f}° ({self.robustness_noise.label})"

    def worst_quadrant(self, i: int) -> RateRow | None:
        """Controller i's quadrant row with the lowest reach rate (None without quadrants)."""
        rows = self.quadrants[i] if self.quadrants else ()
        return min(rows, key=lambda r: r.reach_rate) if rows else None

    def table(self) -> list[dict[str, Any]]:
        """One row per noise condition and robustness case: each controller's rate and CI."""
        out: list[dict[str, Any]] = []
        for j, row in enumerate(self.stability[0].rows):
            out.append({"case": f"{row.noise} {row.amplitude:g}", "group": "noise",
                        **{n: _cell(s.rows[j]) for n, s in zip(self.names, self.stability,
                                                               strict=True)}})
        for j, case in enumerate(self.cases):
            out.append({"case": case.name, "group": "robustness",
                        **{n: _cell(r[j]) for n, r in zip(self.names, self.robustness,
                                                          strict=True)}})
        for j in range(len(self.quadrant_scenarios)):
            out.append({"case": self.quadrant_label(j), "group": "quadrant",
                        **{n: _cell(q[j]) for n, q in zip(self.names, self.quadrants,
                                                          strict=True)}})
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: the table, the studies and the robustness rows."""
        return {"names": list(self.names), "table": self.table(),
                "held_out_objective": dict(zip(self.names, self.objectives, strict=True)),
                "robustness_noise": self.robustness_noise.to_dict(),
                "cases": [c.to_dict() for c in self.cases],
                "stability": [s.to_dict(domains=False) for s in self.stability],
                "robustness": [[r.to_dict() for r in rows] for rows in self.robustness],
                "quadrant_scenarios": [s.to_dict() for s in self.quadrant_scenarios],
                "quadrants": [[r.to_dict() for r in rows] for rows in self.quadrants],
                "seconds": self.seconds}

    def to_markdown(self) -> str:
        """The before/after table in markdown."""
        head = "| case | " + " | ".join(f"{n} reach [95% CI] · time s · switches"
                                        for n in self.names) + " |"
        lines = [head, "|---|" + "---|" * len(self.names)]
        for row in self.table():
            cells = [f"{row[n]['reach_rate']:.4f} [{row[n]['ci'][0]:.4f}, "
                     f"{row[n]['ci'][1]:.4f}] · {_fmt(row[n]['mean_time'])} · "
                     f"{_fmt(row[n]['mean_switches'])}" for n in self.names]
            lines.append(f"| {row['case']} | " + " | ".join(cells) + " |")
        return "\n".join(lines)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def _cell(row: RateRow) -> dict[str, Any]:
    return {"reach_rate": row.reach_rate, "ci": list(row.ci), "runs": row.runs,
            "mean_time": row.mean_time if math.isfinite(row.mean_time) else None,
            "mean_switches": row.mean_switches if math.isfinite(row.mean_switches) else None}


def compare(controllers: Sequence[tuple[str, Controller]], *, runs: int = 1000,
            robustness_runs: int = 1000, seed: int = 0,
            cases: Sequence[RobustnessCase] = ROBUSTNESS_CASES,
            scenario: Scenario = PAPER_SCENARIO,
            conditions: Sequence[NoiseCondition] = PAPER_CONDITIONS,
            quadrants: Sequence[Scenario] = QUADRANT_SCENARIOS,
            workers: int = 1) -> Comparison:
    """Held-out noise study, robustness cases and quadrant starts of several controllers.

    Every controller sees the same seeds.

    Parameters
    ----------
    controllers : sequence of (str, Controller)
        Labelled controllers.
    runs, robustness_runs : int, optional
        Runs per noise condition; per robustness case and per quadrant start.
    seed : int, optional
        Held-out seed (noise study: role :data:`HELD_OUT`; robustness and quadrant
        starts: their own roles).
    cases, scenario, conditions : optional
        Robustness cases, scenario, noise conditions.
    quadrants : sequence of Scenario, optional
        Extra starts, each run under the robustness noise (default
        :data:`QUADRANT_SCENARIOS`; empty for none).
    workers : int, optional
        Processes.
    """
    start = time.perf_counter()
    studies = tuple(run_stability(c, scenario=scenario, conditions=conditions, runs=runs,
                                  seed=seed, role=HELD_OUT, workers=workers)
                    for _, c in controllers)
    robust = run_robustness([c for _, c in controllers], cases=cases, runs=robustness_runs,
                            seed=seed, scenario=scenario, workers=workers)
    quad = tuple(_quadrant_rows(c, tuple(quadrants), robustness_runs, seed)
                 for _, c in controllers)
    objectives = tuple(objective_value([r.reached for r in s.rows], runs,
                                       [r.mean_time for r in s.rows],
                                       [r.mean_switches for r in s.rows], scenario.limit)
                       for s in studies)
    return Comparison(tuple(n for n, _ in controllers), studies,
                      tuple(tuple(r) for r in robust), tuple(cases), objectives,
                      time.perf_counter() - start, quadrants=quad,
                      quadrant_scenarios=tuple(quadrants))


def _quadrant_rows(ctrl: Controller, scenarios: tuple[Scenario, ...], runs: int,
                   seed: int) -> tuple[RateRow, ...]:
    """Reach rates of ``ctrl`` from each start under the robustness noise (one time loop).

    Start j uses seed ``condition_seed(seed, QUADRANT_ROLE, j)``; the starts must share
    goal, integrator and time limit (checked by :class:`EvaluationSpec`).
    """
    if not scenarios:
        return ()
    spec = EvaluationSpec.make(seed, runs=runs, role=QUADRANT_ROLE, scenarios=scenarios,
                               conditions=(ROBUSTNESS_NOISE,))
    scen = spec.scenario
    results = simulate_groups(ctrl, [s.start for s in scenarios], scen.goal, spec.groups(),
                              runs=runs, time_limit=scen.limit, integrator=scen.integrator)
    return tuple(rate_row(r, ROBUSTNESS_NOISE, s) for r, s in
                 zip(results, spec.seeds, strict=True))


# ------------------------------------------------------------------- export


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages the result depends on."""
    out = {"python": platform.python_version()}
    for name in ("numpy", "scipy", "softdubins"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def verification_evidence(grid: str | None = "small", workers: int = 1) -> dict[str, Any]:
    """Evidence record of the planner verification (:mod:`analysis.verify`), if available.

    Returns a record with ``value`` = the restricted maximum relative error when the
    verification ran, or ``value`` = -1 and a note saying why it did not.
    """
    if grid is None:
        return {"metric": "verification", "value": -1.0, "note": "verification not run "
                "(disabled)"}
    try:
        from analysis.verify import run_verification
    except ImportError as exc:
        return {"metric": "verification", "value": -1.0,
                "note": f"verification not run: analysis.verify unavailable ({exc})"}
    report = run_verification(grid, processes=workers)
    summary = report.summary()
    return {"metric": "verification_restricted_max_rel_err",
            "value": float(summary["restricted_max_rel_err"]),
            "source": f"analysis.verify.run_verification({grid!r})",
            "note": "closed-form planner words against numerical optimal control",
            "conditions": {"grid": grid, "cases": float(summary["cases"]),
                           "unrestricted_not_optimal": float(len(
                               summary["unrestricted_not_optimal"])),
                           "free_heading_not_optimal": float(len(
                               summary["free_heading_not_optimal"])),
                           "seconds": float(summary["seconds"])}}


def tuned_controller(result: TuningResult, comparison: Comparison | None = None, *,
                     source: str = "", verification: dict[str, Any] | None = None) -> Controller:
    """The winning controller, carrying its evidence.

    Evidence: held-out reach rates of the tuned controller for every noise condition
    and robustness case (with CIs, runs, seeds), the training and held-out
    objectives, the tuning settings, package versions and the verification record.
    """
    index = comparison.names.index("tuned") if comparison is not None else -1
    scen = result.spec.scenario
    versions = package_versions()
    evidence: list[dict[str, Any]] = [{
        "metric": "tuning_objective_train", "value": result.best.objective,
        "source": source or "analysis.tuning.tune",
        "note": "J = (1-R) + (T + 1e-3*S/(1+S)) / (2*C*n), lexicographic in reach rate R, "
                "then mean time T/time_limit, then switches S; lower is better",
        "conditions": {"budget": float(result.budget), "evaluations": float(result.evaluations),
                       "seed": float(result.seed), "runs": float(result.spec.runs),
                       "seconds": result.seconds, "workers": float(result.workers),
                       "paper_objective_train": result.paper.objective,
                       "train_reach_rate": result.best.reach_rate,
                       "paper_train_reach_rate": result.paper.reach_rate,
                       "train_seeds": ",".join(str(s) for s in result.spec.seeds),
                       "train_runs_per_start": float(result.spec.runs),
                       "train_starts": _starts_text(result.spec.scenarios),
                       "train_goal": ",".join(f"{v:g}" for v in scen.goal),
                       "train_integrator": scen.integrator,
                       "train_time_limit": scen.limit,
                       "train_conditions": ",".join(c.label for c in result.spec.conditions),
                       **versions}}]
    if comparison is not None:
        others = {f"objective_{n}": j for n, j in zip(comparison.names, comparison.objectives,
                                                       strict=True) if n != "tuned"}
        evidence.append({"metric": "tuning_objective_held_out",
                         "value": comparison.objectives[index],
                         "note": "same J on the held-out seeds", "conditions": others})
        study = comparison.stability[index]
        for row in study.rows:
            evidence.append(_rate_evidence(row, source, {
                "role": "held_out", "integrator": scen.integrator,
                "start": list(scen.start), "goal": list(scen.goal),
                "time_limit": scen.limit}))
        for case, row in zip(comparison.cases, comparison.robustness[index], strict=True):
            evidence.append(_rate_evidence(row, source, {
                "role": "robustness", "case": case.name, "kind": case.kind,
                "case_value": case.value}))
        if comparison.quadrants:
            for q, row in zip(comparison.quadrant_scenarios, comparison.quadrants[index],
                              strict=True):
                evidence.append(_rate_evidence(row, source, {
                    "role": "quadrant", "start": list(q.start), "goal": list(q.goal),
                    "time_limit": q.limit, "integrator": q.integrator}))
    evidence.append(verification or verification_evidence(None))
    best = result.best.candidate
    return best.controller(name="tuned", description=(
        f"Tuned by differential evolution ({result.evaluations} evaluations, seed "
        f"{result.seed}): layout {best.layout}, power schedule far={best.far:.4f} "
        f"near={best.near:.4f} knee={best.knee:.4f} exponent={best.exponent:.4f}, "
        f"hysteresis {best.hysteresis:.4f} rad."), evidence=tuple(evidence))


def _starts_text(scenarios: Sequence[Scenario]) -> str:
    """Starts as ``"x,y,theta_deg;..."`` (R_min units, degrees CCW)."""
    return ";".join(f"{s.start[0]:g},{s.start[1]:g},{math.degrees(s.start[2]):g}"
                    for s in scenarios)


def _rate_evidence(row: RateRow, source: str, extra: dict[str, Any]) -> dict[str, Any]:
    return {"metric": "reach_rate", "value": row.reach_rate, "ci": list(row.ci),
            "runs": row.runs, "source": source or "analysis.tuning.compare",
            "conditions": {"noise": row.noise, "amplitude": row.amplitude,
                           "seed": str(row.seed), **extra}}


def export_controller(ctrl: Controller, path: str | Path) -> tuple[Path, str]:
    """Save via :func:`hybrid.controller.save_controller`; returns (path, content hash)."""
    return save_controller(ctrl, path), ctrl.content_hash
