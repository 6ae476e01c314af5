"""Stability study of the closed loop under state noise (paper §IV-C, Figs. 8–9).

The paper evaluates its feedback law numerically: eq. (20) adds noise ε to x, y
and θ at every step, 5000 runs per noise type, and reports the rate of reaching
the target for Gaussian noise of amplitude 0.01–0.05 and uniform noise of
amplitude 0.01.  The paper does not state the start, the goal, the goal radius or
the time limit; this module fixes them in :class:`Scenario` and writes every
assumption into each result (:meth:`StabilityResult.assumptions`).  The trajectory
domains (the grey regions of Figs. 8–9) are built by :mod:`analysis.trajectory_domain`.

**The paper-like scenario** (:data:`PAPER_SCENARIO`).  Fig. 8 draws one start and
one goal; we take start (0, 0, π/6) and goal (10, 0) in R_min units (world frame,
heading 30° counter-clockwise, so the first motion is a right turn as in Fig. 8),
the controller's goal radius (0.25 R_min for the paper's controller), the
controller's sample time (1/15 s, zero-order hold), the Euler update of eq. (20),
and the time limit of :func:`hybrid.simulate.default_time_limit` for the paper's
modes, 4·(10/0.37 + 2π/0.37) ≈ 176 s, about six nominal travel times.

**Noise model.**  ``"gauss"``: ε = a·N(0, 1); ``"uniform"``: ε = a·U[-1, 1];
independent per component (x, y in R_min units, θ in rad), run and step.

**Confidence intervals** are 95 % Wilson score intervals of the binomial reach rate.

**Seeds.**  Condition i of a study with seed S uses the integer seed
:func:`condition_seed` (S, role, i); every controller studied with the same S sees
the same noise (common random numbers, see :func:`hybrid.simulate.simulate`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from analysis.parallel import Workers, check_workers, mapper
from analysis.trajectory_domain import TrajectoryDomain, trajectory_domain
from hybrid.checks import check_int, check_number, check_vector, none_if_nan
from hybrid.controller import Controller, paper_controller
from hybrid.loop import Mission
from hybrid.results import SimulationResult, wilson_interval
from hybrid.robot import Robot, check_noise, nominal_robot
from hybrid.simulate import Campaign, default_time_limit, simulate

__all__ = [
    "PAPER_CONDITIONS",
    "PAPER_SCENARIO",
    "NoiseCondition",
    "RateRow",
    "Scenario",
    "StabilityResult",
    "condition_seed",
    "rate_row",
    "run_condition",
    "run_stability",
]

_LOG = logging.getLogger(__name__)

#: Seed roles: tuning candidates see ``TRAIN`` seeds, final figures ``HELD_OUT`` ones.
TRAIN: Final = 0
HELD_OUT: Final = 1
STUDY: Final = 2


def condition_seed(seed: int, role: int, index: int) -> int:
    """Integer seed of condition ``index`` for a study seed and role (64-bit, deterministic).

    Parameters
    ----------
    seed : int
        Study seed, ≥ 0.
    role : int
        Seed set: 0 training, 1 held-out, 2 stability study, ≥ 3 free for other uses.
    index : int
        Condition index, ≥ 0.
    """
    for name, value in (("seed", seed), ("role", role), ("index", index)):
        check_int(name, value, 0)
    state = np.random.SeedSequence([int(seed), int(role), int(index)]).generate_state(2, np.uint32)
    return int(state[0]) << 32 | int(state[1])


@dataclass(frozen=True)
class Scenario:
    """Start, goal and time limit of a study (the goal radius is the controller's).

    Parameters
    ----------
    start : tuple of float
        ``(x, y, theta)``, world frame, R_min units, rad.
    goal : tuple of float
        ``(x, y)``, world frame, R_min units.
    time_limit : float, optional
        s; None: :func:`hybrid.simulate.default_time_limit` of the paper's controller.
    """

    start: tuple[float, float, float] = (0.0, 0.0, math.pi / 6)
    goal: tuple[float, float] = (10.0, 0.0)
    time_limit: float | None = None

    def __post_init__(self) -> None:
        start = tuple(float(v) for v in check_vector("start", self.start, 3, "(x, y, theta)"))
        goal = tuple(float(v) for v in check_vector("goal", self.goal, 2, "(x, y)"))
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "goal", goal)
        if self.time_limit is None:
            limit = default_time_limit(paper_controller(), start[:2], Mission(np.array([goal])))
        else:
            limit = check_number("time_limit", self.time_limit, (0.0, math.inf), low_open=True)
        object.__setattr__(self, "time_limit", limit)

    @property
    def limit(self) -> float:
        """The time limit, s (always set after construction)."""
        assert self.time_limit is not None
        return self.time_limit

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"start", "goal", "time_limit"}``."""
        return {"start": list(self.start), "goal": list(self.goal), "time_limit": self.limit}


#: The paper-like scenario of Fig. 8 (see the module docstring).
PAPER_SCENARIO: Final = Scenario()


@dataclass(frozen=True)
class NoiseCondition:
    """A noise type and amplitude of eq. (20).

    Parameters
    ----------
    noise : {"none", "gauss", "uniform"}
        ε = a·N(0, 1) or a·U[-1, 1] per component, run and step.
    amplitude : float
        a ≥ 0 (R_min units on x, y; rad on θ).
    """

    noise: str
    amplitude: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", check_noise(self.noise, self.amplitude))

    @property
    def label(self) -> str:
        """Short label, e.g. ``"gauss 0.03"``."""
        return f"{self.noise} {self.amplitude:g}"

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"noise", "amplitude"}``."""
        return {"noise": self.noise, "amplitude": self.amplitude}


#: The paper's noise levels: Gaussian 0.01–0.05, uniform 0.01.
PAPER_CONDITIONS: Final = (*(NoiseCondition("gauss", a) for a in (0.01, 0.02, 0.03, 0.04, 0.05)),
                           NoiseCondition("uniform", 0.01))


@dataclass(frozen=True)
class RateRow:
    """Reach statistics of one campaign.

    Attributes
    ----------
    noise, amplitude : str, float
        The noise condition.
    runs, reached : int
        Runs and runs that reached the goal.
    reach_rate : float
        reached / runs.
    ci : tuple of float
        95 % Wilson interval of the reach rate.
    mean_time : float
        Mean time to reach over the reaching runs, s (NaN if none).
    mean_switches : float
        Mean number of mode switches over the reaching runs (NaN if none).
    seed : int
        The campaign's seed.
    case : str
        Label of the case (e.g. a robustness case; the noise label by default).
    """

    noise: str
    amplitude: float
    runs: int
    reached: int
    reach_rate: float
    ci: tuple[float, float]
    mean_time: float
    mean_switches: float
    seed: int
    case: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (NaN → None)."""
        return {"case": self.case, "noise": self.noise, "amplitude": self.amplitude,
                "reach_rate": self.reach_rate, "ci": list(self.ci), "runs": self.runs,
                "reached": self.reached, "mean_time": none_if_nan(self.mean_time),
                "mean_switches": none_if_nan(self.mean_switches), "seed": self.seed}

    def summary(self) -> dict[str, Any]:
        """Rate, CI, runs, mean time and mean switches (NaN → None), for tables."""
        row = self.to_dict()
        return {k: row[k] for k in ("reach_rate", "ci", "runs", "mean_time", "mean_switches")}


