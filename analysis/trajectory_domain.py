"""Trajectory domains of a noise study (the grey regions of paper Figs. 8–9).

A domain is the union of the cells of a square grid visited by the recorded runs
that reach the goal (the first ``record_runs`` runs, poses every ``record_every``
steps), with the noise-free trajectory and a typical noisy one (the recorded reaching
run whose time to reach is closest to the median).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hybrid.checks import check_number
from hybrid.results import SimulationResult

if TYPE_CHECKING:
    from analysis.stability import NoiseCondition

__all__ = ["TrajectoryDomain", "trajectory_domain"]


@dataclass(frozen=True)
class TrajectoryDomain:
    """Region swept by the reaching runs, the nominal and a typical trajectory (Fig. 8).

    Attributes
    ----------
    condition : NoiseCondition
        Noise of the runs.
    origin : tuple of float
        World (x, y) of the lower-left corner of cell (0, 0), R_min units.
    cell : float
        Cell side, R_min units.
    occupied : numpy.ndarray of bool, (nx, ny)
        Cells visited by at least one recorded reaching run.
    nominal : numpy.ndarray, (T, 3)
        Noise-free trajectory, world frame.
    typical : numpy.ndarray, (T', 3)
        A typical noisy reaching trajectory (empty if no recorded run reached).
    recorded, recorded_reached : int
        Recorded runs and how many of them reached.
    """

    condition: NoiseCondition
    origin: tuple[float, float]
    cell: float
    occupied: NDArray[np.bool_]
    nominal: NDArray[np.float64]
    typical: NDArray[np.float64]
    recorded: int
    recorded_reached: int

    @property
    def area(self) -> float:
        """Area of the domain, R_min² units."""
        return float(self.occupied.sum()) * self.cell**2

    def to_dict(self) -> dict[str, Any]:
        """Every number of the figure panel: grid, occupied cells (i, j), both trajectories."""
        return {**self.condition.to_dict(), "origin": list(self.origin), "cell": self.cell,
                "shape": list(self.occupied.shape), "area": self.area,
                "occupied_cells": np.argwhere(self.occupied).tolist(), "recorded": self.recorded,
                "recorded_reached": self.recorded_reached,
                "nominal": np.round(self.nominal, 5).tolist(),
                "typical": np.round(self.typical, 5).tolist()}


def _finite_rows(traj: NDArray[np.float64]) -> NDArray[np.float64]:
    return traj[np.isfinite(traj).all(axis=-1)]


def trajectory_domain(result: SimulationResult, nominal: SimulationResult,
                      condition: NoiseCondition, *, cell: float = 0.1) -> TrajectoryDomain:
    """Build the trajectory domain of a recorded campaign (see the module docstring).

    Parameters
    ----------
    result : SimulationResult
        Noisy campaign with recorded trajectories.
    nominal : SimulationResult
        Noise-free run with a recorded trajectory.
    condition : NoiseCondition
        The noise of ``result``.
    cell : float, optional
        Cell side of the grid, R_min units, > 0.
    """
    check_number("cell", cell, (0.0, math.inf), low_open=True)
    if result.trajectory is None or nominal.trajectory is None:
        raise ValueError("result and nominal must carry recorded trajectories (record_runs > 0)")
    traj = result.trajectory
    recorded = traj.shape[0]
    hit = result.reached[:recorded]
    points = _finite_rows(traj[hit].reshape(-1, 3))
    nom = _finite_rows(nominal.trajectory[0])
    every = np.vstack([points[:, :2], nom[:, :2]])
    lo = np.floor(every.min(axis=0) / cell) * cell - cell
    hi = np.ceil(every.max(axis=0) / cell) * cell + cell
    shape = tuple(int(n) for n in np.round((hi - lo) / cell).astype(int))
    occupied = np.zeros(shape, dtype=bool)
    idx = np.floor((points[:, :2] - lo) / cell).astype(int)  # (0, 2) if no run reached
    occupied[idx[:, 0], idx[:, 1]] = True
    typical = np.zeros((0, 3))
    if hit.any():
        times = result.time_to_reach[:recorded][hit]
        pick = int(np.flatnonzero(hit)[np.argmin(np.abs(times - np.median(times)))])
        typical = _finite_rows(traj[pick])
    return TrajectoryDomain(condition, (float(lo[0]), float(lo[1])), float(cell), occupied,
                            nom, typical, int(recorded), int(hit.sum()))
