"""Controllers compared on one robot, in physical units.

Two controllers may believe in different robots (another R_min, other speeds, other
drive frequencies): the paper's, and one tuned on an identified robot.  On the robot
that really is there, :func:`compare_on_robot` runs each from the same random starts to
the same goal, in millimetres and seconds, under the robot's own process noise, with
the same noise for the same run of the same start (common random numbers), and
reports reach rates with Wilson intervals and times to the goal.

The starts (seeded, a stream of their own): the goal at the origin, the start at a
distance uniform in ``distance_rmin`` times the robot's R_min, in a uniform direction,
with a uniform heading.  Each controller stops at its own goal radius (its file's);
both radii are reported, in mm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hybrid.checks import check_int, check_number
from hybrid.controller import Controller
from hybrid.results import wilson_interval
from hybrid.robot import Robot
from hybrid.simulate import Campaign, simulate_batch

__all__ = ["RobotComparison", "compare_on_robot", "random_starts_mm"]

#: Seed role of these starts and runs (apart from training and held-out tuning seeds).
ROLE = 11


def random_starts_mm(robot: Robot, starts: int, seed: int,
                     distance_rmin: tuple[float, float] = (1.5, 15.0)) -> NDArray[np.float64]:
    """``(starts, 3)`` start poses ``[x mm, y mm, theta rad]`` around a goal at the origin."""
    check_int("starts", starts, 1)
    lo, hi = (check_number("distance_rmin", d, (0.0, 1e4)) for d in distance_rmin)
    if not lo < hi:
        raise ValueError(f"distance_rmin must be (low, high) with low < high, got "
                         f"{distance_rmin!r}")
    rng = np.random.default_rng([seed, ROLE])
    d = rng.uniform(lo, hi, starts) * robot.rmin_mm
    bearing = rng.uniform(-math.pi, math.pi, starts)
    heading = rng.uniform(-math.pi, math.pi, starts)
    return np.column_stack([d * np.cos(bearing), d * np.sin(bearing), heading])


@dataclass(frozen=True)
class RobotComparison:
    """Reach and time of each controller on one robot (see the module docstring).

    Attributes
    ----------
    names : tuple of str
    robot : dict
        ``{"path", "content_hash", "name"}`` of the robot.
    starts_mm : ndarray, (S, 3)
    runs : int
        Runs per start and controller.
    reached : ndarray of bool, (C, S, runs)
    time_s : ndarray, (C, S, runs)
        Time to the goal, s (NaN where not reached).
    goal_radius_mm : tuple of float
        Each controller's goal radius, mm.
    time_limit_s : float
    seed : int
    """

    names: tuple[str, ...]
    robot: dict[str, Any]
    starts_mm: NDArray[np.float64]
    runs: int
    reached: NDArray[np.bool_]
    time_s: NDArray[np.float64]
    goal_radius_mm: tuple[float, ...]
    time_limit_s: float
    seed: int

    def rows(self) -> list[dict[str, Any]]:
        """Per controller: reach rate [95 % CI], mean and median time of reached runs."""
        out = []
        for c, name in enumerate(self.names):
            hits, n = int(self.reached[c].sum()), self.reached[c].size
            times = self.time_s[c][self.reached[c]]
            out.append({"name": name, "reach_rate": hits / n,
                        "reach_ci": list(wilson_interval(hits, n)), "runs": n,
                        "mean_time_s": float(times.mean()) if len(times) else math.nan,
                        "median_time_s": float(np.median(times)) if len(times) else math.nan,
                        "goal_radius_mm": self.goal_radius_mm[c]})
        return out

    def paired_time_ratio(self, a: int = 1, b: int = 0) -> float:
        """Mean over the runs both reach of ``time[a] / time[b]`` (same start, same noise)."""
        both = self.reached[a] & self.reached[b]
        if not both.any():
            return math.nan
        return float(np.mean(self.time_s[a][both] / self.time_s[b][both]))

    def to_dict(self) -> dict[str, Any]:
        """Plain data (every number needed to check the table)."""
        return {"robot": self.robot, "starts": len(self.starts_mm), "runs_per_start": self.runs,
                "time_limit_s": self.time_limit_s, "seed": self.seed, "rows": self.rows(),
                "paired_time_ratio": {f"{self.names[c]}/{self.names[0]}":
                                      self.paired_time_ratio(c, 0)
                                      for c in range(1, len(self.names))}}


def compare_on_robot(controllers: Sequence[tuple[str, Controller]], robot: Robot, *,
                     starts: int = 100, runs: int = 20, seed: int = 0,
                     time_limit_s: float = 180.0,
                     distance_rmin: tuple[float, float] = (1.5, 15.0)) -> RobotComparison:
    """Run each controller on ``robot`` from the same starts under the same noise.

    Parameters
    ----------
    controllers : sequence of (str, Controller)
        Names and controllers; each keeps its own R_min, modes and goal radius.
    robot : Robot
        The robot that is really there (its motions by frequency, noise, latency).
    starts : int, optional
        Random starts (see :func:`random_starts_mm`).
    runs : int, optional
        Noisy runs per start.
    seed : int, optional
        Seeds the starts and the noise.
    time_limit_s : float, optional
        The same for every controller, s.
    distance_rmin : (float, float), optional
        Range of start distances, in the robot's R_min.

    Returns
    -------
    RobotComparison
    """
    if not controllers:
        raise ValueError("controllers must not be empty")
    check_int("runs", runs, 1)
    check_number("time_limit_s", time_limit_s, (0.0, 1e5), low_open=True)
    poses = random_starts_mm(robot, starts, seed, distance_rmin)
    reached, times = [], []
    for _, ctrl in controllers:
        jobs = [(robot, Campaign(start=(p[0] / ctrl.rmin_mm, p[1] / ctrl.rmin_mm, p[2]),
                                 goal=(0.0, 0.0), runs=runs, seed=seed * 1_000_003 + i,
                                 time_limit=time_limit_s))
                for i, p in enumerate(poses)]
        results = simulate_batch(ctrl, jobs)
        reached.append([r.reached for r in results])
        times.append([r.time_to_reach for r in results])
    return RobotComparison(tuple(n for n, _ in controllers), robot.record(), poses, runs,
                           np.array(reached), np.array(times),
                           tuple(c.goal_radius * c.rmin_mm for _, c in controllers),
                           time_limit_s, seed)
