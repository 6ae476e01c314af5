"""Where on a box of (r, v) each guard of a layout may hold.

With the schedule's reference s0 fixed, the layout sees r/s0 (or r itself, for a layout
over distances) over the box's r-range and
the threshold v_t over that range; a guard cell's bounds ``a·π + b·v_t`` then range over
an interval, and the guard may hold on the part of the box inside the cell's r-range and
between its least lower and largest upper bound (widened by the hysteresis h: with h > 0
the previous mode is kept inside its guard widened by h, so every widened guard counts).
That *piece* of the box contains every point where the law may take the guard's mode;
the union over modes covers the box.  A box that straddles a guard gets a piece of each.
Open and closed ends are honoured, so a grid cell (v0, v1] does not take the mode of a
guard that starts at v1 (a law given cell by cell is exact on its own cells).

The threshold's range over an r-interval is taken at the interval's ends and at the
schedule's breakpoints inside it (and just above each, for a jump): exact for schedules
monotone between breakpoints — the power family of eq. (19) and the knot family are.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import NDArray

from hybrid.guards import Cell, Layout
from hybrid.schedules import Schedule

__all__ = ["mode_pieces", "threshold_range"]

#: Widening of a piece for floating-point rounding of the law's own comparisons.
_SLACK: Final = 1e-12


def threshold_range(schedule: Schedule, lo: NDArray[np.float64],
                    hi: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least and largest v_t (rad) over the ratio intervals [lo, hi] (arrays of one shape)."""
    points = [lo, hi]
    for bp in schedule.breakpoints():
        for x in (bp, math.nextafter(bp, math.inf)):
            points.append(np.clip(x, lo, hi))
    values = np.stack([np.asarray(schedule(p), dtype=float) for p in points])
    return values.min(axis=0), values.max(axis=0)


def mode_pieces(layout: Layout, schedule: Schedule, hysteresis: float, s0: float,
                r0: NDArray[np.float64], r1: NDArray[np.float64], v0: NDArray[np.float64],
                v1: NDArray[np.float64], *, cells: bool = False
                ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Which guards may hold on each box, and on which piece of it.

    Parameters
    ----------
    layout : Layout
        A threshold layout over (r/s0, v).
    schedule : Schedule
        Its threshold v_t(r/s0), rad.
    hysteresis : float
        Guard widening for the previous mode, rad.
    s0 : float
        The schedule's reference distance, R_min (> 0).
    r0, r1 : numpy.ndarray, (N,)
        Distance bounds, R_min.
    v0, v1 : numpy.ndarray, (N,)
        Deviation bounds, rad, unwrapped: v0 ∈ (−π, π], v0 ≤ v1 (v1 − v0 ≥ 2π: every v).
    cells : bool, optional
        The boxes are grid cells r0 ≤ r < r1, v0 < v ≤ v1 (else closed boxes).

    Returns
    -------
    possible : numpy.ndarray of bool, (N, G)
        Whether guard g may hold somewhere on box n.
    pieces : numpy.ndarray, (N, G, 4)
        ``[r_lo, r_hi, v_lo, v_hi]`` of that part of the box (v as the box's).
    """
    n, g_count = r0.size, len(layout.guards)
    possible = np.zeros((n, g_count), dtype=bool)
    pieces = np.empty((n, g_count, 4))
    pieces[..., 0::2], pieces[..., 1::2] = np.inf, -np.inf
    order = np.argsort(r0, kind="stable")     # boxes by r: a guard cell meets a slice
    sorted_r0 = r0[order]
    longest = float((r1 - r0).max(initial=0.0))
    unit = 1.0 if layout.distance else s0     # of the cells' r-limits, R_min
    for g, guard in enumerate(layout.guards):
        for cell in guard.cells:
            first = np.searchsorted(sorted_r0, cell.r_lo * unit - longest - 1e-9, side="left")
            last = np.searchsorted(sorted_r0, cell.r_hi * unit + 1e-9, side="right")
            if last <= first:
                continue
            at = order[first:last]
            meets, piece = _cell_piece(cell, schedule, hysteresis, s0, unit, r0[at], r1[at],
                                       v0[at], v1[at], cells)
            if not meets.any():
                continue
            at, piece = at[meets], piece[meets]
            possible[at, g] = True
            old = pieces[at, g]
            pieces[at, g] = np.stack([np.minimum(old[:, 0], piece[:, 0]),
                                      np.maximum(old[:, 1], piece[:, 1]),
                                      np.minimum(old[:, 2], piece[:, 2]),
                                      np.maximum(old[:, 3], piece[:, 3])], axis=1)
    return possible, pieces


def _cell_piece(cell: Cell, schedule: Schedule, hysteresis: float, s0: float, unit: float,
                r0: NDArray[np.float64], r1: NDArray[np.float64], v0: NDArray[np.float64],
                v1: NDArray[np.float64], cells: bool
                ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Whether one guard cell (r-limits in ``unit`` R_min) meets each box, and the hull of
    where (see mode_pieces)."""
    x_lo, x_hi = r0 / unit, r1 / unit
    top = x_lo < cell.r_hi
    overlap = top & ((cell.r_lo < x_hi) if cells else (cell.r_lo <= x_hi))
    lo_r, hi_r = np.maximum(x_lo, cell.r_lo), np.minimum(x_hi, cell.r_hi)
    vt_lo, vt_hi = threshold_range(schedule, lo_r * (unit / s0), hi_r * (unit / s0))
    lo = cell.lo.pi * math.pi + np.minimum(cell.lo.vt * vt_lo, cell.lo.vt * vt_hi) - hysteresis
    hi = cell.hi.pi * math.pi + np.maximum(cell.hi.vt * vt_lo, cell.hi.vt * vt_hi) + hysteresis
    lo_closed = cell.lo.closed or hysteresis > 0.0
    hi_closed = (cell.hi.closed or hysteresis > 0.0) and not cells
    full = ~(v1 - v0 < 2.0 * math.pi)
    meets_any = np.zeros(r0.size, dtype=bool)
    piece = np.empty((r0.size, 4))
    piece[:, 0::2], piece[:, 1::2] = np.inf, -np.inf
    top_v = np.where(full, v0 + 2.0 * math.pi, v1)
    for shift in (0.0, 2.0 * math.pi):   # the guard's v-range and its next turn
        a, b = lo + shift, hi + shift
        above = (v1 > a) | ((v1 == a) & lo_closed)
        below = (v0 < b) | ((v0 == b) & hi_closed)
        meets = overlap & np.where(full, shift == 0.0, above & below)
        meets_any |= meets
        piece[:, 2] = np.where(meets, np.minimum(piece[:, 2], np.maximum(v0, a - _SLACK)),
                               piece[:, 2])
        piece[:, 3] = np.where(meets, np.maximum(piece[:, 3], np.minimum(top_v, b + _SLACK)),
                               piece[:, 3])
    piece[:, 0] = np.maximum(r0, cell.r_lo * unit * (1.0 - _SLACK))
    piece[:, 1] = np.minimum(r1, cell.r_hi * unit * (1.0 + _SLACK))
    return meets_any, piece
