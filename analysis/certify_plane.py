"""The same held sample in the goal's plane coordinates, and boxes kept in both forms.

In the robot's frame (x ahead, y to the right) the goal is at P = (r·cos v, r·sin v).  A
box in (r, v) is an annular sector; near the goal, one straight sample moves it by a
translation that (r, v) can only bound by a Lipschitz argument, so over a few samples
an (r, v) box forgets how r and v go together and spreads in v.  In P the same sample
is exact geometry: the robot's displacement d (its own frame) is subtracted and the
frame turns with the robot, so P turns by +ω (y to the right); the position noise moves
P by at most a√2 (the world's noise box, in any orientation, lies in that disc) and the
heading noise turns P by at most a, which moves a point by at most |P|·a.  A turning
sample spreads a P box (its corners are rotated), which (r, v) does not.  So
:class:`~analysis.certify_tree.Tree` carries each box in both forms and intersects them
every sample (:func:`intersect`): each is a sound enclosure on its own, so their
intersection is.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from analysis.certify_enclosure import SLACK

__all__ = ["enclose_plane", "intersect", "plane_of_polar", "polar_of_plane"]

_TAU = 2.0 * math.pi


def enclose_plane(box: NDArray[np.float64], u1: float, u2: float, dt: float, bound: float, *,
                  integrator: str = "euler") -> NDArray[np.float64]:
    """Enclose one sample of the mode (u1 R_min/s, u2 rad/s) from plane boxes.

    Parameters
    ----------
    box : numpy.ndarray, (M, 4)
        ``[x_lo, x_hi, y_lo, y_hi]`` of P, R_min (robot frame: x ahead, y to the right).
    u1, u2, dt, bound, integrator
        As :func:`analysis.certify_enclosure.enclose`.

    Returns
    -------
    numpy.ndarray, (M, 4)
        Boxes holding P after the sample, for every admissible noise.
    """
    omega = u2 * dt
    if integrator == "exact":   # the chord of the arc, at half the turn
        chord, mean = u1 * dt * float(np.sinc(omega / 2.0 / math.pi)), omega / 2.0
    else:
        chord, mean = u1 * dt, 0.0
    dx, dy = chord * math.cos(mean), -chord * math.sin(mean)   # y to the right: −sin
    x0, x1, y0, y1 = box[:, 0] - dx, box[:, 1] - dx, box[:, 2] - dy, box[:, 3] - dy
    c, s = math.cos(omega), math.sin(omega)     # P turns by +ω (y to the right)
    xs = np.stack([c * x0 - s * y0, c * x0 - s * y1, c * x1 - s * y0, c * x1 - s * y1])
    ys = np.stack([s * x0 + c * y0, s * x0 + c * y1, s * x1 + c * y0, s * x1 + c * y1])
    noise = bound * math.sqrt(2.0) + SLACK
    out = np.stack([xs.min(axis=0) - noise, xs.max(axis=0) + noise,
                    ys.min(axis=0) - noise, ys.max(axis=0) + noise], axis=1)
    far = np.hypot(np.abs(out[:, 0:2]).max(axis=1), np.abs(out[:, 2:4]).max(axis=1))
    spin = far * bound                          # the heading noise turns P by at most a
    out[:, 0::2] -= spin[:, None]
    out[:, 1::2] += spin[:, None]
    return out


def plane_of_polar(polar: NDArray[np.float64]) -> NDArray[np.float64]:
    """The plane box holding each (r, v) box ``[r_lo, r_hi, v_lo, v_hi]`` (v unwrapped;
    a width ≥ 2π is the full circle): its corners and its crossings of the axes."""
    r_lo, r_hi, v_lo, v_hi = polar.T
    full = ~(v_hi - v_lo < _TAU)
    xs = [r * np.cos(v) for r in (r_lo, r_hi) for v in (v_lo, v_hi)]
    ys = [r * np.sin(v) for r in (r_lo, r_hi) for v in (v_lo, v_hi)]
    for k, (ax, ay) in enumerate(((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))):
        phi = k * math.pi / 2.0
        crosses = full | (phi + _TAU * np.ceil((v_lo - phi) / _TAU) <= v_hi)
        for r in (r_lo, r_hi):
            xs.append(np.where(crosses, ax * r, xs[0]))
            ys.append(np.where(crosses, ay * r, ys[0]))
    x, y = np.stack(xs), np.stack(ys)
    return np.stack([x.min(axis=0) - SLACK, x.max(axis=0) + SLACK,
                     y.min(axis=0) - SLACK, y.max(axis=0) + SLACK], axis=1)


def polar_of_plane(plane: NDArray[np.float64]) -> NDArray[np.float64]:
    """The (r, v) box holding each plane box: r from the nearest and farthest points, v
    from the corners' bearings (all v when the box holds the origin)."""
    x_lo, x_hi, y_lo, y_hi = plane.T
    near_x = np.maximum(np.maximum(x_lo, -x_hi), 0.0)
    near_y = np.maximum(np.maximum(y_lo, -y_hi), 0.0)
    r_lo = np.hypot(near_x, near_y)
    r_hi = np.hypot(np.maximum(-x_lo, x_hi), np.maximum(-y_lo, y_hi))
    holds_origin = (near_x == 0.0) & (near_y == 0.0)
    centre = np.arctan2(0.5 * (y_lo + y_hi), 0.5 * (x_lo + x_hi))
    corners = np.stack([np.arctan2(y, x) for x in (x_lo, x_hi) for y in (y_lo, y_hi)])
    turn = np.mod(corners - centre + math.pi, _TAU) - math.pi   # < π apart: no wrap
    v_lo = np.where(holds_origin, -math.pi, centre + turn.min(axis=0) - SLACK)
    v_hi = np.where(holds_origin, math.pi, centre + turn.max(axis=0) + SLACK)
    return np.stack([np.maximum(r_lo - SLACK, 0.0), r_hi + SLACK, v_lo, v_hi], axis=1)


