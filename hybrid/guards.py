"""Deviation angle and guard layouts over (s/s0, v) (paper §IV-B).

**Observation.**  The feedback law sees two numbers: the normalised remaining
distance ``r = s / s0`` (s the distance to the goal, s0 its value when the current
goal was set) and the *deviation angle*

    v = wrap(θ - γ_goal) ∈ (-π, π],      γ_goal = atan2(y_g - y, x_g - x),

in the world frame (y up, θ counter-clockwise).  v > 0 means the goal lies to the
robot's right, so the right turn R (clockwise, θ decreasing) reduces v.

**The Fig. 7(a) ambiguity.**  The paper defines v only as "the angle between the
orientation p1 and the direction to the target p2" and draws it in an image frame
whose y axis points down.  Three things are left open:

1. *Sign.*  In the image frame a right turn increases θ (u2 = +0.37).  With
   v = θ - γ measured there, R would *increase* v and the law "R if v > v_t" would
   diverge.  The only sign under which Table III converges is ours: v > 0 ⇔ goal on
   the right.
2. *Range.*  With v in [0, 2π) the branch "v < -v_t" never fires and the law is
   "turn right until aligned" (RS+ only).  We use (-π, π].
3. *What backward motion is for.*  Read literally (layout ``"paper"``), S- is chosen
   when the goal lies to the *left* by more than v_t.  Backing up straight does not
   turn the robot; it slides the goal's bearing toward the heading until v = -v_t,
   where S+ takes over — but driving forward on the same line pushes v below -v_t
   again.  Both modes move the robot along one line, so the law chatters S+/S- on
   the boundary v = -v_t with no net progress and an unchanged heading: noise-free,
   a goal that starts on the left (start heading in quadrant III or IV relative to
   the bearing) is never reached (see the tests).  With noise, the heading
   random-walks until R engages, so the literal law reaches only with luck and
   delay.  It also never produces the RS- paths of Fig. 10, because R is only
   chosen while v > v_t and ends at v = v_t with the front toward the goal.
   Layout ``"rsminus"`` uses backward motion the way the RS- word does: S+ when the
   front points at the goal within v_t, S- when the back does (|v| ≥ π - v_t), R
   otherwise.  Turning right from v ∈ (v_t, π - v_t) aligns the front (RS+), from
   v ∈ (-π + v_t, -v_t) it aligns the back (RS-): exactly the paper's free-heading
   rule (RS+ for 0 ≤ α < π, RS- otherwise), and the behaviour Fig. 10(a)–(d) shows
   from all four quadrants.  Layout ``"forward"`` never reverses (RS+ only).

**Guards as data.**  A layout maps each mode to a guard: a union of *cells*, each a
box in (r, v).  A cell's v-bounds are affine in the threshold,
``bound = a·π + b·v_t(r)`` with an open/closed flag, and its r-range is [r_lo, r_hi).
The layouts must partition the observation domain ``r ∈ [0, ∞), v ∈ (-π, π]``;
:func:`hybrid.partition.check_partition` verifies that on a dense grid and at every
boundary.  The threshold schedules v_t(r) themselves are in :mod:`hybrid.schedules`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_number, check_table, check_text
from hybrid.geometry import wrap_pi

__all__ = [
    "LAYOUTS",
    "Bound",
    "Cell",
    "Guard",
    "Layout",
    "deviation_angle",
    "layout_from_dict",
]


def deviation_angle(pose: ArrayLike, goal_xy: ArrayLike) -> NDArray[np.float64]:
    """Deviation angle v = wrap(θ - bearing to goal) in (-π, π] (v > 0: goal to the right).

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        ``[x, y, theta]``, world frame, normalised lengths, radians.
    goal_xy : array_like, shape (..., 2)
        Goal position, world frame, same units; broadcast against ``pose``.

    Returns
    -------
    numpy.ndarray, shape (...)
        v in radians.  When the robot sits exactly on the goal the bearing is taken
        as the heading (v = 0).  NaN inputs give NaN.
    """
    p = np.asarray(pose, dtype=float)
    g = np.asarray(goal_xy, dtype=float)
    dx = g[..., 0] - p[..., 0]
    dy = g[..., 1] - p[..., 1]
    bearing = np.where((dx == 0.0) & (dy == 0.0), p[..., 2], np.arctan2(dy, dx))
    return wrap_pi(p[..., 2] - bearing)


@dataclass(frozen=True)
class Bound:
    """One end of a cell in v: ``a·π + b·v_t(r)`` rad, open or closed.

    Parameters
    ----------
    pi : float
        Coefficient a of π.
    vt : float
        Coefficient b of the threshold v_t(r).
    closed : bool
        Whether the bound itself belongs to the cell.
    """

    pi: float = 0.0
    vt: float = 0.0
    closed: bool = True

    def __post_init__(self) -> None:
        for name in ("pi", "vt"):
            value = getattr(self, name)
            check_number(f"bound.{name}", value)
            object.__setattr__(self, name, float(value))
        if not isinstance(self.closed, bool):
            raise ValueError(f"bound.closed must be true or false, got {self.closed!r}")

    def value(self, vt: ArrayLike) -> NDArray[np.float64]:
        """The bound in rad for thresholds ``vt`` (rad)."""
        return np.asarray(self.pi * math.pi + self.vt * np.asarray(vt, dtype=float))

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"pi", "vt", "closed"}``."""
        return {"pi": self.pi, "vt": self.vt, "closed": self.closed}


