"""What the tuner searches and how it scores: search space, training starts, objective.

**Search space** (:class:`SearchSpace`): the power family of
:class:`hybrid.schedules.PowerSchedule` — ``far`` (v_t for s/s0 > knee), ``near``
(v_t at the goal), ``knee`` and ``exponent`` — plus the controller's hysteresis
margin and the guard layout (an integer index into ``layouts``).  The paper's
controller is the point (0.1, 0.2, 0.9, ln2/ln10, 0, "paper").
:meth:`SearchSpace.decode` turns the optimiser's vector into a
:class:`hybrid.controller.Controller` in one construction, on the paper's modes or,
given a robot (a robot file, e.g. identified on the bench), on that robot's modes
``S+``, ``S-``, ``R`` and R_min, recording the robot (:func:`hybrid.robot_modes.on_robot`);
:func:`paper_base` is the paper's schedule under a layout on the same modes.
:class:`Candidate` is the reporting view of such a controller (its parameters).

**Training scenarios** (:data:`TRAINING_SCENARIOS`): the paper's start (0, 0, π/6) and
the origin at headings 45°, 135°, 225° and 315°, one per quadrant relative to the goal
bearing (the goal on the left for the last two, where the literal ``paper`` layout
chatters S+/S-: :mod:`hybrid.guards`; the twin's ``quadrants`` scenario).  All share the
goal and the time limit, so the 5 × C campaigns run in one time loop
(:func:`hybrid.simulate.simulate_batch`) on one robot (the controller's nominal robot
unless the spec names one).  The training runs per noise condition are split across the
starts (``ceil(runs / 5)`` each), so a candidate costs about what one start did.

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

**Purity**: :func:`evaluate_controller` is a pure function of (controller, spec),
where the spec holds the scenarios, conditions, runs, integer seeds and robot;
controllers and robots pickle, so the evaluation can be mapped over a process pool or
any distributed engine.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.stability import (
    PAPER_CONDITIONS,
    PAPER_SCENARIO,
    TRAIN,
    NoiseCondition,
    RateRow,
    Scenario,
    condition_seed,
    rate_row,
    study_robot,
    with_noise,
)
from hybrid.checks import check_choice, check_int, check_vector, none_if_nan
from hybrid.controller import LAYOUT_NAMES, Controller, paper_controller
from hybrid.guards import LAYOUTS
from hybrid.robot import Robot
from hybrid.robot_modes import on_robot
from hybrid.schedules import PowerSchedule
from hybrid.simulate import Campaign, noise_table, simulate_batch
from hybrid.synthesis import KIND as SYNTHESIS
from hybrid.synthesis import SynthesisLayout

__all__ = [
    "QUADRANT_SCENARIOS",
    "TRAINING_SCENARIOS",
    "Candidate",
    "EvaluationSpec",
    "Score",
    "SearchSpace",
    "SynthesisCandidate",
    "SynthesisSpace",
    "campaign_rows",
    "candidate_of",
    "evaluate_controller",
    "objective_value",
    "paper_base",
]

#: Weight of the switch term inside the secondary term of J.
SWITCH_WEIGHT: Final = 1e-3
#: Start headings of the quadrant scenarios, degrees CCW from the goal bearing (+x).
QUADRANT_HEADINGS: Final = (45.0, 135.0, 225.0, 315.0)
#: One start in each quadrant relative to the goal bearing, towards the paper's goal.
QUADRANT_SCENARIOS: Final = tuple(
    Scenario(start=(0.0, 0.0, math.radians(h)), goal=PAPER_SCENARIO.goal)
    for h in QUADRANT_HEADINGS)
#: The training starts of :func:`analysis.tuning.tune`: the paper's and the four quadrant starts.
TRAINING_SCENARIOS: Final = (PAPER_SCENARIO, *QUADRANT_SCENARIOS)


@functools.cache
def _paper_base(layout: str) -> Controller:
    """The paper's controller under a built-in layout: the modes every candidate runs on
    (unless a robot gives them, :meth:`SearchSpace.decode`)."""
    return paper_controller(layout=layout)


def paper_base(layout: str = "paper", robot: Robot | None = None) -> Controller:
    """The paper's schedule under a built-in layout, on the modes the candidates use.

    Parameters
    ----------
    layout : str, optional
        A built-in layout name (:data:`hybrid.guards.LAYOUTS`).
    robot : Robot, optional
        Tune on this robot: the modes, R_min and robot record are the robot's
        (:func:`hybrid.robot_modes.on_robot`; the name stays the paper's).  Default:
        the paper's modes (placeholder frequencies 10/30/50 Hz and R_min 30 mm).

    Raises
    ------
    ValueError
        For a robot without usable modes ``S+``, ``S-``, ``R``, naming its file and the mode.
    """
    base = _paper_base(check_choice("layout", layout, LAYOUT_NAMES))
    return base if robot is None else on_robot(base, robot)


@dataclass(frozen=True)
class Candidate:
    """The parameters of a controller in the search space, for reports and progress.

    Parameters
    ----------
    layout : str
        Name of a built-in layout (:data:`hybrid.guards.LAYOUTS`).
    schedule : PowerSchedule
        The threshold schedule.
    hysteresis : float
        Guard widening of the previous mode, rad, in [0, π/2).
    """

    layout: str
    schedule: PowerSchedule
    hysteresis: float = 0.0

    def __post_init__(self) -> None:
        check_choice("layout", self.layout, sorted(LAYOUTS))
        if not isinstance(self.schedule, PowerSchedule):
            raise TypeError(f"schedule must be a PowerSchedule, got {self.schedule!r}")
        if not (math.isfinite(self.hysteresis) and 0.0 <= self.hysteresis < math.pi / 2):
            raise ValueError(f"hysteresis must be in [0, pi/2) rad, got {self.hysteresis!r}")

    @classmethod
    def of(cls, controller: Controller) -> Candidate:
        """The parameters of ``controller`` (a power schedule under a built-in layout)."""
        schedule = controller.schedule
        if not isinstance(schedule, PowerSchedule):
            raise ValueError(f"controller {controller.name!r} has a {schedule.kind!r} schedule; "
                             "the search space holds power schedules")
        return cls(controller.layout.name, schedule, controller.hysteresis)

    def to_dict(self) -> dict[str, Any]:
        """Return the parameters: layout, far, near, knee, exponent, hysteresis."""
        s = self.schedule
        return {"layout": self.layout, "far": s.far, "near": s.near, "knee": s.knee,
                "exponent": s.exponent, "hysteresis": self.hysteresis}

    def describe(self) -> str:
        """The parameters in words, for a controller's description."""
        s = self.schedule
        return (f"layout {self.layout}, power schedule far={s.far:.4f} near={s.near:.4f} "
                f"knee={s.knee:.4f} exponent={s.exponent:.4f}, hysteresis "
                f"{self.hysteresis:.4f} rad")


@dataclass(frozen=True)
class SynthesisCandidate:
    """The parameters of a synthesis controller (:class:`SynthesisSpace`).

    Parameters
    ----------
    spread : float
        Heading uncertainty of the look-ahead, rad.
    hysteresis : float
        Q margin for keeping the previous mode, s.
    dwell : int
        Minimum samples in a mode.
    """

    spread: float
    hysteresis: float
    dwell: int
    layout: str = SYNTHESIS

    def to_dict(self) -> dict[str, Any]:
        """Return the parameters: layout, spread, hysteresis, dwell."""
        return {"layout": self.layout, "spread": self.spread, "hysteresis": self.hysteresis,
                "dwell": self.dwell}

    def describe(self) -> str:
        """The parameters in words, for a controller's description."""
        return (f"layout synthesis, heading spread {self.spread:.4f} rad, hysteresis "
                f"{self.hysteresis:.4f} s, dwell {self.dwell} samples")


def candidate_of(controller: Controller) -> Candidate | SynthesisCandidate:
    """The parameters of ``controller`` in its search space."""
    layout = controller.layout
    if isinstance(layout, SynthesisLayout):
        return SynthesisCandidate(layout.spread, layout.hysteresis, layout.dwell)
    return Candidate.of(controller)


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

    def initial_population(self, size: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """A Latin hypercube of ``size`` vectors, the paper's schedule under each layout first."""
        from scipy.stats import qmc

        lo, hi = np.array(self.bounds).T
        sample = qmc.LatinHypercube(d=6, seed=rng).random(size)
        pop = lo + sample * (hi - lo)
        pop[:, 5] = np.floor(sample[:, 5] * len(self.layouts)).clip(0, len(self.layouts) - 1)
        for i, name in enumerate(self.layouts[:size]):
            pop[i] = np.clip(self.encode(paper_controller(layout=name)), lo, hi)
        return np.asarray(pop)

    @property
    def bounds(self) -> list[tuple[float, float]]:
        """Bounds of the vector (far, near, knee, exponent, hysteresis, layout index)."""
        return [self.far, self.near, self.knee, self.exponent, self.hysteresis,
                (0.0, float(len(self.layouts) - 1))]

    @property
    def integrality(self) -> list[bool]:
        """Which vector entries are integers (the layout index)."""
        return [False] * 5 + [True]

    def decode(self, x: Sequence[float], *, name: str = "candidate",
               robot: Robot | None = None) -> Controller:
        """The controller of a parameter vector (values clipped into the bounds).

        Parameters
        ----------
        x : sequence of float
            (far, near, knee, exponent, hysteresis, layout index).
        name : str, optional
            Name of the controller.
        robot : Robot, optional
            Put the controller on this robot's modes ``S+``, ``S-``, ``R`` (frequency,
            u1, u2) and R_min, recording it (:func:`hybrid.robot_modes.on_robot`);
            default: the paper's modes.

        Raises
        ------
        ValueError
            For a bad vector, or a robot without usable modes (naming its file and the mode).
        """
        vec = check_vector("x", x, 6, "6 finite numbers")
        lo, hi = np.array(self.bounds).T
        vec = np.clip(vec, lo, hi)
        far, near, knee, exponent, hysteresis = (float(v) for v in vec[:5])
        base = _paper_base(self.layouts[round(float(vec[5]))])
        fields = {"schedule": PowerSchedule(far, near, knee, exponent),
                  "hysteresis": hysteresis, "name": name}
        return base.replace(**fields) if robot is None else on_robot(base, robot, **fields)

    def encode(self, controller: Controller) -> list[float]:
        """The parameter vector of a controller: a power schedule under one of :attr:`layouts`."""
        p = Candidate.of(controller).to_dict()
        if p["layout"] not in self.layouts:
            raise ValueError(f"controller layout must be one of {self.layouts}, got "
                             f"{p['layout']!r}")
        return [p["far"], p["near"], p["knee"], p["exponent"], p["hysteresis"],
                float(self.layouts.index(p["layout"]))]


@dataclass(frozen=True)
class SynthesisSpace:
    """Box bounds of the synthesis layout's parameters (:mod:`hybrid.synthesis`): its
    table stays the planner's; the search is over how the law uses it under noise.

    Parameters
    ----------
    spread : tuple of float
        Bounds of the look-ahead's heading uncertainty, rad.
    hysteresis : tuple of float
        Bounds of the Q margin, s.
    dwell : tuple of int
        Bounds of the minimum samples in a mode.
    """

    spread: tuple[float, float] = (0.0, 0.25)
    hysteresis: tuple[float, float] = (0.0, 0.03)
    dwell: tuple[int, int] = (0, 6)

    def __post_init__(self) -> None:
        for name, top in (("spread", math.pi / 2), ("hysteresis", 3600.0), ("dwell", 10_000)):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi <= top):
                raise ValueError(f"{name} bounds must satisfy 0 <= low <= high <= {top:g}, got "
                                 f"{(lo, hi)}")

    @property
    def layouts(self) -> tuple[str, ...]:
        """The one layout searched."""
        return (SYNTHESIS,)

    @property
    def bounds(self) -> list[tuple[float, float]]:
        """Bounds of the vector (spread, hysteresis, dwell)."""
        return [self.spread, self.hysteresis, (float(self.dwell[0]), float(self.dwell[1]))]

    @property
    def integrality(self) -> list[bool]:
        """Which vector entries are integers (the dwell)."""
        return [False, False, True]

    def initial_population(self, size: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """A Latin hypercube of ``size`` vectors, the untuned synthesis first."""
        from scipy.stats import qmc

        lo, hi = np.array(self.bounds).T
        sample = qmc.LatinHypercube(d=3, seed=rng).random(size)
        pop = lo + sample * (hi - lo)
        pop[:, 2] = np.floor(lo[2] + sample[:, 2] * (hi[2] - lo[2] + 1)).clip(lo[2], hi[2])
        pop[0] = lo
        return np.asarray(pop)

    def decode(self, x: Sequence[float], *, name: str = "candidate",
               robot: Robot | None = None) -> Controller:
        """The synthesis controller of a vector (spread, hysteresis, dwell), clipped into
        the bounds, on the paper's modes or on ``robot``'s (:func:`paper_base`)."""
        vec = np.clip(check_vector("x", x, 3, "3 finite numbers"), *np.array(self.bounds).T)
        base = paper_base(SYNTHESIS, robot)
        layout = base.layout
        assert isinstance(layout, SynthesisLayout)
        return base.replace(name=name, layout=layout.replace(
            spread=float(vec[0]), hysteresis=float(vec[1]), dwell=round(float(vec[2]))))

    def encode(self, controller: Controller) -> list[float]:
        """The vector of a synthesis controller."""
        layout = controller.layout
        if not isinstance(layout, SynthesisLayout):
            raise ValueError(f"controller layout must be synthesis, got {layout.name!r}")
        return [layout.spread, layout.hysteresis, float(layout.dwell)]


@dataclass(frozen=True)
class EvaluationSpec:
    """Everything a candidate's score depends on besides its controller.

    Campaign g = i·C + j is start i under noise condition j.

    Parameters
    ----------
    scenarios : tuple of Scenario
        Starts; all share the goal and the time limit.
    conditions : tuple of NoiseCondition
        Noise conditions (C of them), each replacing the robot's process noise.
    runs : int
        Runs per campaign (start × condition).
    seeds : tuple of int
        One integer seed per campaign (the same for every candidate: CRN).
    robot : Robot, optional
        The robot trained on (default: each candidate's nominal robot); the
        candidates are then on its modes (:meth:`SearchSpace.decode`).
    """

    scenarios: tuple[Scenario, ...]
    conditions: tuple[NoiseCondition, ...]
    runs: int
    seeds: tuple[int, ...]
    robot: Robot | None = None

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
        if any((s.goal, s.limit) != (first.goal, first.limit) for s in self.scenarios):
            raise ValueError("training scenarios must share the goal and time limit, got "
                             f"{[s.to_dict() for s in self.scenarios]}")
        if not self.conditions or len(self.seeds) != self.campaigns:
            raise ValueError(f"need one seed per (scenario, condition), got {len(self.seeds)} "
                             f"seeds for {len(self.scenarios)} scenarios x "
                             f"{len(self.conditions)} conditions")
        check_int("runs", self.runs, 1)
        if self.robot is not None and not isinstance(self.robot, Robot):
            raise TypeError(f"robot must be a Robot, got {type(self.robot).__name__}")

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
             conditions: Sequence[NoiseCondition] = PAPER_CONDITIONS,
             robot: Robot | None = None) -> EvaluationSpec:
        """Spec whose campaign g uses ``condition_seed(seed, role, g)``.

        ``runs`` is per campaign; the first scenario's campaigns get the seeds a
        one-scenario spec would.
        """
        scen = (scenarios,) if isinstance(scenarios, Scenario) else tuple(scenarios)
        n = len(scen) * len(conditions)
        return cls(scen, tuple(conditions), runs,
                   tuple(condition_seed(seed, role, g) for g in range(n)), robot)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"scenarios": [s.to_dict() for s in self.scenarios],
                "conditions": [c.to_dict() for c in self.conditions], "runs": self.runs,
                "seeds": list(self.seeds),
                "robot": None if self.robot is None else self.robot.record()}

    def campaign_conditions(self) -> list[NoiseCondition]:
        """The noise condition of every campaign, in campaign order."""
        return [c for _ in self.scenarios for c in self.conditions]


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
    """A controller's evaluation on an :class:`EvaluationSpec`.

    Attributes
    ----------
    controller : Controller
        The controller scored.
    rows : tuple of RateRow
        One per campaign (start i, condition j at i·C + j).
    objective : float
        J (lower is better).
    """

    controller: Controller
    rows: tuple[RateRow, ...]
    objective: float

    @property
    def candidate(self) -> Candidate | SynthesisCandidate:
        """The controller's parameters in the search space."""
        return candidate_of(self.controller)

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
                "mean_time": none_if_nan(self.mean_time),
                "mean_switches": none_if_nan(self.mean_switches),
                "rows": [r.to_dict() for r in self.rows]}


