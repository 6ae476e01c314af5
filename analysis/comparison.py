"""Held-out comparison of controllers: noise study, robustness cases, quadrant starts.

:func:`compare` runs every controller on the same held-out seeds (common random
numbers), disjoint from the tuner's training seeds: the noise study of
:func:`analysis.stability.run_stability` (seed role :data:`analysis.stability.HELD_OUT`),
the robustness cases of :func:`analysis.robustness.run_robustness`, and one row per
quadrant start (:data:`analysis.tuning_space.QUADRANT_SCENARIOS`, under the
robustness noise, seed role :data:`QUADRANT_ROLE`).  The result, :class:`Comparison`,
renders the before/after table (:meth:`Comparison.to_markdown`); its figure is
:func:`analysis.study_figures.plot_before_after`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Final

from analysis.parallel import Workers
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
    NoiseCondition,
    RateRow,
    Scenario,
    StabilityResult,
    run_stability,
)
from analysis.tuning_space import (
    QUADRANT_SCENARIOS,
    EvaluationSpec,
    campaign_rows,
    objective_value,
)
from hybrid.controller import Controller
from hybrid.robot import Robot

__all__ = ["QUADRANT_ROLE", "Comparison", "compare"]

#: Seed role of the held-out quadrant rows (see :func:`analysis.stability.condition_seed`).
QUADRANT_ROLE: Final = 4


@dataclass(frozen=True)
class Comparison:
    """Several controllers (e.g. the paper's and the tuned one) on held-out seeds.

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
        noise = [f"{r.noise} {r.amplitude:g}" for r in self.stability[0].rows]
        quadrants = [self.quadrant_label(j) for j in range(len(self.quadrant_scenarios))]
        groups = (("noise", noise, [s.rows for s in self.stability]),
                  ("robustness", [c.name for c in self.cases], self.robustness),
                  ("quadrant", quadrants, self.quadrants))
        return [{"case": label, "group": group,
                 **{n: rows[j].summary() for n, rows in zip(self.names, per, strict=True)}}
                for group, labels, per in groups for j, label in enumerate(labels)]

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


def compare(controllers: Sequence[tuple[str, Controller]], *, runs: int = 1000,
            robustness_runs: int = 1000, seed: int = 0,
            cases: Sequence[RobustnessCase] = ROBUSTNESS_CASES,
            scenario: Scenario = PAPER_SCENARIO,
            conditions: Sequence[NoiseCondition] = PAPER_CONDITIONS,
            quadrants: Sequence[Scenario] = QUADRANT_SCENARIOS, robot: Robot | None = None,
            workers: Workers = 1) -> Comparison:
    """Held-out noise study, robustness cases and quadrant starts of several controllers.

    Every controller sees the same seeds.

    Parameters
    ----------
    controllers : sequence of (str, Controller)
        Labelled controllers.
    runs, robustness_runs : int, optional
        Runs per noise condition; per robustness case and per quadrant start.
    seed : int, optional
        Held-out seed (noise study: role :data:`analysis.stability.HELD_OUT`;
        robustness and quadrant starts: their own roles).
    cases, scenario, conditions : optional
        Robustness cases, scenario, noise conditions.
    quadrants : sequence of Scenario, optional
        Extra starts, each run under the robustness noise (default
        :data:`analysis.tuning_space.QUADRANT_SCENARIOS`; empty for none).
    robot : Robot, optional
        The robot every controller is compared on (default: each one's nominal robot).
    workers : int, Engine or Map, optional
        Processes, or where else to run (:data:`analysis.parallel.Workers`).
    """
    start = time.perf_counter()
    studies = tuple(run_stability(c, robot=robot, scenario=scenario, conditions=conditions,
                                  runs=runs, seed=seed, role=HELD_OUT, workers=workers)
                    for _, c in controllers)
    robust = run_robustness([c for _, c in controllers], cases=cases, runs=robustness_runs,
                            seed=seed, scenario=scenario, robot=robot, workers=workers)
    quad = tuple(_quadrant_rows(c, tuple(quadrants), robustness_runs, seed, robot)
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
                   seed: int, robot: Robot | None) -> tuple[RateRow, ...]:
    """Reach rates of ``ctrl`` from each start under the robustness noise (one time loop).

    Start j uses seed ``condition_seed(seed, QUADRANT_ROLE, j)``; the starts must share
    goal and time limit (checked by :class:`EvaluationSpec`).
    """
    if not scenarios:
        return ()
    spec = EvaluationSpec.make(seed, runs=runs, role=QUADRANT_ROLE, scenarios=scenarios,
                               conditions=(ROBUSTNESS_NOISE,), robot=robot)
    return campaign_rows(ctrl, spec)
