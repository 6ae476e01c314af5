"""The restricted problem: a fixed word, segment durations optimised (:func:`solve_word`).

Each winding of the required turn is a separate smooth problem; every one is solved
from several starting guesses (deterministic and seeded random), every result is
checked by exact integration, and the best shooting solution is polished with
tight IPOPT tolerances.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from analysis.ocp.nlp import NlpSolver, Transcription, _build, _initial_guess, _run
from analysis.ocp.problem import LETTERS, OcpProblem, Solution, _letters, _solution, format_word
from analysis.ocp.shooting import SHOOTING, Shooting
from hybrid.checks import check_choice, check_int
from hybrid.geometry import TWO_PI

__all__ = ["solve_word"]


def _turn_targets(problem: OcpProblem, n_arcs: int) -> list[float]:
    """Goal headings (unwrapped) for the windings that can be optimal."""
    if problem.beta is None:
        return [0.0]
    phi = problem.required_turn()
    if n_arcs == 0:
        return [problem.alpha] if min(phi, TWO_PI - phi) < 1e-12 else []
    return [problem.alpha - phi - TWO_PI * k for k in range(n_arcs)]


def _word_guesses(problem: OcpProblem, word: tuple[str, ...], turn: float | None, starts: int,
                  rng: np.random.Generator) -> list[NDArray[np.float64]]:
    """Starting guesses for the segment cost times of a word.

    Guess 0 splits the turn equally among the arcs, 1 and 2 give most of it to the
    first or the last arc, 3 makes the straights short; the rest are random.  With a
    free goal heading the total turn is unknown: the guesses spread it evenly over
    (0, 2π) (:func:`_free_turn`), so that every start covers its own part of the
    circle — random turns left whole windows uncovered and failed on feasible words.
    """
    arcs = [k for k, x in enumerate(word) if x == "R"]
    straights = [k for k, x in enumerate(word) if x != "R"]
    vel = problem.scaled_velocities()
    r_rate = abs(vel[2][1])
    speeds = np.array([abs(vel[LETTERS.index(word[k])][0]) for k in straights])
    scale = (problem.d + 1.0) / max(len(straights), 1)
    out = []
    for g in range(starts):
        tau = np.zeros(len(word))
        if arcs:
            total = (turn if turn is not None else _free_turn(g, starts)) / r_rate
            tau[arcs] = total * _arc_split(len(arcs), g, rng)
        if straights:
            lengths = (np.full(len(straights), 0.3) if g == 3 else
                       rng.uniform(0.0, problem.d + 2.0, len(straights)) if g > 3 else
                       np.full(len(straights), scale))
            tau[straights] = lengths / speeds
        out.append(tau)
    return out


def _free_turn(g: int, starts: int) -> float:
    """Total turn of guess ``g`` of ``starts`` for a free goal heading, rad: the centres
    of ``starts`` equal parts of (0, 2π)."""
    return TWO_PI * (g + 0.5) / starts


def _arc_split(n: int, g: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """Shares of the total turn given to each of ``n`` arcs by guess ``g``."""
    if n == 1:
        return np.ones(1)
    if g in (1, 2):
        share = np.full(n, 0.2 / (n - 1))
        share[0 if g == 1 else -1] = 0.8
        return share
    return np.full(n, 1.0 / n) if g in (0, 3) else rng.dirichlet(np.ones(n))


def solve_word(
    problem: OcpProblem,
    word: Sequence[str],
    *,
    transcription: Transcription = SHOOTING,
    starts: int = 3,
    seed: int | np.random.Generator = 0,
    guesses: Sequence[Sequence[float]] = (),
    solver: NlpSolver = "ipopt",
) -> Solution | None:
    """Restricted problem: optimise the segment durations of a fixed word.

    Parameters
    ----------
    problem : OcpProblem
        Start, goal and objective.
    word : sequence of str
        Mode letters, e.g. ``("R", "S+", "R")`` (or the string ``"RS+R"``).
    transcription : Shooting or Collocation, optional
        How the dynamics are transcribed.
    starts : int, optional
        Starting guesses per winding (the first two deterministic, the rest random).
    seed : int or numpy.random.Generator, optional
        Seed of the random guesses.
    guesses : sequence of sequence of float, optional
        Extra starting guesses: real segment durations in s.
    solver : {"ipopt", "sqpmethod"}, optional
        The NLP solver: IPOPT, or CasADi's SQP method with the qrqp active-set QP
        solver (an order of magnitude faster on these small problems, less robust
        from a poor guess; used by the enumeration).

    Raises
    ------
    ValueError
        On an unknown letter or solver, or a word with fewer segments than end
        constraints (3 with a prescribed heading, 2 without).

    Returns
    -------
    Solution or None
        The best solution over all starts and windings whose integrated end pose
        is within :data:`END_TOLERANCE` of the goal; ``None`` if no start succeeds.
    """
    letters = _letters(word)
    check_int("starts", starts, 0)
    needed = 2 if problem.free_heading else 3
    if len(letters) < needed:
        raise ValueError(f"word {format_word(letters)!r} has {len(letters)} segments but the goal "
                         f"sets {needed} end constraints; pad it (e.g. RS+R for S+): segments "
                         "may have zero length")
    rng = np.random.default_rng(seed)
    index = tuple(LETTERS.index(x) for x in letters)
    check_choice("solver", solver, ("ipopt", "sqpmethod"))
    nlp = _build(transcription, problem.scaled_velocities(), index, 0, problem.free_heading,
                 solver)
    one_hot = np.eye(3)[list(index)]
    extra = [np.array([float(t) * problem.cost_rate(x) for x, t in zip(letters, gs, strict=True)])
             for gs in guesses]
    best: Solution | None = None
    best_x = np.zeros(0)
    best_target = 0.0
    r_rate = abs(problem.scaled_velocities()[2][1])
    for target in _turn_targets(problem, letters.count("R")):
        turn = None if problem.free_heading else problem.alpha - target
        trials = _word_guesses(problem, letters, turn, starts, rng) + extra
        for tau0 in trials:
            if turn is not None and "R" in letters:
                tau0 = _rescale_arcs(tau0, letters, turn / r_rate)
            x = _run(nlp, _initial_guess(nlp, problem, transcription, tau0, one_hot),
                     problem, target)
            if x is None:
                continue
            sol = _solution(problem, letters, x[: len(letters)].tolist(), transcription.name)
            if sol.end_error <= transcription.tolerance and (best is None or sol.cost < best.cost):
                best, best_x, best_target = sol, x, target
    if best is not None and solver == "ipopt" and isinstance(transcription, Shooting):
        best = _polish(problem, letters, index, best, best_x, best_target, transcription)
    return best


def _polish(problem: OcpProblem, letters: tuple[str, ...], index: tuple[int, ...],
            sol: Solution, x: NDArray[np.float64], target: float,
            transcription: Transcription) -> Solution:
    """Re-solve from a solution with tight tolerances; keep the result if it is valid."""
    nlp = _build(transcription, problem.scaled_velocities(), index, 0, problem.free_heading,
                 "polish")
    polished_x = _run(nlp, x, problem, target)
    if polished_x is None:
        return sol
    polished = _solution(problem, letters, polished_x[: len(letters)].tolist(),
                         transcription.name)
    ok = (polished.end_error <= min(sol.end_error, transcription.tolerance) + 1e-15
          and polished.cost <= sol.cost + 1e-9 * max(1.0, sol.cost))
    return polished if ok else sol


def _rescale_arcs(tau: NDArray[np.float64], word: tuple[str, ...],
                  total: float) -> NDArray[np.float64]:
    """Scale the arc cost times of a guess so that they turn through the target."""
    arcs = np.array([x == "R" for x in word])
    out = np.array(tau, dtype=float)
    current = out[arcs].sum()
    out[arcs] = out[arcs] * (total / current) if current > 0 else total / arcs.sum()
    return out