def evaluate_controller(controller: Controller, spec: EvaluationSpec) -> Score:
    """Score one controller: a pure function of (controller, spec).

    All campaigns (every start under every condition) run in one loop
    (:func:`campaign_rows`).

    Parameters
    ----------
    controller : Controller
        The controller (e.g. from :meth:`SearchSpace.decode`).
    spec : EvaluationSpec
        Scenarios, conditions, runs and seeds.
    """
    rows = campaign_rows(controller, spec, reuse_noise=True)
    j = objective_value([r.reached for r in rows], spec.runs, [r.mean_time for r in rows],
                        [r.mean_switches for r in rows], spec.scenario.limit)
    return Score(controller, rows, j)


def _jobs(controller: Controller, spec: EvaluationSpec) -> list[tuple[Robot, Campaign]]:
    """The (robot, campaign) of every campaign of ``spec``, in campaign order."""
    base = study_robot(controller, spec.robot)
    robots = {c: with_noise(base, c) for c in spec.conditions}
    return [(robots[c], Campaign(s.start, s.goal, runs=spec.runs, seed=seed, time_limit=s.limit))
            for (s, c), seed in zip(((s, c) for s in spec.scenarios for c in spec.conditions),
                                    spec.seeds, strict=True)]


#: The noise table of the spec being scored (one at a time, so memory stays bounded).
_NOISE_TABLES: dict[tuple[EvaluationSpec, float, float], np.ndarray] = {}


