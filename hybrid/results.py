"""The outcome of a Monte Carlo campaign: per-run results, the reach rate and its interval.

:class:`SimulationResult` holds what every run of a campaign did (reached or not, when,
how far it drove, how often it switched, where it stopped, optionally its trajectory)
and the campaign's configuration; :func:`wilson_interval` is the 95 % interval of the
reach rate.  :meth:`SimulationResult.to_evidence` turns a campaign into an evidence
record for a controller file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from hybrid.checks import none_if_nan

__all__ = ["SimulationResult", "wilson_interval"]

#: Two-sided 95 % standard normal quantile.
Z95: Final = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % for the default z).

    Parameters
    ----------
    successes, n : int
        Number of successes and of trials (n ≥ 1).
    z : float, optional
        Normal quantile.
    """
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need n >= 1 and 0 <= successes <= n, got {successes!r}, {n!r}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At p = 0 or 1 the bound is exactly 0 or 1 (rounding would leave 1 - 1e-16).
    lo = 0.0 if successes == 0 else max(0.0, min(p, centre - half))
    hi = 1.0 if successes == n else min(1.0, max(p, centre + half))
    return lo, hi


@dataclass(frozen=True)
class SimulationResult:
    """Outcome of a Monte Carlo campaign (N runs).

    Attributes
    ----------
    reached : numpy.ndarray of bool, (N,)
        Whether each run reached the final goal within the time limit.
    time_to_reach : numpy.ndarray, (N,)
        Time of the sample at which DONE was selected, s (NaN if not reached).
    path_length : numpy.ndarray, (N,)
        Distance travelled until reaching or the time limit, R_min units (noise included).
    switches : numpy.ndarray of int, (N,)
        Changes between actuated modes (the final switch to DONE not counted).
    waypoints_reached : numpy.ndarray of int, (N,)
        Goals reached, including the final one.
    final_pose : numpy.ndarray, (N, 3)
        Pose when the run stopped, world frame.
    steps : int
        Time steps simulated.
    config : dict
        Everything needed to reproduce the run (controller hash, start, goals,
        noise, amplitude, seed, integrator, dt, time limit, disturbances).
    trajectory : numpy.ndarray or None, (R, T, 3)
        Poses of the first R runs every ``record_every`` steps (NaN after a run stops).
    trajectory_time : numpy.ndarray or None, (T,)
        Sample times of ``trajectory``, s.
    trajectory_modes : numpy.ndarray or None, (R, T)
        Mode names in force at those samples ("" after a run stops).
    """

    reached: NDArray[np.bool_]
    time_to_reach: NDArray[np.float64]
    path_length: NDArray[np.float64]
    switches: NDArray[np.int64]
    waypoints_reached: NDArray[np.int64]
    final_pose: NDArray[np.float64]
    steps: int
    config: dict[str, Any]
    trajectory: NDArray[np.float64] | None = None
    trajectory_time: NDArray[np.float64] | None = None
    trajectory_modes: NDArray[np.str_] | None = None

    @property
    def runs(self) -> int:
        """Number of runs N."""
        return int(self.reached.size)

    @property
    def reach_rate(self) -> float:
        """Fraction of runs that reached the goal."""
        return float(self.reached.mean())

    @property
    def reach_rate_ci(self) -> tuple[float, float]:
        """95 % Wilson interval of the reach rate."""
        return wilson_interval(int(self.reached.sum()), self.runs)

    @property
    def mean_time(self) -> float:
        """Mean time to reach over the runs that reach, s (NaN if none)."""
        return float(np.mean(self.time_to_reach[self.reached])) if self.reached.any() else math.nan

    @property
    def mean_switches(self) -> float:
        """Mean number of mode switches over the runs that reach (NaN if none)."""
        return float(np.mean(self.switches[self.reached])) if self.reached.any() else math.nan

    def to_evidence(self, source: str = "hybrid.simulate") -> dict[str, Any]:
        """An evidence record for a controller file: the reach rate, its 95 % CI, the
        number of runs and every condition of the campaign."""
        cfg = self.config
        conditions: dict[str, Any] = {
            "noise": cfg["noise"], "amplitude": cfg["amplitude"], "integrator": cfg["integrator"],
            "dt": cfg["dt"], "time_limit": cfg["time_limit"], "goal_radius": cfg["goal_radius"],
            "start": cfg["start"], **_goal_conditions(cfg["goals"]),
            "kicks": len(cfg["kicks"]), "drift": cfg["drift"], "layout": cfg["layout"],
            "latency": cfg["latency"],
        }
        if cfg["seed"] is not None:
            conditions["seed"] = cfg["seed"]
        return {"metric": "reach_rate", "value": self.reach_rate,
                "ci": list(self.reach_rate_ci), "runs": self.runs, "source": source,
                "conditions": conditions}

    def to_dict(self, per_run: bool = False) -> dict[str, Any]:
        """Summary (and, if ``per_run``, the per-run arrays) as JSON-ready data (NaN → None)."""
        out: dict[str, Any] = {
            "runs": self.runs,
            "reach_rate": self.reach_rate,
            "reach_rate_ci": list(self.reach_rate_ci),
            "mean_time": none_if_nan(self.mean_time),
            "mean_switches": none_if_nan(self.mean_switches),
            "mean_path_length": none_if_nan(
                float(np.mean(self.path_length[self.reached])) if self.reached.any() else math.nan),
            "steps": self.steps,
            **self.config,
        }
        if per_run:
            out["per_run"] = {
                "reached": self.reached.tolist(),
                "time_to_reach": [none_if_nan(x) for x in self.time_to_reach.tolist()],
                "path_length": self.path_length.tolist(),
                "switches": self.switches.tolist(),
                "waypoints_reached": self.waypoints_reached.tolist(),
            }
        return out


def _goal_conditions(goals: list[list[float]] | str) -> dict[str, Any]:
    """The goal and the number of waypoints of a campaign's config ("per run": one goal
    per run, no waypoints)."""
    if isinstance(goals, str):
        return {"goal": goals, "waypoints": 0}
    return {"goal": goals[-1], "waypoints": len(goals) - 1}
