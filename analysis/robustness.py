"""Robustness beyond the paper: model mismatch, actuation latency and wind kicks.

Every case runs the controller in :data:`analysis.stability.PAPER_SCENARIO` on a
perturbed *robot* (:class:`hybrid.robot.Robot`; the controller is unchanged, it only
sees the observation) under a base process noise (:data:`ROBUSTNESS_NOISE`,
Gaussian 0.02):

* **Model mismatch** — ``speed ×f``: every motion's u1 and u2 scaled by f (same
  turning radius, faster or slower robot).  ``R_min ×f``: every yaw rate divided by
  f, so the right arc's radius is f·R_min while the straight speeds are as modelled
  (:meth:`hybrid.robot.Robot.scaled`).  The time limit stays the nominal one.
* **Latency** of L samples — the robot executes the command chosen L samples
  earlier and stands still until its first command arrives (the robot's
  ``latency_frames``).
* **Wind** — pose kicks (:class:`hybrid.robot.Kick`) at fixed times, the same for
  every run (the paper's air blower, §V-C), as the robot's disturbance.

All cases of one study use the same noise seed (common random numbers across cases
and across controllers).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Final

from analysis.parallel import Workers, check_workers, mapper
from analysis.stability import (
    PAPER_SCENARIO,
    NoiseCondition,
    RateRow,
    Scenario,
    condition_seed,
    rate_row,
    run_condition,
    study_robot,
)
from hybrid.checks import check_choice, check_int
from hybrid.controller import Controller
from hybrid.geometry import check_finite
from hybrid.robot import Disturbance, Kick, Robot

__all__ = [
    "ROBUSTNESS",
    "ROBUSTNESS_CASES",
    "ROBUSTNESS_NOISE",
    "RobustnessCase",
    "case_robot",
    "run_case",
    "run_robustness",
]

_LOG = logging.getLogger(__name__)

#: Seed role of robustness studies (see :func:`analysis.stability.condition_seed`).
ROBUSTNESS: Final = 3

#: Base noise of every robustness case.
ROBUSTNESS_NOISE: Final = NoiseCondition("gauss", 0.02)

_KINDS: Final = ("nominal", "speed", "rmin", "latency", "wind")


@dataclass(frozen=True)
class RobustnessCase:
    """One perturbation of the nominal closed loop.

    Parameters
    ----------
    name : str
        Label, e.g. ``"speed x0.8"``.
    kind : {"nominal", "speed", "rmin", "latency", "wind"}
        What is perturbed.
    value : float, optional
        Scale factor (speed, rmin), frames of delay (latency); unused otherwise.
    kicks : tuple of Kick, optional
        Wind kicks (kind ``"wind"``).
    """

    name: str
    kind: str
    value: float = 1.0
    kicks: tuple[Kick, ...] = field(default=())

    def __post_init__(self) -> None:
        check_choice("kind", self.kind, _KINDS)
        value = float(check_finite("value", self.value))
        if self.kind in ("speed", "rmin") and value <= 0.0:
            raise ValueError(f"value (scale factor) must be > 0, got {self.value!r}")
        if self.kind == "latency" and (value < 0 or value != int(value)):
            raise ValueError(f"value (latency frames) must be an integer >= 0, got {self.value!r}")
        object.__setattr__(self, "value", value)
        object.__setattr__(self, "kicks", tuple(self.kicks))

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"name", "kind", "value", "kicks"}``."""
        return {"name": self.name, "kind": self.kind, "value": self.value,
                "kicks": [k.to_dict() for k in self.kicks]}


#: The default robustness cases (see the module docstring).
ROBUSTNESS_CASES: Final = (
    RobustnessCase("nominal", "nominal"),
    RobustnessCase("speed x0.8", "speed", 0.8),
    RobustnessCase("speed x1.2", "speed", 1.2),
    RobustnessCase("R_min x0.8", "rmin", 0.8),
    RobustnessCase("R_min x1.2", "rmin", 1.2),
    RobustnessCase("latency 1", "latency", 1),
    RobustnessCase("latency 2", "latency", 2),
    RobustnessCase("latency 3", "latency", 3),
    RobustnessCase("wind spin", "wind", kicks=(Kick(10.0, dtheta=-2.0),)),
    RobustnessCase("wind push", "wind", kicks=(Kick(10.0, dy=1.5),)),
    RobustnessCase("wind gusts", "wind", kicks=(Kick(8.0, dtheta=1.5),
                                                Kick(20.0, dx=-1.0, dy=-1.0))),
)


