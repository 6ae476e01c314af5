"""Robustness beyond the paper: model mismatch, camera latency and wind kicks.

Every case runs the controller in :data:`analysis.stability.PAPER_SCENARIO` under a
base noise (:data:`ROBUSTNESS_NOISE`, Gaussian 0.02) plus one perturbation:

* **Model mismatch** — the law is unchanged (it only sees the observation), the
  plant moves differently.  ``speed ×f``: every mode's u1 and u2 scaled by f (same
  turning radius, faster or slower robot).  ``R_min ×f``: the R mode's yaw rate
  divided by f, so the right arc's radius is f·R_min while the straight speeds are
  as modelled.  Implemented as a plant controller (:func:`mismatched_plant`) whose
  modes carry the true velocities, passed to :func:`hybrid.simulate.simulate`;
  the time limit stays the nominal one.
* **Camera latency** of L frames — the controller sees the pose of L samples ago
  (the start pose before the first L samples) and declares DONE on that delayed
  observation, as the bench would.  :func:`hybrid.simulate.simulate` has no delay
  hook, so :func:`analysis.batchsim.simulate_groups` runs the same sampled-data
  loop with a pose buffer and the same counter-based noise (with L = 0 it
  reproduces :func:`~hybrid.simulate.simulate` run by run; with L > 0 it shares
  the noise of the undelayed campaign).
* **Wind** — pose kicks (:class:`hybrid.simulate.Kick`) at fixed times, the same for
  every run (the paper's air blower, §V-C).

All cases of one study use the same noise seed (common random numbers across cases
and across controllers).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Final

from analysis.batchsim import NoiseGroup, simulate_groups
from analysis.parallel import check_workers, mapper
from analysis.stability import (
    PAPER_SCENARIO,
    NoiseCondition,
    RateRow,
    Scenario,
    condition_seed,
    rate_row,
)
from hybrid.controller import Controller, ModeSpec, controller_from_dict
from hybrid.geometry import check_finite
from hybrid.simulate import Kick, simulate

__all__ = [
    "ROBUSTNESS",
    "ROBUSTNESS_CASES",
    "ROBUSTNESS_NOISE",
    "RobustnessCase",
    "mismatched_plant",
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
        if self.kind not in _KINDS:
            raise ValueError(f"kind must be one of {_KINDS}, got {self.kind!r}")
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


def mismatched_plant(controller: Controller, *, speed: float = 1.0,
                     rmin: float = 1.0) -> Controller:
    """The controller with the plant's true mode velocities (the law is unchanged).

    Parameters
    ----------
    controller : Controller
        The nominal controller.
    speed : float, optional
        Factor on every mode's u1 and u2 (> 0).
    rmin : float, optional
        Factor on the turning radius of every turning mode: u2 divided by it (> 0).
    """
    for name, value in (("speed", speed), ("rmin", rmin)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    modes = {n: ModeSpec(n, m.u1 * speed, m.u2 * speed / rmin, m.frequency_hz)
             for n, m in controller.modes.items()}
    return controller.replace(modes=modes, name=f"{controller.name}-plant")


def run_case(controller: Controller, case: RobustnessCase, *, runs: int, seed: int,
             scenario: Scenario = PAPER_SCENARIO,
             noise: NoiseCondition = ROBUSTNESS_NOISE) -> RateRow:
    """Reach statistics of ``controller`` under one robustness case.

    Parameters
    ----------
    controller : Controller
        The nominal controller.
    case : RobustnessCase
        The perturbation.
    runs : int
        Runs.
    seed : int
        Integer noise seed (use the same for every case and controller: CRN).
    scenario : Scenario, optional
        Start, goal, integrator, time limit.
    noise : NoiseCondition, optional
        Base noise.
    """
    plant = controller
    if case.kind == "speed":
        plant = mismatched_plant(controller, speed=case.value)
    elif case.kind == "rmin":
        plant = mismatched_plant(controller, rmin=case.value)
    if case.kind == "latency":
        result = simulate_groups(plant, scenario.start, scenario.goal,
                                 [NoiseGroup(noise.noise, noise.amplitude, seed)], runs=runs,
                                 time_limit=scenario.limit, latency=int(case.value),
                                 integrator=scenario.integrator)[0]
    else:
        result = simulate(plant, scenario.start, scenario.goal, runs=runs,
                          noise=noise.noise, amplitude=noise.amplitude,  # type: ignore[arg-type]
                          seed=seed, integrator=scenario.integrator,  # type: ignore[arg-type]
                          time_limit=scenario.limit, kicks=case.kicks)
    return rate_row(result, noise, seed, case.name)


def _case_job(job: tuple[dict[str, Any], RobustnessCase, int, int, Scenario, NoiseCondition]
              ) -> RateRow:
    """Pure worker: (controller data, case, runs, seed, scenario, noise) -> RateRow."""
    data, case, runs, seed, scenario, noise = job
    row = run_case(controller_from_dict(data), case, runs=runs, seed=seed, scenario=scenario,
                   noise=noise)
    _LOG.info("%s %s: reach %.4f", data.get("name"), case.name, row.reach_rate)
    return row


def run_robustness(controllers: Sequence[Controller], *,
                   cases: Sequence[RobustnessCase] = ROBUSTNESS_CASES, runs: int = 2000,
                   seed: int = 0, scenario: Scenario = PAPER_SCENARIO,
                   noise: NoiseCondition = ROBUSTNESS_NOISE,
                   workers: int = 1) -> list[list[RateRow]]:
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
    workers : int, optional
        Processes.

    Returns
    -------
    list of list of RateRow
        ``rows[i][j]``: controller i, case j.
    """
    check_workers(workers)
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
    case_seed = condition_seed(seed, ROBUSTNESS, 0)
    jobs = [(c.to_dict(), case, runs, case_seed, scenario, noise)
            for c in controllers for case in cases]
    with mapper(min(workers, max(len(jobs), 1))) as pmap:
        flat = pmap(_case_job, jobs)
    n = len(cases)
    return [list(flat[i * n:(i + 1) * n]) for i in range(len(controllers))]
