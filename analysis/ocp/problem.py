"""The optimal control problem, its word data and its checked solutions.

:class:`OcpProblem` describes a point-to-pose (or point-to-point) problem in the
normalised planning frame — start heading, distance, goal heading or free heading,
objective and mode set — independently of how it is transcribed.  Beside it live
the mode letters and their parsing (:data:`LETTERS`, :func:`format_word`), the
certified :func:`elementary_lower_bound`, and :class:`Solution`, a mode sequence
with its segment durations, checked by exact integration (:func:`integrate_word`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from hybrid.checks import check_choice
from hybrid.geometry import TWO_PI, check_finite, mod2pi
from hybrid.modes import PAPER_MODES, ModeSet, propagate

__all__ = [
    "END_TOLERANCE",
    "LETTERS",
    "Objective",
    "OcpProblem",
    "Solution",
    "elementary_lower_bound",
    "format_word",
    "integrate_word",
]

Objective = Literal["length", "time"]

#: Mode letters in the order of the relaxed weight columns.
LETTERS = ("S+", "S-", "R")

#: End-pose tolerance of an accepted solution (normalised lengths, rad).
END_TOLERANCE = 1e-7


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
        check_choice("objective", self.objective, ("length", "time"))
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


def format_word(word: Sequence[str]) -> str:
    """``("R", "S+", "R") -> "RS+R"``."""
    return "".join(word)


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