def rate_row(result: SimulationResult, condition: NoiseCondition, seed: int,
             case: str = "") -> RateRow:
    """Summarise a :class:`hybrid.results.SimulationResult` as a :class:`RateRow`."""
    k = int(result.reached.sum())
    rate = k / result.runs
    lo, hi = wilson_interval(k, result.runs)
    # The Wilson bounds can miss 0 or 1 by one rounding error; keep low <= rate <= high.
    ci = (min(lo, rate), max(hi, rate))
    return RateRow(condition.noise, condition.amplitude, result.runs, k, rate, ci,
                   result.mean_time, result.mean_switches, seed, case or condition.label)


def study_robot(controller: Controller, robot: Robot | None) -> Robot:
    """The robot of a study: ``robot``, or the controller's nominal robot."""
    return nominal_robot(controller) if robot is None else robot


def with_noise(robot: Robot, condition: NoiseCondition) -> Robot:
    """``robot`` with the process noise of ``condition`` instead of its own."""
    return robot.replace(noise=condition.noise, amplitude=condition.amplitude)


def run_condition(controller: Controller, scenario: Scenario, condition: NoiseCondition,
                  runs: int, seed: int, *, robot: Robot | None = None, record_runs: int = 0,
                  record_every: int = 2) -> SimulationResult:
    """One Monte Carlo campaign of ``controller`` in ``scenario`` under ``condition``.

    Parameters
    ----------
    controller : Controller
        Law, sample time and goal radius.
    scenario : Scenario
        Start, goal and time limit.
    condition : NoiseCondition
        Process noise of eq. (20), replacing the robot's own.
    runs : int
        Number of runs.
    seed : int
        Integer seed of the noise.
    robot : Robot, optional
        The plant (default: the controller's nominal robot, see :func:`study_robot`).
    record_runs, record_every : int, optional
        Record the first ``record_runs`` trajectories every ``record_every`` steps.
    """
    campaign = Campaign(scenario.start, scenario.goal, runs=runs, seed=seed,
                        time_limit=scenario.limit, record_runs=record_runs,
                        record_every=record_every if record_runs else None)
    return simulate(controller, with_noise(study_robot(controller, robot), condition), campaign)


