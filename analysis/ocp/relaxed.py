"""The relaxed (convexified) problem and its MILP rounding (steps 1 and 2).

:func:`solve_relaxed` solves the convexified problem — convex weights of the
three modes on a uniform grid, free final time — from several starts;
:func:`combinatorial_integral_approximation` rounds its weights to one mode per
interval (a MILP in cvxpy, solved by HiGHS) under a minimum dwell time and a
maximum number of switches.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from analysis.ocp.nlp import Transcription, _build, _initial_guess, _run
from analysis.ocp.problem import LETTERS, OcpProblem, Solution, integrate_word
from analysis.ocp.shooting import SHOOTING
from hybrid.checks import check_int
from hybrid.geometry import TWO_PI, check_finite

__all__ = ["RelaxedSolution", "combinatorial_integral_approximation", "solve_relaxed"]


@dataclass(frozen=True)
class RelaxedSolution:
    """Optimum of the convexified problem on a uniform grid (step 1).

    Attributes
    ----------
    value : float
        Objective value (cost time T of the grid).
    weights : numpy.ndarray, shape (N, 3)
        Convex weights of S+, S-, R on each interval.
    interval : float
        Cost time of one interval, T / N.
    chattering : float
        Largest weight that R and S- share on one interval (min of the two);
        large values mean on-the-spot turning with no net travel.
    transcription : str
        Name of the transcription.
    """

    value: float
    weights: NDArray[np.float64]
    interval: float
    chattering: float
    transcription: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {
            "value": self.value,
            "weights": self.weights.tolist(),
            "interval": self.interval,
            "chattering": self.chattering,
            "transcription": self.transcription,
        }


def solve_relaxed(
    problem: OcpProblem,
    *,
    intervals: int = 24,
    transcription: Transcription = SHOOTING,
    starts: int = 3,
    seed: int | np.random.Generator = 0,
    warm: Sequence[Solution] = (),
) -> RelaxedSolution | None:
    """Step (1): the convexified problem on a uniform grid, free final time, multi-start.

    Parameters
    ----------
    problem : OcpProblem
        Start, goal and objective.
    intervals : int, optional
        Number of grid intervals N (weights are constant on each).
    transcription : Shooting or Collocation, optional
        How the dynamics are transcribed.
    starts : int, optional
        Cold starts per winding: uniform weights, then seeded random weights.
    seed : int or numpy.random.Generator, optional
        Seed of the random starts.
    warm : sequence of Solution, optional
        Mode sequences sampled onto the grid as additional starts.

    Returns
    -------
    RelaxedSolution or None
        The best local optimum found (see the module notes on what it bounds).
    """
    check_int("intervals", intervals, 2)
    rng = np.random.default_rng(seed)
    nlp = _build(transcription, problem.scaled_velocities(), None, intervals,
                 problem.free_heading)
    starts_w: list[tuple[float, NDArray[np.float64]]] = []
    for g in range(starts):
        w = np.full((intervals, 3), 1.0 / 3.0) if g == 0 else rng.dirichlet(np.ones(3), intervals)
        starts_w.append(((problem.d + math.pi) * (1.0 + g), w))
    targets = [0.0] if problem.free_heading else [
        problem.alpha - problem.required_turn() - TWO_PI * k for k in range(2)]
    jobs = [(target, total, w) for target in targets for total, w in starts_w]
    for sol in warm:
        total, w = _sample_onto_grid(problem, sol, intervals)
        jobs.append((_winding_of(problem, sol, targets), total, w))
    best: RelaxedSolution | None = None
    for target, total, w in jobs:
        x = _run(nlp, _initial_guess(nlp, problem, transcription, np.array([total]), w),
                 problem, target)
        if x is None:
            continue
        weights = np.clip(x[1:1 + 3 * intervals].reshape(intervals, 3), 0.0, 1.0)
        value = float(x[0])
        if best is None or value < best.value:
            share = np.minimum(weights[:, 1], weights[:, 2])
            best = RelaxedSolution(value, weights, value / intervals, float(share.max()),
                                   transcription.name)
    return best


def _winding_of(problem: OcpProblem, sol: Solution, targets: list[float]) -> float:
    """The goal-heading target (of ``targets``) closest to where ``sol`` ends."""
    end = integrate_word(problem, sol.word, sol.durations)[2]
    return min(targets, key=lambda t: abs(t - end))


def _sample_onto_grid(problem: OcpProblem, sol: Solution,
                      intervals: int) -> tuple[float, NDArray[np.float64]]:
    """Weights of a mode sequence averaged over a uniform grid of its cost time."""
    tau = np.array([d * problem.cost_rate(x) for x, d in zip(sol.word, sol.durations,
                                                                strict=True)])
    total = max(float(tau.sum()), 1e-3)
    edges = np.concatenate([[0.0], np.cumsum(tau)])
    grid = np.linspace(0.0, total, intervals + 1)
    w = np.zeros((intervals, 3))
    for k in range(intervals):
        for j, letter in enumerate(sol.word):
            overlap = min(grid[k + 1], edges[j + 1]) - max(grid[k], edges[j])
            if overlap > 0:
                w[k, LETTERS.index(letter)] += overlap
    w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    return total, w


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C-level writes to stdout (the MILP solver's banner); libraries do not print."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


@functools.lru_cache(maxsize=16)
def _cia_problem(intervals: int, min_dwell: int, max_switches: int) -> tuple[Any, Any, Any]:
    import cvxpy as cp

    target = cp.Parameter((intervals, 3))  # relaxed weights times the interval length
    b = cp.Variable((intervals, 3), boolean=True)
    eta = cp.Variable(nonneg=True)
    switch = cp.Variable((intervals - 1, 3), nonneg=True)
    lower = np.tril(np.ones((intervals, intervals)))
    dt = cp.Parameter(nonneg=True)
    cons = [cp.sum(b, axis=1) == 1,
            cp.abs(lower @ target - dt * (lower @ b)) <= eta,
            switch >= b[1:] - b[:-1], switch >= b[:-1] - b[1:],
            cp.sum(switch) <= 2 * max_switches]
    for k in range(1, intervals):
        for j in range(1, min(min_dwell, intervals - k)):
            # switching into a mode at interval k keeps it for min_dwell intervals
            cons.append(b[k] - b[k - 1] <= b[k + j])
    problem = cp.Problem(cp.Minimize(eta), cons)
    return problem, (target, dt), b


def combinatorial_integral_approximation(
    weights: NDArray[np.float64], interval: float, *, min_dwell: int = 2, max_switches: int = 4
) -> NDArray[np.int64]:
    """Step (2): one mode per interval, closest in integral to the relaxed weights.

    Minimises max over modes and intervals of ``|Σ_{j≤k} (w_j - b_j)| · Δτ`` (the
    combinatorial integral approximation) as a MILP (cvxpy, HiGHS), subject to
    at most ``max_switches`` mode changes and a minimum dwell of ``min_dwell``
    intervals after every change.

    Parameters
    ----------
    weights : numpy.ndarray, shape (N, 3)
        Relaxed weights of S+, S-, R per interval.
    interval : float
        Cost time of one interval, > 0.
    min_dwell : int, optional
        Minimum number of intervals a mode is kept after a switch, ≥ 1.
    max_switches : int, optional
        Maximum number of switches, ≥ 0.

    Returns
    -------
    numpy.ndarray of int, shape (N,)
        Column index (into S+, S-, R) of the mode chosen on each interval.
    """
    import cvxpy as cp

    w = check_finite("weights", weights)
    if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 2:
        raise ValueError(f"weights must have shape (N >= 2, 3), got {w.shape}")
    check_int("min_dwell", min_dwell, 1)
    check_int("max_switches", max_switches, 0)
    problem, (target, dt), b = _cia_problem(w.shape[0], min_dwell, max_switches)
    target.value = w * float(interval)
    dt.value = float(interval)
    with np.errstate(invalid="ignore"), _quiet_stdout():
        problem.solve(solver=cp.HIGHS, verbose=False, output_flag=False)
    if b.value is None:
        raise RuntimeError(f"the CIA MILP failed: {problem.status}")
    return np.argmax(b.value, axis=1).astype(np.int64)


def _runs(choice: NDArray[np.int64], interval: float,
          problem: OcpProblem) -> tuple[tuple[str, ...], list[float]]:
    """Word and real durations of the runs of an interval-wise mode choice."""
    word: list[str] = []
    tau: list[float] = []
    for c in choice:
        letter = LETTERS[int(c)]
        if word and word[-1] == letter:
            tau[-1] += interval
        else:
            word.append(letter)
            tau.append(interval)
    return tuple(word), [t / problem.cost_rate(x) for x, t in zip(word, tau, strict=True)]