def case_robot(robot: Robot, case: RobustnessCase) -> Robot:
    """The robot of one case: ``robot`` perturbed as ``case`` says."""
    if case.kind == "speed":
        return robot.scaled(speed=case.value)
    if case.kind == "rmin":
        return robot.scaled(rmin=case.value)
    if case.kind == "latency":
        return robot.replace(latency_frames=int(case.value))
    if case.kind == "wind":
        return robot.replace(disturbance=Disturbance(kicks=case.kicks))
    return robot


def run_case(controller: Controller, case: RobustnessCase, *, runs: int, seed: int,
             scenario: Scenario = PAPER_SCENARIO, noise: NoiseCondition = ROBUSTNESS_NOISE,
             robot: Robot | None = None) -> RateRow:
    """Reach statistics of ``controller`` under one robustness case.

    Parameters
    ----------
    controller : Controller
        The controller.
    case : RobustnessCase
        The perturbation.
    runs : int
        Runs.
    seed : int
        Integer noise seed (use the same for every case and controller: CRN).
    scenario : Scenario, optional
        Start, goal, time limit.
    noise : NoiseCondition, optional
        Base process noise.
    robot : Robot, optional
        The unperturbed robot (default: the controller's nominal robot).
    """
    base = case_robot(study_robot(controller, robot), case)
    result = run_condition(controller, scenario, noise, runs, seed, robot=base)
    return rate_row(result, noise, seed, case.name)


def _case_job(job: tuple[Controller, Robot | None, RobustnessCase, int, int, Scenario,
                         NoiseCondition]) -> RateRow:
    """Pure worker: (controller, robot, case, runs, seed, scenario, noise) -> RateRow."""
    ctrl, robot, case, runs, seed, scenario, noise = job
    row = run_case(ctrl, case, runs=runs, seed=seed, scenario=scenario, noise=noise, robot=robot)
    _LOG.info("%s %s: reach %.4f", ctrl.name, case.name, row.reach_rate)
    return row


def run_robustness(controllers: Sequence[Controller], *,
                   cases: Sequence[RobustnessCase] = ROBUSTNESS_CASES, runs: int = 2000,
                   seed: int = 0, scenario: Scenario = PAPER_SCENARIO,
                   noise: NoiseCondition = ROBUSTNESS_NOISE, robot: Robot | None = None,
                   workers: Workers = 1) -> list[list[RateRow]]:
    """Every case for every controller, with common random numbers.

    Parameters
    ----------
    controllers : sequence of Controller
        The controllers to compare.
    cases : sequence of RobustnessCase, optional
        Default :data:`ROBUSTNESS_CASES`.
    runs : int, optional
        Runs per case.
    seed : int, optional
        Study seed; every case uses ``condition_seed(seed, ROBUSTNESS, 0)``.
    scenario, noise : optional
        Scenario and base noise.
    robot : Robot, optional
        The unperturbed robot (default: each controller's nominal robot).
    workers : int, Engine or Map, optional
        Processes, or where else to run (:data:`analysis.parallel.Workers`).

    Returns
    -------
    list of list of RateRow
        ``rows[i][j]``: controller i, case j.
    """
    check_workers(workers)
    check_int("runs", runs, 1)
    case_seed = condition_seed(seed, ROBUSTNESS, 0)
    jobs = [(c, robot, case, runs, case_seed, scenario, noise)
            for c in controllers for case in cases]
    with mapper(workers, size=len(jobs)) as pmap:
        flat = pmap(_case_job, jobs)
    n = len(cases)
    return [list(flat[i * n:(i + 1) * n]) for i in range(len(controllers))]
