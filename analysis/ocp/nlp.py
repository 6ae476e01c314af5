"""The NLP shared by every solver: CasADi problem building, initial guess and solve.

:func:`_build` compiles (once per layout, cached) the NLP of a fixed word or of
the relaxed grid for any :data:`Transcription`; :func:`_initial_guess` makes a
consistent starting point and :func:`_run` solves it for one case (parameters
α, d and the goal heading), accepting only converged points.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from analysis.ocp.collocation import Collocation
from analysis.ocp.problem import LETTERS, OcpProblem
from analysis.ocp.shooting import Shooting
from hybrid.modes import propagate

__all__ = ["NlpSolver", "Transcription"]

_LOG = logging.getLogger(__name__)

#: The NLP solvers a restricted problem can use.
NlpSolver = Literal["ipopt", "sqpmethod"]

_IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.tol": 1e-10,
    "ipopt.constr_viol_tol": 1e-11,
    "ipopt.acceptable_tol": 1e-9,
    "ipopt.acceptable_constr_viol_tol": 1e-9,
    "ipopt.max_iter": 150,
}

_SQP_OPTIONS: dict[str, Any] = {
    "qpsol": "qrqp",
    "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                      "error_on_fail": False},
    "print_header": False,
    "print_iteration": False,
    "print_status": False,
    "print_time": False,
    "error_on_fail": False,
    "max_iter": 30,
    "convexify_strategy": "regularize",
    "tol_pr": 1e-11,
    "tol_du": 1e-7,
}

#: IPOPT for the final polish of a solution: where a segment length is at a tangency
#: (e.g. a straight of length 0 with the goal on a turning circle) the length error
#: is the square root of the constraint violation, so the violation must be ~1e-15.
_POLISH_OPTIONS: dict[str, Any] = {
    **_IPOPT_OPTIONS,
    "ipopt.tol": 1e-14,
    "ipopt.constr_viol_tol": 1e-15,
    "ipopt.max_iter": 100,
}

_SOLVER_OPTIONS = {"ipopt": _IPOPT_OPTIONS, "sqpmethod": _SQP_OPTIONS, "polish": _POLISH_OPTIONS}

#: Any transcription of the dynamics (:func:`_build` asks only for ``phase`` and
#: ``extra_guess``).
Transcription = Shooting | Collocation


@dataclass(frozen=True)
class _Nlp:
    """A compiled NLP with its variable layout."""

    solver: Any
    n_phases: int
    relaxed: bool
    n_dur: int
    lbg: NDArray[np.float64]
    ubg: NDArray[np.float64]
    lbx: NDArray[np.float64]
    ubx: NDArray[np.float64]


@functools.lru_cache(maxsize=256)
def _build(transcription: Transcription, velocities: tuple[tuple[float, float], ...],
           word: tuple[int, ...] | None, n_intervals: int, free_heading: bool,
           plugin: str = "ipopt") -> _Nlp:
    """Build the NLP once; parameters ``p = [α, d, θ_goal]`` change per case.

    Variable vector: durations (one per phase, or T for the relaxed grid), weights
    (relaxed only, 3 per interval), node states (3 per phase boundary), extra
    transcription variables.
    """
    relaxed = word is None
    n_phases = n_intervals if word is None else len(word)
    p = ca.SX.sym("p", 3)
    dur = ca.SX.sym("tau", 1 if relaxed else n_phases)
    weights = ca.SX.sym("w", 3 * n_phases if relaxed else 0)
    nodes = [ca.SX.sym(f"x{k}", 3) for k in range(n_phases + 1)]
    extra_vars: list[ca.SX] = []
    g: list[ca.SX] = [nodes[0] - ca.vertcat(0.0, 0.0, p[0])]
    lb: list[float] = [0.0] * 3
    for k in range(n_phases):
        if word is None:
            w = weights[3 * k: 3 * k + 3]
            u1: Any = sum(w[i] * velocities[i][0] for i in range(3))
            u2: Any = sum(w[i] * velocities[i][1] for i in range(3))
            h = dur[0] / n_phases
            g.append(ca.sum1(w) - 1.0)
            lb.append(0.0)
        else:
            u1, u2 = velocities[word[k]]
            h = dur[k]
        end, extra, eqs = transcription.phase(nodes[k], u1, u2, h)
        extra_vars.extend(extra)
        g.extend([eqs, nodes[k + 1] - end])
        lb.extend([0.0] * (eqs.numel() + 3))
    last = nodes[-1]
    g.append(ca.vertcat(last[0] - p[1], last[1]))
    lb.extend([0.0, 0.0])
    if not free_heading:
        g.append(last[2] - p[2])
        lb.append(0.0)
    x = ca.vertcat(dur, weights, *nodes, *extra_vars)
    objective = dur[0] if relaxed else ca.sum1(dur)
    solver = ca.nlpsol("ocp", "ipopt" if plugin == "polish" else plugin,
                       {"x": x, "f": objective, "g": ca.vertcat(*g), "p": p},
                       _SOLVER_OPTIONS[plugin])
    n_x = x.numel()
    lbx = np.full(n_x, -np.inf)
    ubx = np.full(n_x, np.inf)
    n_dur = dur.numel()
    lbx[:n_dur] = 1e-6 if relaxed else 0.0
    lbx[n_dur:n_dur + weights.numel()] = 0.0
    ubx[n_dur:n_dur + weights.numel()] = 1.0
    zeros = np.zeros(len(lb))
    return _Nlp(solver, n_phases, relaxed, n_dur, zeros, zeros, lbx, ubx)


def _initial_guess(nlp: _Nlp, problem: OcpProblem, transcription: Transcription,
                   tau: NDArray[np.float64], weights: NDArray[np.float64]) -> NDArray[np.float64]:
    """A consistent guess: node states obtained by integrating the guessed inputs."""
    vel = np.array(problem.scaled_velocities())
    n = nlp.n_phases
    h = np.full(n, tau[0] / n) if nlp.relaxed else tau
    x = problem.start()
    nodes = [x]
    extras: list[float] = []
    for k in range(n):
        u1, u2 = weights[k] @ vel
        extras.extend(transcription.extra_guess(x, float(u1), float(u2), float(h[k])))
        x = propagate(x, u1, u2, h[k])
        nodes.append(x)
    parts = [np.atleast_1d(tau), weights.ravel() if nlp.relaxed else np.zeros(0),
             np.concatenate(nodes), np.asarray(extras)]
    return np.concatenate(parts)


def _run(nlp: _Nlp, guess: NDArray[np.float64], problem: OcpProblem,
         target: float) -> NDArray[np.float64] | None:
    ubx = nlp.ubx.copy()
    # A guess longer than the default bound (a known path whose straights are long
    # because the heading lines are nearly parallel) widens it: the bound only keeps
    # the search away from absurd paths, it must not exclude a feasible guess.
    ubx[: nlp.n_dur] = max(_max_cost(problem), 2.0 * float(np.max(guess[: nlp.n_dur])))
    try:
        res = nlp.solver(x0=guess, p=(problem.alpha, problem.d, target), lbx=nlp.lbx, ubx=ubx,
                         lbg=nlp.lbg, ubg=nlp.ubg)
    except RuntimeError as exc:  # pragma: no cover - IPOPT internal failure
        _LOG.debug("IPOPT failed: %s", exc)
        return None
    stats = nlp.solver.stats()
    # The caller checks every returned point by exact integration, so a stop at
    # the limit of precision ("search direction too small") is acceptable too.
    if not stats.get("success", False) and stats.get("return_status") not in (
            "Solve_Succeeded", "Solved_To_Acceptable_Level",
            "Search_Direction_Becomes_Too_Small"):
        return None
    return np.asarray(res["x"]).ravel()


def _max_cost(problem: OcpProblem) -> float:
    slow = max(problem.cost_rate(x) / problem.modes[x].speed for x in LETTERS)
    return 4.0 * slow * (problem.d + 6.0 * math.pi + 4.0)