@dataclass(frozen=True)
class StabilityResult:
    """The reach rates of one controller over a list of noise conditions.

    Attributes
    ----------
    controller : str
        Controller name.
    controller_hash : str
        Its content hash.
    layout : str
        Its guard layout.
    goal_radius, sample_time : float
        R_min units, s.
    scenario : Scenario
        Start, goal and time limit.
    seed : int
        Study seed (condition seeds: :func:`condition_seed` (seed, role, i)).
    role : int
        Seed role (2 for the stability study, 1 for held-out evaluation).
    rows : tuple of RateRow
        One per condition, in order.
    domains : tuple of TrajectoryDomain
        Trajectory domains of the conditions that were recorded.
    schedule : dict
        The controller's threshold schedule (``to_dict``).
    robot : dict
        The plant: ``{"path", "content_hash", "name", "integrator", "latency_frames"}``
        (path None for a robot built in code, such as the nominal one).
    """

    controller: str
    controller_hash: str
    layout: str
    goal_radius: float
    sample_time: float
    scenario: Scenario
    seed: int
    role: int
    rows: tuple[RateRow, ...]
    domains: tuple[TrajectoryDomain, ...] = field(default=())
    schedule: Mapping[str, Any] = field(default_factory=dict)
    robot: Mapping[str, Any] = field(default_factory=dict)

    def assumptions(self) -> dict[str, Any]:
        """Every assumption of the study, in words and numbers."""
        return {
            **self.scenario.to_dict(),
            "integrator": self.robot.get("integrator", "euler"),
            "latency_frames": self.robot.get("latency_frames", 0),
            "goal_radius": self.goal_radius,
            "sample_time": self.sample_time,
            "noise_model": "additive per step on x, y (R_min units) and theta (rad), "
                           "independent per component/run/step: gauss = a*N(0,1), "
                           "uniform = a*U[-1,1] (paper eq. 20)",
            "reach": "distance to goal <= goal_radius at a sample before time_limit",
            "ci": "95% Wilson score interval",
            "seeds": f"condition i uses condition_seed({self.seed}, {self.role}, i)",
        }

    def to_dict(self, *, domains: bool = True) -> dict[str, Any]:
        """``{"layout", "rates", ...}`` with every number (domains optional)."""
        out: dict[str, Any] = {
            "layout": self.layout, "controller": self.controller,
            "controller_hash": self.controller_hash, "schedule": dict(self.schedule),
            "seed": self.seed, "robot": dict(self.robot), "assumptions": self.assumptions(),
            "rates": [r.to_dict() for r in self.rows]}
        if domains:
            out["domains"] = [d.to_dict() for d in self.domains]
        return out


def _condition_job(job: tuple[Controller, Robot | None, Scenario, NoiseCondition, int, int,
                              int, float]) -> tuple[RateRow, TrajectoryDomain | None]:
    ctrl, robot, scenario, condition, runs, seed, record, cell = job  # a pure worker
    result = run_condition(ctrl, scenario, condition, runs, seed, robot=robot, record_runs=record)
    row = rate_row(result, condition, seed)
    domain = None
    if record:
        nominal = run_condition(ctrl, scenario, NoiseCondition("none", 0.0), 1, seed,
                                robot=robot, record_runs=1, record_every=1)
        domain = trajectory_domain(result, nominal, condition, cell=cell)
    _LOG.info("%s %s: reach %.4f (%d runs)", ctrl.name, condition.label, row.reach_rate, runs)
    return row, domain


def run_stability(controller: Controller, *, robot: Robot | None = None,
                  scenario: Scenario = PAPER_SCENARIO,
                  conditions: Sequence[NoiseCondition] = PAPER_CONDITIONS, runs: int = 5000,
                  seed: int = 0, role: int = STUDY, record_runs: int = 0, cell: float = 0.1,
                  workers: Workers = 1) -> StabilityResult:
    """Reach rate of a controller against noise type and amplitude (paper §IV-C).

    Parameters
    ----------
    controller : Controller
        The controller (its goal radius is the reach radius).
    robot : Robot, optional
        The plant; each condition replaces its process noise (default: the
        controller's nominal robot).
    scenario : Scenario, optional
        Start, goal, time limit (default :data:`PAPER_SCENARIO`).
    conditions : sequence of NoiseCondition, optional
        Default :data:`PAPER_CONDITIONS`.
    runs : int, optional
        Runs per condition (paper: 5000).
    seed : int, optional
        Study seed (see :func:`condition_seed`).
    role : int, optional
        Seed role (2: stability study; the tuner uses 1 for held-out evaluation).
    record_runs : int, optional
        Record this many trajectories per condition and build trajectory domains.
    cell : float, optional
        Domain grid cell, R_min units.
    workers : int, Engine or Map, optional
        Processes, or where else to map the conditions (:data:`analysis.parallel.Workers`).

    Returns
    -------
    StabilityResult
    """
    check_int("runs", runs, 1)
    check_int("record_runs", record_runs, 0)
    check_workers(workers)
    if not conditions:
        raise ValueError("conditions must not be empty")
    jobs = [(controller, robot, scenario, c, runs, condition_seed(seed, role, i),
             min(record_runs, runs), cell) for i, c in enumerate(conditions)]
    with mapper(workers, size=len(jobs)) as pmap:
        out = pmap(_condition_job, jobs)
    plant = study_robot(controller, robot)
    return StabilityResult(
        controller.name, controller.content_hash, controller.layout.name, controller.goal_radius,
        controller.sample_time, scenario, seed, role, tuple(r for r, _ in out),
        tuple(d for _, d in out if d is not None), controller.schedule.to_dict(),
        {**plant.record(), "integrator": plant.integrator, "latency_frames": plant.latency_frames})
