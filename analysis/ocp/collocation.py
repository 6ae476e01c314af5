"""Direct-collocation transcription: Radau IIA polynomials on each phase.

:class:`Collocation` replaces the exact arc of :class:`analysis.ocp.shooting.Shooting`
by collocation states and equations; it solves the same problems, less exactly
(its end-pose tolerance is looser), and serves as an independent check.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from hybrid.checks import check_int
from hybrid.modes import propagate

__all__ = ["Collocation"]


def _rhs(x: ca.SX, u1: Any, u2: Any) -> ca.SX:
    return ca.vertcat(u1 * ca.cos(x[2]), u1 * ca.sin(x[2]), u2)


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
        check_int("intervals", self.intervals, 1)
        check_int("degree", self.degree, 1)

    def phase(self, x: ca.SX, u1: Any, u2: Any, h: ca.SX) -> tuple[ca.SX, list[ca.SX], ca.SX]:
        """End state, collocation state variables and collocation equations of a phase."""
        C, D = _radau_coefficients(self.degree)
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
            xk = ca.SX(sum(D[r] * nodes[r] for r in range(self.degree + 1)))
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