@dataclass(frozen=True)
class Cell:
    """A box of the observation space: ``lo ≤/< v ≤/< hi`` and ``r_lo ≤ r < r_hi``.

    Parameters
    ----------
    lo, hi : Bound
        Lower and upper v bounds (rad, affine in v_t).
    r_lo, r_hi : float
        Range of r = s/s0, dimensionless; ``r_hi`` may be ``inf``.
    """

    lo: Bound
    hi: Bound
    r_lo: float = 0.0
    r_hi: float = math.inf

    def __post_init__(self) -> None:
        for name in ("r_lo", "r_hi"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
                raise ValueError(f"cell.{name} must be a number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not 0.0 <= self.r_lo < self.r_hi:
            raise ValueError(f"cell needs 0 <= r_lo < r_hi, got r_lo={self.r_lo!r}, "
                             f"r_hi={self.r_hi!r}")

    def contains(self, s_ratio: NDArray[np.float64], v: NDArray[np.float64],
                 vt: NDArray[np.float64], margin: float = 0.0) -> NDArray[np.bool_]:
        """Membership of observations (r, v) given their thresholds vt; ``margin`` (rad)
        widens the v-range on both sides (hysteresis)."""
        lo = self.lo.value(vt) - margin
        hi = self.hi.value(vt) + margin
        above = v >= lo if self.lo.closed else v > lo
        below = v <= hi if self.hi.closed else v < hi
        in_range = (s_ratio >= self.r_lo) & ((s_ratio < self.r_hi) | (self.r_hi == math.inf))
        return above & below & in_range

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"lo", "hi", "r_lo", "r_hi"}`` (``r_hi`` omitted when infinite)."""
        out: dict[str, Any] = {"lo": self.lo.to_dict(), "hi": self.hi.to_dict(),
                               "r_lo": self.r_lo}
        if math.isfinite(self.r_hi):
            out["r_hi"] = self.r_hi
        return out


@dataclass(frozen=True)
class Guard:
    """The guard of one mode: the union of its cells.

    Parameters
    ----------
    mode : str
        Name of the mode the guard selects.
    cells : tuple of Cell
        The cells; the guard is their union.
    """

    mode: str
    cells: tuple[Cell, ...]

    def __post_init__(self) -> None:
        check_text("guard.mode", self.mode)
        object.__setattr__(self, "cells", tuple(self.cells))
        if not self.cells:
            raise ValueError(f"guard of mode {self.mode!r} has no cells")

    def contains(self, s_ratio: NDArray[np.float64], v: NDArray[np.float64],
                 vt: NDArray[np.float64], margin: float = 0.0) -> NDArray[np.bool_]:
        """Membership of observations in the union of the cells (see :meth:`Cell.contains`)."""
        inside = np.zeros(np.broadcast_shapes(np.shape(s_ratio), np.shape(v)), dtype=bool)
        for cell in self.cells:
            inside |= cell.contains(s_ratio, v, vt, margin)
        return inside

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"mode", "cells"}``."""
        return {"mode": self.mode, "cells": [c.to_dict() for c in self.cells]}


@dataclass(frozen=True)
class Layout:
    """A guard layout: one guard per mode, listed in priority order.

    Parameters
    ----------
    name : str
        Identifier, e.g. ``"paper"``.
    guards : tuple of Guard
        The guards, highest priority first.  A valid layout partitions the domain, so
        the order only matters for a layout that fails
        :func:`~hybrid.partition.check_partition`.
    description : str, optional
        What the layout means physically.
    distance : bool, optional
        The cells' r-limits are distances s to the goal (R_min units), not s/s0: the
        layout of a law that does not scale with the distance at which its goal was set
        (a law synthesised cell by cell on the certificate's grid).  The threshold v_t
        still sees s/s0.
    """

    name: str
    guards: tuple[Guard, ...]
    description: str = ""
    distance: bool = False

    def __post_init__(self) -> None:
        check_text("layout.name", self.name)
        if not isinstance(self.distance, bool):
            raise ValueError(f"layout.distance must be true or false, got {self.distance!r}")
        object.__setattr__(self, "guards", tuple(self.guards))
        names = [g.mode for g in self.guards]
        if not names:
            raise ValueError("layout.guards must not be empty")
        if len(set(names)) != len(names):
            raise ValueError(f"layout.guards name a mode twice: {names!r}")

    @property
    def mode_names(self) -> tuple[str, ...]:
        """Mode names in priority order."""
        return tuple(g.mode for g in self.guards)

    def membership(self, s_ratio: ArrayLike, v: ArrayLike, vt: ArrayLike,
                   margin: float = 0.0) -> NDArray[np.bool_]:
        """Boolean array (n_guards, ...): which guard holds each observation.

        Parameters
        ----------
        s_ratio : array_like
            r = s/s0, dimensionless.
        v : array_like
            Deviation angle, rad in (-π, π].
        vt : array_like
            Threshold v_t(r), rad.
        margin : float, optional
            Widening of every guard in v, rad.
        """
        r, vv, t = (np.asarray(x, dtype=float) for x in (s_ratio, v, vt))
        return np.stack([g.contains(r, vv, t, margin) for g in self.guards])

    @functools.cached_property
    def _table(self) -> dict[str, NDArray[Any]]:
        """All cells as (C, 1) columns, in priority order (computed once)."""
        cells = [(i, c) for i, g in enumerate(self.guards) for c in g.cells]

        def col(values: list[Any], dtype: Any = float) -> NDArray[Any]:
            return np.asarray(values, dtype=dtype)[:, None]

        return {
            "lo": col([c.lo.pi * math.pi for _, c in cells]),
            "lo_vt": col([c.lo.vt for _, c in cells]),
            "lo_closed": col([c.lo.closed for _, c in cells], bool),
            "hi": col([c.hi.pi * math.pi for _, c in cells]),
            "hi_vt": col([c.hi.vt for _, c in cells]),
            "hi_closed": col([c.hi.closed for _, c in cells], bool),
            "r_lo": col([c.r_lo for _, c in cells]),
            "r_hi": col([c.r_hi for _, c in cells]),
            "r_open": col([c.r_hi == math.inf for _, c in cells], bool),
            "guard": np.asarray([i for i, _ in cells], dtype=np.intp),
        }

    def _cell_membership(self, r: NDArray[np.float64], v: NDArray[np.float64],
                         vt: NDArray[np.float64], margin: float) -> NDArray[np.bool_]:
        t = self._table
        lo = t["lo"] + t["lo_vt"] * vt - margin
        hi = t["hi"] + t["hi_vt"] * vt + margin
        above = (v > lo) | (t["lo_closed"] & (v == lo))
        below = (v < hi) | (t["hi_closed"] & (v == hi))
        in_range = (r >= t["r_lo"]) & ((r < t["r_hi"]) | t["r_open"])
        return np.asarray(above & below & in_range)

    def guard_index(self, s_ratio: ArrayLike, v: ArrayLike, vt: ArrayLike,
                    previous: ArrayLike | None = None, margin: float = 0.0) -> NDArray[np.intp]:
        """Fast selection: index of the first guard holding each observation (-1: none).

        Same result as :meth:`classify`, computed on all cells at once.  With
        ``previous`` (guard indices, -1 for none) and ``margin`` > 0 rad, an
        observation still inside its previous guard widened by ``margin`` keeps it
        (hysteresis).
        """
        r = np.asarray(s_ratio, dtype=float)
        shape = r.shape
        r = r.reshape(1, -1)
        vv = np.asarray(v, dtype=float).reshape(1, -1)
        t = np.asarray(vt, dtype=float).reshape(1, -1)
        member = self._cell_membership(r, vv, t, 0.0)
        guard = self._table["guard"]
        out = np.where(member.any(axis=0), guard[np.argmax(member, axis=0)], -1)
        if previous is not None and margin > 0.0:
            prev = np.broadcast_to(np.asarray(previous), shape).reshape(-1)
            wide = self._cell_membership(r, vv, t, margin) & (guard[:, None] == prev[None, :])
            out = np.where(wide.any(axis=0), prev, out)
        return np.asarray(out, dtype=np.intp).reshape(shape)

    def classify(self, s_ratio: ArrayLike, v: ArrayLike, vt: ArrayLike) -> NDArray[np.intp]:
        """Index (into :attr:`guards`) of the first guard holding each observation; -1 if none."""
        member = self.membership(s_ratio, v, vt)
        first = np.argmax(member, axis=0)
        return np.where(member.any(axis=0), first, -1)

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"name", "description", "guards"}`` (and ``"distance": true`` for a
        layout over distances, so that other layouts keep their hashes)."""
        out: dict[str, Any] = {"name": self.name, "description": self.description,
                               "guards": [g.to_dict() for g in self.guards]}
        if self.distance:
            out["distance"] = True
        return out


def _cell(lo: tuple[float, float, bool], hi: tuple[float, float, bool]) -> Cell:
    return Cell(Bound(*lo), Bound(*hi))


#: The built-in layouts, by name.
LAYOUTS: Final[Mapping[str, Layout]] = {layout.name: layout for layout in (
    Layout("paper", (
        Guard("R", (_cell((0, 1, False), (1, 0, True)),)),
        Guard("S-", (_cell((-1, 0, False), (0, -1, False)),)),
        Guard("S+", (_cell((0, -1, True), (0, 1, True)),)),
    ), "Table III read literally: R if v > v_t, S- if v < -v_t, else S+. With the goal "
       "on the left it backs up to v = -v_t and then chatters S+/S- without progress."),
    Layout("rsminus", (
        Guard("S+", (_cell((0, -1, True), (0, 1, True)),)),
        Guard("S-", (_cell((1, -1, True), (1, 0, True)),
                     _cell((-1, 0, False), (-1, 1, True)))),
        Guard("R", (_cell((0, 1, False), (1, -1, False)),
                    _cell((-1, 1, False), (0, -1, False)))),
    ), "Backward motion as in the RS- word: S+ when the front points at the goal within "
       "v_t, S- when the back does (|v| >= pi - v_t), otherwise turn right."),
    Layout("forward", (
        Guard("S+", (_cell((0, -1, True), (0, 1, True)),)),
        Guard("R", (_cell((0, 1, False), (1, 0, True)),
                    _cell((-1, 0, False), (0, -1, False)))),
    ), "Never reverse: S+ when the front points at the goal within v_t, else turn right "
       "(RS+ paths only)."),
)}


def layout_from_dict(data: Mapping[str, Any]) -> Layout:
    """Build a layout from :meth:`Layout.to_dict` output; raises naming the bad field."""
    check_table("layout", data, ("name", "guards", "description", "distance"),
                ("name", "guards"))
    guards_data = data["guards"]
    if not isinstance(guards_data, list) or not guards_data:
        raise ValueError(f"layout.guards must be a non-empty list, got {guards_data!r}")
    guards = [_guard_from_dict(f"layout.guards[{i}]", g) for i, g in enumerate(guards_data)]
    description = check_text("layout.description", data.get("description", ""), empty=True)
    try:
        return Layout(data["name"], tuple(guards), description, data.get("distance", False))
    except ValueError as exc:
        raise ValueError(f"layout: {exc}") from None


def _guard_from_dict(where: str, data: Any) -> Guard:
    check_table(where, data, ("mode", "cells"), ("mode", "cells"))
    cells = data["cells"]
    if not isinstance(cells, list) or not cells:
        raise ValueError(f"{where}.cells must be a non-empty list, got {cells!r}")
    built, bound_fields = [], ("pi", "vt", "closed")
    for i, cell in enumerate(cells):
        at = f"{where}.cells[{i}]"
        check_table(at, cell, ("lo", "hi", "r_lo", "r_hi"), ("lo", "hi"))
        try:
            bounds = []
            for end in ("lo", "hi"):
                check_table(f"{at}.{end}", cell[end], bound_fields, bound_fields)
                bounds.append(Bound(*(cell[end][key] for key in bound_fields)))
            built.append(Cell(bounds[0], bounds[1], cell.get("r_lo", 0.0),
                              cell.get("r_hi", math.inf)))
        except ValueError as exc:
            raise ValueError(f"{at}: {exc}") from None
    try:
        return Guard(data["mode"], tuple(built))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
