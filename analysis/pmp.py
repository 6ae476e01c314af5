"""The shortest-path family of the three-mode robot, from the maximum principle.

Length objective, planning frame (start ``(0, 0, α)``, goal ``(d, 0, β)``,
R_min = 1).  Parametrised by path length, the modes move with (v, ω) = S+ (1, 0),
S- (-1, 0), R (1, -1); the convexified set is their triangle.  With the costate
``(λ, λ_θ)``, ``λ = |λ| (cos ψ, sin ψ)`` constant, ``c(θ) = |λ| cos(θ - ψ)`` and
normal multiplier 1, the mode Hamiltonians are ``h_S+ = c - 1``,
``h_S- = -c - 1``, ``h_R = c - λ_θ - 1`` (max = 0 along an optimum), with
``λ_θ' = v |λ| sin(θ - ψ)``.  Then:

* no singular arcs: a tie of two modes cannot persist on an interval (it forces
  θ constant and hence no R), so even the relaxed optimum is bang-bang — the
  relaxed infimum is attained by an ordinary mode sequence;
* a straight between two arcs needs λ_θ equal at both ends and so a zero slope:
  ``|λ| = 1``, straight along ψ (S+) or ψ + π (S-), and the arcs between straights
  turn exactly π.  A sub-path S+ R_π S- has the same end pose and length as
  R_π S- with the two straights joined (and S- R_π S+ as R_π S+), so these
  extremals are never shorter than RS+R or RS-R;
* with ``|λ| > 1`` no straight is interior: the word is S R S (each part possibly
  empty) and the arc stays in a heading window narrower than π;
* with ``|λ| < 1`` the path is one arc; abnormal extremals are straight lines.

Hence the shortest length is ``min(L_RS+R, L_RS-R, L_SRS)`` where SRS is the unique
straight–arc–straight path with the arc ``mod(α - β, 2π)`` and straights along the
start and goal heading lines (each driven forward or backward).  This is a proof
sketch, not a machine-checked proof; :mod:`analysis.verify` tests it against the
numerical enumeration of every word up to four segments.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.geometry import check_finite, mod2pi
from hybrid.words import prescribed_word_lengths

__all__ = ["family_shortest_length", "straight_arc_straight"]

#: Start and goal heading lines closer to parallel than this have no SRS path.
_PARALLEL = 1e-9


def straight_arc_straight(
    alpha: ArrayLike, beta: ArrayLike, d: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Signed straights and arc of the SRS path (vectorised).

    Parameters
    ----------
    alpha, beta : array_like
        Start and goal headings in the planning frame, rad.
    d : array_like
        Normalised distance, ≥ 0.

    Returns
    -------
    (s1, phi, s2) : tuple of numpy.ndarray
        First straight (signed: > 0 is S+, < 0 is S-), arc angle in [0, 2π) rad
        (clockwise), second straight (signed); NaN where the heading lines are
        parallel.
    """
    a, b, dd = np.broadcast_arrays(*(check_finite(n, v) for n, v in
                                     (("alpha", alpha), ("beta", beta), ("d", d))))
    phi = mod2pi(a - b)
    # The arc moves the robot from its circle's start point to its end point.
    ax, ay = np.sin(a) - np.sin(b), np.cos(b) - np.cos(a)
    det = np.cos(a) * np.sin(b) - np.sin(a) * np.cos(b)
    parallel = np.abs(det) < _PARALLEL
    safe = np.where(parallel, 1.0, det)
    rx, ry = dd - ax, -ay
    s1 = (rx * np.sin(b) - ry * np.cos(b)) / safe
    s2 = (np.cos(a) * ry - np.sin(a) * rx) / safe
    nan = np.full(a.shape, np.nan)
    return np.where(parallel, nan, s1), np.where(parallel, nan, phi), np.where(parallel, nan, s2)


def family_shortest_length(
    alpha: ArrayLike, beta: ArrayLike, d: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.str_]]:
    """Shortest length over RS+R, RS-R and SRS, and the word that attains it.

    Returns
    -------
    (length, word) : numpy.ndarray, numpy.ndarray of str
        Normalised length, and ``"RS+R"``, ``"RS-R"`` or ``"S±RS±"``.
    """
    words = prescribed_word_lengths(alpha, beta, d)
    s1, phi, s2 = straight_arc_straight(alpha, beta, d)
    srs = np.where(np.isnan(phi), np.inf, np.abs(s1) + phi + np.abs(s2))
    sign1 = np.where(s1 >= 0, "S+", "S-")
    sign2 = np.where(s2 >= 0, "S+", "S-")
    srs_word = np.char.add(np.char.add(sign1, "R"), sign2)
    plus, minus = words["RS+R"].length, words["RS-R"].length
    length = np.minimum(np.minimum(plus, minus), srs)
    word = np.where(srs < np.minimum(plus, minus), srs_word,
                    np.where(plus <= minus, "RS+R", "RS-R"))
    return length, word