def _noise_of(spec: EvaluationSpec, controller: Controller) -> np.ndarray:
    """The noise table of a spec, memoised.  The process noise depends on the spec
    (starts, conditions, seeds, robot) and on the controller only through its sample
    time and R_min (the frame the noise is expressed in), so it is keyed by those."""
    key = (spec, controller.sample_time, controller.rmin_mm)
    if key not in _NOISE_TABLES:
        _NOISE_TABLES.clear()
        _NOISE_TABLES[key] = noise_table(controller, _jobs(controller, spec))
    return _NOISE_TABLES[key]


def campaign_rows(controller: Controller, spec: EvaluationSpec, *,
                  reuse_noise: bool = False) -> tuple[RateRow, ...]:
    """Reach rates of ``controller`` on every campaign of ``spec``, in one time loop.

    :func:`hybrid.simulate.simulate_batch` gives each campaign the result
    :func:`hybrid.simulate.simulate` would, run by run.

    Parameters
    ----------
    controller : Controller
        The controller.
    spec : EvaluationSpec
        Scenarios, conditions, runs, seeds and robot.
    reuse_noise : bool, optional
        Read the noise from a table memoised per spec (worth it when many controllers
        are scored on the same spec) instead of drawing it in the loop.
    """
    table = _noise_of(spec, controller) if reuse_noise else None
    results = simulate_batch(controller, _jobs(controller, spec), noise=table)
    return tuple(rate_row(r, c, s) for r, c, s in
                 zip(results, spec.campaign_conditions(), spec.seeds, strict=True))
