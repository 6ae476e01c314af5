"""The words that only the time objective needs: S-RS+R, RS+RS- and free-heading S-RS+RS-.

With the paper's speeds the straights and the arc are not driven equally fast
(S+ and R at 0.37, S- at 0.41 R_min/s), and the maximum principle in time (full
argument: docs/optimality.md, "The time objective") admits, beside the shortest-path
family timed at each mode's speed, the extremals with |λ| = 1/v(S+): an S+ straight
along ψ between two arcs, and S- straights only at the ends, on the headings
θ − ψ = ±(π − δ) where

    cos δ = v(S+) / v(S-)          (δ = 25.5° for the paper's speeds).

Each arc next to such an S- turns exactly π − δ, which pins the geometry:

* **S-RS+R** (prescribed heading): the S- runs on the start heading α, so
  ψ = α − π + δ; the last arc turns mod(ψ − β, 2π); the two straights solve a 2 × 2
  linear system (determinant sin δ, never singular).
* **RS+RS-** (prescribed heading): the S- runs on the goal heading β, so
  ψ = β + π − δ; the first arc turns mod(α − ψ, 2π); again a 2 × 2 system.
* **S-RS+RS-** (free heading): ψ from the start heading as in S-RS+R, both arcs turn
  π − δ, and transversality (λ_θ = 0 at the end) fixes the length of the last S- to
  ``(1/v(S-) + 1/v(R)) v(S+) / sin δ`` R_min (4.42 for the paper's speeds); the other
  two straights solve a 2 × 2 system.

A word is returned where its straights come out non-negative and its free arc stays
in the heading window of the extremal (at most π − δ): outside it the path still
reaches the goal but is not a candidate (the same word has a faster path).  The derivation assumes
v(S+) = v(R) < v(S-), as in the paper; for other speeds these paths still reach the
goal but the family is not shown complete (:func:`cusp_angle` returns None when
v(S+) ≥ v(S-) and the words are left out).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hybrid.geometry import mod2pi
from hybrid.modes import ModeSet
from hybrid.words import _ZERO_STRAIGHT, WordBatch, _batch

__all__ = ["cusp_angle", "time_word_lengths"]


def cusp_angle(modes: ModeSet) -> float | None:
    """δ = arccos(v(S+) / v(S-)), rad, or None when S- is not the faster straight."""
    forward, backward = modes["S+"].speed, modes["S-"].speed
    return math.acos(forward / backward) if forward < backward else None


def _unit(h: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return np.cos(h), np.sin(h)


def _arc(h: NDArray[np.float64], phi: NDArray[np.float64] | float
         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Displacement of a clockwise unit arc of ``phi`` rad from heading ``h``."""
    end = h - phi
    return np.sin(h) - np.sin(end), np.cos(end) - np.cos(h)


def _straights(p: tuple[NDArray[np.float64], NDArray[np.float64]],
               q: tuple[NDArray[np.float64], NDArray[np.float64]],
               rx: NDArray[np.float64], ry: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``x, y`` with ``x p + y q = r`` (2-D, by cross products)."""
    det = p[0] * q[1] - p[1] * q[0]
    return (rx * q[1] - ry * q[0]) / det, (p[0] * ry - p[1] * rx) / det


def _fits(*straights: NDArray[np.float64]) -> NDArray[np.bool_]:
    out = np.ones(np.shape(straights[0]), dtype=bool)
    for s in straights:
        out &= s >= -_ZERO_STRAIGHT
    return out


def _masked(word: str, fits: NDArray[np.bool_], *segments: NDArray[np.float64]) -> WordBatch:
    return _batch(word, *(np.where(fits, np.abs(s), np.nan) for s in segments))


def _s_minus_r_s_plus_r(alpha: NDArray[np.float64], beta: NDArray[np.float64],
                        d: NDArray[np.float64], delta: float) -> WordBatch:
    psi = alpha - math.pi + delta
    last = mod2pi(psi - beta)
    a1x, a1y = _arc(alpha, math.pi - delta)
    a2x, a2y = _arc(psi, last)
    back = tuple(-c for c in _unit(alpha))
    s1, s2 = _straights(back, _unit(psi), d - a1x - a2x, -a1y - a2y)  # type: ignore[arg-type]
    first = np.full(alpha.shape, math.pi - delta)
    extremal = last <= math.pi - delta + _ZERO_STRAIGHT  # the arc stays in its window
    return _masked("S-RS+R", _fits(s1, s2) & extremal, s1, first, s2, last)


def _r_s_plus_r_s_minus(alpha: NDArray[np.float64], beta: NDArray[np.float64],
                        d: NDArray[np.float64], delta: float) -> WordBatch:
    psi = beta + math.pi - delta
    first = mod2pi(alpha - psi)
    a1x, a1y = _arc(alpha, first)
    a2x, a2y = _arc(psi, math.pi - delta)
    back = tuple(-c for c in _unit(beta))
    s2, s3 = _straights(_unit(psi), back, d - a1x - a2x, -a1y - a2y)  # type: ignore[arg-type]
    last = np.full(alpha.shape, math.pi - delta)
    extremal = first <= math.pi - delta + _ZERO_STRAIGHT
    return _masked("RS+RS-", _fits(s2, s3) & extremal, first, s2, last, s3)


def _free_s_minus_r_s_plus_r_s_minus(alpha: NDArray[np.float64], d: NDArray[np.float64],
                                     delta: float, modes: ModeSet) -> WordBatch:
    forward, backward, turn = modes["S+"].speed, modes["S-"].speed, modes["R"].speed
    tail = (1.0 / backward + 1.0 / turn) * forward / math.sin(delta)  # transversality
    psi = alpha - math.pi + delta
    end = psi - (math.pi - delta)
    a1x, a1y = _arc(alpha, math.pi - delta)
    a2x, a2y = _arc(psi, math.pi - delta)
    ex, ey = _unit(end)
    back = tuple(-c for c in _unit(alpha))
    s1, s2 = _straights(back, _unit(psi), d - a1x - a2x + tail * ex,  # type: ignore[arg-type]
                        -a1y - a2y + tail * ey)
    arc = np.full(alpha.shape, math.pi - delta)
    return _masked("S-RS+RS-", _fits(s1, s2), s1, arc, s2, arc, np.full(alpha.shape, tail))


def time_word_lengths(alpha: NDArray[np.float64], beta: NDArray[np.float64] | None,
                      d: NDArray[np.float64], modes: ModeSet) -> dict[str, WordBatch]:
    """The time-only words that apply (prescribed if ``beta`` is given, else free), as
    segment lengths (normalised); empty when :func:`cusp_angle` is None.

    Parameters
    ----------
    alpha, beta : numpy.ndarray
        Start and goal headings in the planning frame, rad (``beta`` None: free).
    d : numpy.ndarray
        Normalised distances, ≥ 0 (broadcast with the headings).
    modes : ModeSet
        The mode speeds that set δ.
    """
    delta = cusp_angle(modes)
    if delta is None:
        return {}
    if beta is None:
        return {"S-RS+RS-": _free_s_minus_r_s_plus_r_s_minus(alpha, d, delta, modes)}
    return {"S-RS+R": _s_minus_r_s_plus_r(alpha, beta, d, delta),
            "RS+RS-": _r_s_plus_r_s_minus(alpha, beta, d, delta)}
