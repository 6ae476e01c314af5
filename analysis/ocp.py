"""Numerical optimal mode sequences for the three-mode robot (CasADi / IPOPT, cvxpy / HiGHS).

The problem description (:class:`OcpProblem`: start, goal pose or free heading,
objective, mode set) is kept apart from its transcription (:class:`Shooting`,
exact arcs between multiple-shooting nodes, or :class:`Collocation`, Radau direct
collocation); every transcription solves the same problems and must agree.

Everything is in the normalised planning frame: the start is ``(0, 0, α)``, the
goal ``(d, 0, β)``, R_min = 1, headings in radians (world convention: y up,
counter-clockwise positive, so the R mode turns with negative yaw rate).

**Cost time.**  Both objectives are written as a minimum-time problem.  Mode ``i``
has cost rate ``c_i`` — its path speed ``|u1_i|`` for ``"length"``, 1 for
``"time"`` — and is driven with the *scaled* velocities ``u_i / c_i``; the cost
of a path is then its total scaled duration ("cost time" τ), and a segment of cost
time τ is driven for ``τ / c_i`` real seconds.  The convex combinations of the
scaled velocities are the relaxed (convexified) velocity set *per unit cost*.

**Heading.**  Only R changes the heading, and only clockwise, so a path whose arcs
turn through Φ in total ends at heading ``α - Φ``; reaching β needs
``Φ = mod(α - β, 2π) + 2πk``.  Each integer ``k`` (the winding) is a separate
smooth problem; the solvers enumerate the windings that can be optimal (an arc
of 2π or more contains a removable full loop, so Φ < 2π · number of arcs).

Solvers:

* :func:`solve_word` — the *restricted* problem: a fixed word, segment durations
  optimised from several starting guesses (deterministic and seeded random).
* :func:`solve_relaxed` — step (1) of the switched-system decomposition: the
  convexified problem on a uniform grid with free final time (multi-start).
* :func:`combinatorial_integral_approximation` — step (2): a MILP (cvxpy, HiGHS)
  that rounds the relaxed weights to one mode per interval with a minimum dwell
  time and a maximum number of switches.
* :func:`solve_unrestricted` — step (3) (switching times re-solved for the
  rounded word) together with an exact enumeration of all canonical words up to
  a number of segments (:func:`canonical_words`), and the bounds.

What the numbers prove (see :class:`UnrestrictedResult`): every sequence returned
is a feasible path, checked by integrating it with :func:`hybrid.modes.propagate`,
so its cost is an *upper bound* on the optimum.  The relaxed value is *not* a
certified lower bound: piecewise-constant weights on a grid are a subset of all
relaxed controls, and IPOPT returns local optima, so the computed relaxed value
is at least the true relaxed optimum, which (relaxation theorem) equals the
infimum over mode sequences.  A relaxed value *below* the best sequence therefore
signals a sequence that the enumeration missed; one above it is discretisation
and local optimality.  The only certified lower bound computed here is the
elementary one of :func:`elementary_lower_bound`.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from itertools import product
from typing import Any, Literal

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from hybrid.geometry import TWO_PI, check_finite, mod2pi
from hybrid.modes import PAPER_MODES, ModeSet, propagate

__all__ = [
    "Collocation",
    "OcpProblem",
    "RelaxedSolution",
    "Shooting",
    "Solution",
    "Transcription",
    "UnrestrictedResult",
    "canonical_words",
    "combinatorial_integral_approximation",
    "elementary_lower_bound",
    "enumerate_words",
    "format_word",
    "integrate_word",
    "solve_relaxed",
    "solve_unrestricted",
    "solve_word",
]

_LOG = logging.getLogger(__name__)

Objective = Literal["length", "time"]
NlpSolver = Literal["ipopt", "sqpmethod"]

#: Mode letters in the order of the relaxed weight columns.
LETTERS = ("S+", "S-", "R")

#: End-pose tolerance of an accepted solution (normalised lengths, rad).
END_TOLERANCE = 1e-7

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

# --------------------------------------------------------------------------- problem


@dataclass(frozen=True)
class OcpProblem:
    """A point-to-pose (or point-to-point) optimal control problem in the planning frame.

    Parameters
    ----------
    alpha : float
        Start heading in the planning frame, rad.
    d : float
        Normalised start–goal distance (goal at ``(d, 0)``), ≥ 0.
    beta : float or None, optional
        Goal heading, rad; ``None`` leaves it free.
    objective : {"length", "time"}, optional
        Path length (each mode's ``|u1|`` integrated, normalised) or time (s).
    modes : ModeSet, optional
        The three modes and their velocities.
    """

    alpha: float
    d: float
    beta: float | None = None
    objective: Objective = "length"
    modes: ModeSet = PAPER_MODES

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", float(check_finite("alpha", self.alpha)))
        d = float(check_finite("d", self.d))
        if d < 0.0:
            raise ValueError(f"d must be >= 0, got {self.d!r}")
        object.__setattr__(self, "d", d)
        if self.beta is not None:
            object.__setattr__(self, "beta", float(check_finite("beta", self.beta)))
        if self.objective not in ("length", "time"):
            raise ValueError(f"objective must be 'length' or 'time', got {self.objective!r}")
        if not isinstance(self.modes, ModeSet):
            raise TypeError(f"modes must be a ModeSet, got {self.modes!r}")

    @property
    def free_heading(self) -> bool:
        """Whether the goal heading is free."""
        return self.beta is None

    def cost_rate(self, letter: str) -> float:
        """Cost per second of a mode: its path speed (length) or 1 (time)."""
        return self.modes[letter].speed if self.objective == "length" else 1.0

    def scaled_velocities(self) -> tuple[tuple[float, float], ...]:
        """``(u1, u2) / cost rate`` of S+, S-, R (cost-time parametrisation)."""
        out = []
        for letter in LETTERS:
            mode, rate = self.modes[letter], self.cost_rate(letter)
            out.append((mode.u1 / rate, mode.u2 / rate))
        return tuple(out)

    def start(self) -> NDArray[np.float64]:
        """Start pose ``[0, 0, α]``."""
        return np.array([0.0, 0.0, self.alpha])

    def required_turn(self) -> float:
        """``mod(α - β, 2π)``, the least clockwise turn that reaches β, rad."""
        if self.beta is None:
            raise ValueError("the goal heading is free: no turn is required")
        return float(mod2pi(self.alpha - self.beta))

    def end_error(self, pose: NDArray[np.float64]) -> float:
        """Distance of a pose from the goal (position, and heading mod 2π if prescribed)."""
        err = math.hypot(pose[0] - self.d, pose[1])
        if self.beta is not None:
            dh = float(mod2pi(pose[2] - self.beta))
            err = max(err, min(dh, TWO_PI - dh))
        return err

    def to_dict(self) -> dict[str, Any]:
        """Return the fields (modes as ``{letter: [u1, u2]}``)."""
        return {
            "alpha": self.alpha,
            "beta": self.beta,
            "d": self.d,
            "objective": self.objective,
            "modes": {m.name: [m.u1, m.u2] for m in self.modes},
        }


def elementary_lower_bound(problem: OcpProblem) -> float:
    """A certified lower bound on the cost of every path.

    Any path covers at least the distance ``d`` at the fastest straight speed, and
    its arcs turn through at least ``mod(α - β, 2π)`` at the R mode's yaw rate;
    both happen while the cost accrues, so the cost is at least the larger of the
    two (length: normalised, time: s).
    """
    speed = max(problem.modes[x].speed / problem.cost_rate(x) for x in LETTERS)
    bound = problem.d / speed
    if problem.beta is not None:
        right = problem.modes["R"]
        bound = max(bound, problem.required_turn() / (abs(right.u2) / problem.cost_rate("R")))
    return bound


def canonical_words(max_segments: int, *, min_segments: int = 1) -> list[tuple[str, ...]]:
    """All words that can be optimal, up to ``max_segments`` letters.

    Repeated letters merge and two straights in a row (S+S-, S-S+) are dominated
    by one straight, so straights are separated by R: the words alternate R with
    an optional straight of either sign at each end.

    Parameters
    ----------
    max_segments : int
        Longest word, ≥ 1.
    min_segments : int, optional
        Shortest word.
    """
    if max_segments < 1 or min_segments < 1:
        raise ValueError(f"segment counts must be >= 1, got {min_segments!r}, {max_segments!r}")
    words: list[tuple[str, ...]] = []
    for n in range(min_segments, max_segments + 1):
        for first_is_r in (True, False):
            pattern = ["R" if (k % 2 == 0) == first_is_r else "S" for k in range(n)]
            n_s = pattern.count("S")
            for signs in product(("S+", "S-"), repeat=n_s):
                it = iter(signs)
                words.append(tuple(next(it) if p == "S" else "R" for p in pattern))
    return words


def format_word(word: Sequence[str]) -> str:
    """``("R", "S+", "R") -> "RS+R"``."""
    return "".join(word)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class Solution:
    """A mode sequence with its segment durations, checked by exact integration.

    Attributes
    ----------
    word : tuple of str
        Mode letters in driving order.
    durations : tuple of float
        Real durations of the segments, s.
    lengths : tuple of float
        Normalised path lengths of the segments.
    cost : float
        Objective value (normalised length, or s).
    end_error : float
        Distance of the integrated end pose from the goal (see
        :meth:`OcpProblem.end_error`).
    transcription : str
        Name of the transcription that produced it.
    """

    word: tuple[str, ...]
    durations: tuple[float, ...]
    lengths: tuple[float, ...]
    cost: float
    end_error: float
    transcription: str

    @property
    def name(self) -> str:
        """The word as a string, e.g. ``"S+RS-"``."""
        return format_word(self.word)

    def compact(self, tol: float = 1e-7) -> Solution:
        """The same path without segments shorter than ``tol`` (normalised), merged."""
        word: list[str] = []
        durs: list[float] = []
        lens: list[float] = []
        for letter, dur, length in zip(self.word, self.durations, self.lengths, strict=True):
            if length <= tol:
                continue
            if word and word[-1] == letter:
                durs[-1] += dur
                lens[-1] += length
            else:
                word.append(letter)
                durs.append(dur)
                lens.append(length)
        return Solution(tuple(word), tuple(durs), tuple(lens), self.cost, self.end_error,
                        self.transcription)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {
            "word": self.name,
            "durations": list(self.durations),
            "lengths": list(self.lengths),
            "cost": self.cost,
            "end_error": self.end_error,
            "transcription": self.transcription,
        }


def integrate_word(
    problem: OcpProblem, word: Sequence[str], durations: Sequence[float]
) -> NDArray[np.float64]:
    """End pose of a word driven from the start for real ``durations`` (s), exactly."""
    pose = problem.start()
    for letter, dur in zip(word, durations, strict=True):
        mode = problem.modes[letter]
        pose = propagate(pose, mode.u1, mode.u2, dur)
    return pose


def _solution(problem: OcpProblem, word: Sequence[str], tau: Sequence[float],
              transcription: str) -> Solution:
    tau = [max(float(t), 0.0) for t in tau]
    durations = tuple(t / problem.cost_rate(x) for x, t in zip(word, tau, strict=True))
    lengths = tuple(problem.modes[x].speed * t for x, t in zip(word, durations, strict=True))
    end = integrate_word(problem, word, durations)
    return Solution(tuple(word), durations, lengths, float(math.fsum(tau)),
                    problem.end_error(end), transcription)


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


# --------------------------------------------------------------------------- transcriptions


def _sinc_half(h: ca.SX) -> ca.SX:
    """sin(h)/h, smooth through h = 0."""
    small = ca.fabs(h) < 1e-4
    safe = ca.if_else(small, 1.0, h)
    return ca.if_else(small, 1.0 - h * h / 6.0 + h**4 / 120.0, ca.sin(safe) / safe)


def _arc(x: ca.SX, u1: Any, u2: Any, h: ca.SX) -> ca.SX:
    """Exact end state of a constant-input unicycle step (symbolic)."""
    if isinstance(u2, float) and u2 == 0.0:
        chord, half = u1 * h, 0.0
    else:
        half = 0.5 * u2 * h
        chord = u1 * h * _sinc_half(half)
    mean = x[2] + half
    return ca.vertcat(x[0] + chord * ca.cos(mean), x[1] + chord * ca.sin(mean), x[2] + 2 * half)


def _rhs(x: ca.SX, u1: Any, u2: Any) -> ca.SX:
    return ca.vertcat(u1 * ca.cos(x[2]), u1 * ca.sin(x[2]), u2)


@dataclass(frozen=True)
class Shooting:
    """Multiple shooting with exact arc integration between the nodes.

    Each phase (a segment of a word, or an interval of the relaxed grid) has a
    constant input, so the exact arc of :func:`hybrid.modes.propagate` (written in
    CasADi) integrates it without error.
    """

    name: str = "shooting"
    #: Accepted end-pose error of a solution integrated exactly.
    tolerance: float = END_TOLERANCE

    def phase(self, x: ca.SX, u1: Any, u2: Any, h: ca.SX) -> tuple[ca.SX, list[ca.SX], ca.SX]:
        """End state of a phase, extra variables (none) and extra equalities (none)."""
        return _arc(x, u1, u2, h), [], ca.SX(0, 1)

    def extra_guess(self, x0: NDArray[np.float64], u1: float, u2: float, h: float) -> list[float]:
        """Initial guess for the extra variables of one phase (none)."""
        return []


@dataclass(frozen=True)
class Collocation:
    """Direct collocation: Radau IIA polynomials on ``intervals`` sub-intervals per phase.

    Parameters
    ----------
    intervals : int
        Sub-intervals per phase.
    degree : int
        Collocation points per sub-interval (Radau; order 2·degree - 1).
    """

    intervals: int = 6
    degree: int = 3
    name: str = "collocation"
    #: Accepted end-pose error: the collocation polynomial is not the exact arc.
    tolerance: float = 1e-4

    def __post_init__(self) -> None:
        if self.intervals < 1 or self.degree < 1:
            raise ValueError(f"intervals and degree must be >= 1, got {self.intervals}, "
                             f"{self.degree}")

    def _coefficients(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return _radau_coefficients(self.degree)

    def phase(self, x: ca.SX, u1: Any, u2: Any, h: ca.SX) -> tuple[ca.SX, list[ca.SX], ca.SX]:
        """End state, collocation state variables and collocation equations of a phase."""
        C, D = self._coefficients()
        dt = h / self.intervals
        extra: list[ca.SX] = []
        eqs: list[ca.SX] = []
        xk = x
        for _ in range(self.intervals):
            pts = [ca.SX.sym("xc", 3) for _ in range(self.degree)]
            extra.extend(pts)
            nodes = [xk, *pts]
            for j in range(1, self.degree + 1):
                slope = sum(C[r, j] * nodes[r] for r in range(self.degree + 1))
                eqs.append(slope - dt * _rhs(nodes[j], u1, u2))
            xk = sum(D[r] * nodes[r] for r in range(self.degree + 1))
        return xk, extra, ca.vertcat(*eqs)

    def extra_guess(self, x0: NDArray[np.float64], u1: float, u2: float, h: float) -> list[float]:
        """Exact states at the collocation points, as the initial guess."""
        tau = np.array(ca.collocation_points(self.degree, "radau"))
        dt = h / self.intervals
        out: list[float] = []
        xk = np.asarray(x0, dtype=float)
        for _ in range(self.intervals):
            for c in tau:
                out.extend(propagate(xk, u1, u2, c * dt).tolist())
            xk = propagate(xk, u1, u2, dt)
        return out


@functools.lru_cache(maxsize=8)
def _radau_coefficients(degree: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Derivative matrix C[r, j] (of basis r at point j) and end weights D of Radau IIA."""
    tau = np.append(0.0, ca.collocation_points(degree, "radau"))
    C = np.zeros((degree + 1, degree + 1))
    D = np.zeros(degree + 1)
    for r in range(degree + 1):
        basis = np.poly1d([1.0])
        for s in range(degree + 1):
            if s != r:
                basis *= np.poly1d([1.0, -tau[s]]) / (tau[r] - tau[s])
        D[r] = basis(1.0)
        deriv = np.polyder(basis)
        for j in range(degree + 1):
            C[r, j] = deriv(tau[j])
    return C, D


Transcription = Shooting | Collocation

SHOOTING = Shooting()


# --------------------------------------------------------------------------- NLP builder


@dataclass(frozen=True)
class _Nlp:
    """A compiled NLP with its variable layout."""

    solver: Any
    n_phases: int
    relaxed: bool
    n_extra: tuple[int, ...]
    n_x: int
    n_g: int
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
    n_extra = []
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
        n_extra.append(3 * len(extra))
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
    return _Nlp(solver, n_phases, relaxed, tuple(n_extra), n_x, len(lb), n_dur, zeros, zeros,
                lbx, ubx)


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
    ubx[: nlp.n_dur] = _max_cost(problem)
    guess = np.minimum(guess, ubx)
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


def _turn_targets(problem: OcpProblem, n_arcs: int) -> list[float]:
    """Goal headings (unwrapped) for the windings that can be optimal."""
    if problem.beta is None:
        return [0.0]
    phi = problem.required_turn()
    if n_arcs == 0:
        return [problem.alpha] if min(phi, TWO_PI - phi) < 1e-12 else []
    return [problem.alpha - phi - TWO_PI * k for k in range(n_arcs)]


# --------------------------------------------------------------------------- restricted


def _word_guesses(problem: OcpProblem, word: tuple[str, ...], turn: float | None, starts: int,
                  rng: np.random.Generator) -> list[NDArray[np.float64]]:
    """Starting guesses for the segment cost times of a word.

    Guess 0 splits the turn equally among the arcs, 1 and 2 give most of it to the
    first or the last arc, 3 makes the straights short; the rest are random.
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
            total = (turn if turn is not None else rng.uniform(0.0, TWO_PI)) / r_rate
            tau[arcs] = total * _arc_split(len(arcs), g, rng)
        if straights:
            lengths = (np.full(len(straights), 0.3) if g == 3 else
                       rng.uniform(0.0, problem.d + 2.0, len(straights)) if g > 3 else
                       np.full(len(straights), scale))
            tau[straights] = lengths / speeds
        out.append(tau)
    return out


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
    if starts < 0:
        raise ValueError(f"starts must be >= 0, got {starts!r}")
    needed = 2 if problem.free_heading else 3
    if len(letters) < needed:
        raise ValueError(f"word {format_word(letters)!r} has {len(letters)} segments but the goal "
                         f"sets {needed} end constraints; pad it (e.g. RS+R for S+): segments "
                         "may have zero length")
    rng = np.random.default_rng(seed)
    index = tuple(LETTERS.index(x) for x in letters)
    if solver not in ("ipopt", "sqpmethod"):
        raise ValueError(f"solver must be 'ipopt' or 'sqpmethod', got {solver!r}")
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


def _letters(word: Sequence[str] | str) -> tuple[str, ...]:
    if isinstance(word, str):
        found: list[str] = []
        rest = word
        while rest:
            match = next((m for m in LETTERS if rest.startswith(m)), None)
            if match is None:
                raise ValueError(f"word must be made of S+, S-, R; got {word!r}")
            found.append(match)
            rest = rest[len(match):]
        return tuple(found)
    letters = tuple(word)
    if not letters or any(x not in LETTERS for x in letters):
        raise ValueError(f"word must be a non-empty sequence of S+, S-, R; got {word!r}")
    return letters


# --------------------------------------------------------------------------- relaxed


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
    if intervals < 2:
        raise ValueError(f"intervals must be >= 2, got {intervals!r}")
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


# --------------------------------------------------------------------------- CIA (MILP)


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
    if min_dwell < 1 or max_switches < 0:
        raise ValueError(f"min_dwell must be >= 1 and max_switches >= 0, got {min_dwell}, "
                         f"{max_switches}")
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


# --------------------------------------------------------------------------- unrestricted


@dataclass(frozen=True)
class UnrestrictedResult:
    """The unrestricted (free mode sequence) problem: bounds and the best sequence.

    Attributes
    ----------
    best : Solution or None
        The best feasible mode sequence found (enumeration or CIA re-solve).
    upper_bound : float
        Its cost: an upper bound on the optimum (it is a checked feasible path).
    relaxed : RelaxedSolution or None
        The relaxed grid optimum (step 1).
    relaxed_value : float
        Its value (see the module notes: not certified; ≥ the true relaxed optimum
        up to local optimality).
    gap : float
        ``upper_bound - relaxed_value``.
    certified_lower_bound : float
        :func:`elementary_lower_bound`.
    cia : Solution or None
        The CIA word after re-solving its switching times (step 3).
    enumerated : Solution or None
        The best word of the exhaustive enumeration.
    words_tried : int
        Number of words enumerated.
    """

    best: Solution | None
    upper_bound: float
    relaxed: RelaxedSolution | None
    relaxed_value: float
    gap: float
    certified_lower_bound: float
    cia: Solution | None
    enumerated: Solution | None
    words_tried: int
    word_costs: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (weights of the relaxed solution left out)."""
        return {
            "best": None if self.best is None else self.best.to_dict(),
            "upper_bound": self.upper_bound,
            "relaxed_value": self.relaxed_value,
            "gap": self.gap,
            "certified_lower_bound": self.certified_lower_bound,
            "cia": None if self.cia is None else self.cia.to_dict(),
            "enumerated": None if self.enumerated is None else self.enumerated.to_dict(),
            "words_tried": self.words_tried,
            "word_costs": dict(self.word_costs),
        }


def enumerate_words(
    problem: OcpProblem, *, max_segments: int = 4, starts: int = 4, seed: int = 0,
    transcription: Transcription = SHOOTING, solver: NlpSolver = "sqpmethod",
) -> tuple[Solution | None, dict[str, float]]:
    """Solve every canonical word up to ``max_segments`` as a restricted problem.

    Words with fewer segments than end constraints are skipped: they are the
    longer words with zero-length segments.  Each word is solved with ``solver``
    from ``starts`` guesses per winding; the cheapest word is then re-solved with
    IPOPT from its own solution (a polish; kept if it is not worse).

    Returns
    -------
    (Solution or None, dict)
        The cheapest solution, and the cost of every word (inf when no start
        reached the goal).
    """
    n_constraints = 2 if problem.free_heading else 3
    best: Solution | None = None
    costs: dict[str, float] = {}
    for k, word in enumerate(canonical_words(max_segments, min_segments=n_constraints)):
        sol = solve_word(problem, word, starts=starts, seed=seed + k, transcription=transcription,
                         solver=solver)
        costs[format_word(word)] = math.inf if sol is None else sol.cost
        if sol is not None and (best is None or sol.cost < best.cost):
            best = sol
    if best is not None and solver != "ipopt":
        polished = solve_word(problem, best.word, starts=0, guesses=[best.durations],
                              transcription=transcription)
        if polished is not None and polished.cost <= best.cost + 1e-12 * max(1.0, best.cost):
            best = polished
    return best, costs


def solve_unrestricted(
    problem: OcpProblem,
    *,
    intervals: int = 20,
    max_segments: int = 4,
    relaxed_starts: int = 1,
    word_starts: int = 4,
    min_dwell: int = 2,
    max_switches: int = 4,
    seed: int = 0,
) -> UnrestrictedResult:
    """The free-mode-sequence problem: relaxed OCP, CIA, re-solve, and enumeration.

    Parameters
    ----------
    problem : OcpProblem
        Start, goal and objective.
    intervals : int, optional
        Grid intervals of the relaxed problem.
    max_segments : int, optional
        Longest word of the enumeration.
    relaxed_starts, word_starts : int, optional
        Cold starts of the relaxed problem and of each enumerated word.
    min_dwell, max_switches : int, optional
        Constraints of the CIA MILP (dwell in grid intervals).
    seed : int, optional
        Seed of every random starting guess.
    """
    enumerated, costs = enumerate_words(problem, max_segments=max_segments, starts=word_starts,
                                        seed=seed)
    warm = [enumerated] if enumerated is not None else []
    relaxed = solve_relaxed(problem, intervals=intervals, starts=relaxed_starts, seed=seed,
                            warm=warm)
    cia = None
    if relaxed is not None:
        choice = combinatorial_integral_approximation(
            relaxed.weights, relaxed.interval, min_dwell=min_dwell, max_switches=max_switches)
        word, durations = _runs(choice, relaxed.interval, problem)
        if len(word) >= (2 if problem.free_heading else 3):
            cia = solve_word(problem, word, starts=1, seed=seed, guesses=[durations])
    candidates = [s for s in (enumerated, cia) if s is not None]
    best = min(candidates, key=lambda s: s.cost) if candidates else None
    upper = math.inf if best is None else best.cost
    rv = math.nan if relaxed is None else relaxed.value
    return UnrestrictedResult(
        best=None if best is None else best.compact(),
        upper_bound=upper,
        relaxed=relaxed,
        relaxed_value=rv,
        gap=upper - rv,
        certified_lower_bound=elementary_lower_bound(problem),
        cia=cia,
        enumerated=enumerated,
        words_tried=len(costs),
        word_costs=costs,
    )