def _arc_intersection(a_lo: NDArray[np.float64], a_hi: NDArray[np.float64],
                      b_lo: NDArray[np.float64], b_hi: NDArray[np.float64]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """An interval holding the intersection of the arcs [a_lo, a_hi] and [b_lo, b_hi]
    (unwrapped; width ≥ 2π: the circle).  Where it is empty or two arcs, the shorter."""
    a_full, b_full = ~(a_hi - a_lo < _TAU), ~(b_hi - b_lo < _TAU)
    shift = _TAU * np.round((0.5 * (a_lo + a_hi) - 0.5 * (b_lo + b_hi)) / _TAU)
    b_lo, b_hi = b_lo + shift, b_hi + shift
    found = np.zeros(a_lo.size, dtype=np.int64)
    lo, hi = a_lo.copy(), a_hi.copy()
    for k in (-1.0, 0.0, 1.0):
        k_lo, k_hi = np.maximum(a_lo, b_lo + k * _TAU), np.minimum(a_hi, b_hi + k * _TAU)
        here = k_lo <= k_hi
        lo, hi = np.where(here, k_lo, lo), np.where(here, k_hi, hi)
        found += here
    a_shorter = a_hi - a_lo <= b_hi - b_lo
    one = found == 1
    lo = np.where(one, lo, np.where(a_shorter, a_lo, b_lo))
    hi = np.where(one, hi, np.where(a_shorter, a_hi, b_hi))
    lo = np.where(b_full, a_lo, np.where(a_full, b_lo, lo))
    hi = np.where(b_full, a_hi, np.where(a_full, b_hi, hi))
    return lo, hi


def intersect(polar: NDArray[np.float64], plane: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Both forms of boxes that each hold the same set, tightened by the other.

    Returns
    -------
    polar, plane : numpy.ndarray, (M, 4)
        ``polar ∩ polar_of_plane(plane)`` and ``plane ∩ plane_of_polar(that)``; where an
        intersection is empty (the set is empty, up to rounding) a form is kept as given.
    """
    other = polar_of_plane(plane)
    r_lo, r_hi = np.maximum(polar[:, 0], other[:, 0]), np.minimum(polar[:, 1], other[:, 1])
    keep_r = r_lo > r_hi
    v_lo, v_hi = _arc_intersection(polar[:, 2], polar[:, 3], other[:, 2], other[:, 3])
    new_polar = np.stack([np.where(keep_r, polar[:, 0], r_lo), np.where(keep_r, polar[:, 1], r_hi),
                          v_lo, v_hi], axis=1)
    outer = plane_of_polar(new_polar)
    lo, hi = np.maximum(plane[:, 0::2], outer[:, 0::2]), np.minimum(plane[:, 1::2], outer[:, 1::2])
    keep: NDArray[np.bool_] = np.any(lo > hi, axis=1)
    new_plane = np.empty_like(plane)
    new_plane[:, 0::2] = np.where(keep[:, None], plane[:, 0::2], lo)
    new_plane[:, 1::2] = np.where(keep[:, None], plane[:, 1::2], hi)
    return new_polar, new_plane
