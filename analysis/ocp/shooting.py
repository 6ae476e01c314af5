"""Multiple-shooting transcription: exact arcs between the shooting nodes.

Every phase (a segment of a word, or an interval of the relaxed grid) has a
constant input, so the closed-form arc of :func:`hybrid.modes.propagate`, written
in CasADi, integrates it without error.  :data:`SHOOTING` is the default
transcription of every solver.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from analysis.ocp.problem import END_TOLERANCE

__all__ = ["SHOOTING", "Shooting"]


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


@dataclass(frozen=True)
class Shooting:
    """Multiple shooting with exact arc integration between the nodes (see the module)."""

    name: str = "shooting"
    #: Accepted end-pose error of a solution integrated exactly.
    tolerance: float = END_TOLERANCE

    def phase(self, x: ca.SX, u1: Any, u2: Any, h: ca.SX) -> tuple[ca.SX, list[ca.SX], ca.SX]:
        """End state of a phase, extra variables (none) and extra equalities (none)."""
        return _arc(x, u1, u2, h), [], ca.SX(0, 1)

    def extra_guess(self, x0: NDArray[np.float64], u1: float, u2: float, h: float) -> list[float]:
        """Initial guess for the extra variables of one phase (none)."""
        return []


#: The default transcription of every solver.
SHOOTING = Shooting()
