"""Where trajectories from each cell of the (r, v) grid can be, sample by sample.

**The tree of pieces.**  From a cell, one sample of the closed loop is enclosed piece by
piece: the cell is split into the pieces where each guard may hold
(:func:`analysis.certify_modes.mode_pieces`), each piece is moved by its own mode
(:func:`analysis.certify_enclosure.enclose`, the noise included), and so on for
:data:`STEPS` samples.  Every trajectory from the cell follows one branch: at each
sample its state lies in one of the boxes (its mode is that of a piece holding it).  A
box inside the goal disc has arrived (the part inside the disc has stopped and is
dropped from a box that straddles the rim); a root with more than :data:`MAX_PIECES`
boxes at a sample has them merged into their hull.  Splitting at the guards keeps a
law that chatters between two modes from smearing: the part of a box past a guard
moves by that guard's mode alone.

**Retiring.**  A box is covered by a rectangle of grid cells; where all of them are
certified with bounds ≤ n, every trajectory in the box reaches within n more samples.
A node's bound is the better of retiring there and the worst of its children; a cell's
is the worst of its root's children.  Cells are certified by value iteration from the
goal disc (each iterate is a valid bound).  A rectangle that leaves the grid or covers
more than :data:`MAX_ROWS` × :data:`MAX_COLUMNS` cells cannot retire.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from analysis.certify_enclosure import enclose
from analysis.certify_plane import enclose_plane, intersect, plane_of_polar

__all__ = ["MAX_COLUMNS", "MAX_PIECES", "MAX_ROWS", "NEVER", "STEPS", "Cells", "RangeMax",
           "Tree", "columns", "self_dependent", "solve"]

#: Bound of a cell not certified, samples.
NEVER: Final = np.int64(1 << 40)
#: Largest rectangle of cells a box may retire on (rows, columns).
MAX_ROWS: Final = 16
MAX_COLUMNS: Final = 64
#: Samples each tree spans, and the most boxes per root and sample before merging.
STEPS: Final = 12
MAX_PIECES: Final = 16
#: Reason codes (see :data:`analysis.certify.REASONS`).
LEAVE, DEADLOCK, CHATTER, WIDE, HORIZON = range(1, 6)

#: ``pieces(r0, r1, v0, v1, cells, previous) -> (possible (N, M), pieces (N, M, 4))``: the
#: modes that may be taken on each box, and where, given the mode of the previous sample
#: (−1: none; a law with hysteresis keeps it inside its widened guard).
Pieces = Callable[[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                   NDArray[np.float64], bool, NDArray[np.int64]],
                  tuple[NDArray[np.bool_], NDArray[np.float64]]]


@dataclass(frozen=True)
class Cells:
    """The grid's cells outside the goal disc, flattened row by row (rows from 1).

    Attributes
    ----------
    rows, cols : numpy.ndarray of int
        Grid indices (row 0 is the goal disc).
    r0, r1, v0, v1 : numpy.ndarray
        Cell bounds ``r0 ≤ r < r1`` (R_min), ``v0 < v ≤ v1`` (rad).
    r_edges : numpy.ndarray
        All row edges, R_min.
    n_v : int
        Columns.
    """

    rows: NDArray[np.int64]
    cols: NDArray[np.int64]
    r0: NDArray[np.float64]
    r1: NDArray[np.float64]
    v0: NDArray[np.float64]
    v1: NDArray[np.float64]
    r_edges: NDArray[np.float64]
    n_v: int

    @classmethod
    def of(cls, r_edges: NDArray[np.float64], v_edges: NDArray[np.float64]) -> Cells:
        """The cells of the grid with these edges (R_min; rad over [−π, π])."""
        n_v = v_edges.size - 1
        grid = np.meshgrid(np.arange(1, r_edges.size - 1), np.arange(n_v), indexing="ij")
        rows, cols = grid[0].ravel(), grid[1].ravel()
        return cls(rows, cols, r_edges[rows], r_edges[rows + 1], v_edges[cols],
                   v_edges[cols + 1], r_edges, n_v)

    def subset(self, index: NDArray[np.intp]) -> Cells:
        """The cells at ``index``."""
        return Cells(self.rows[index], self.cols[index], self.r0[index], self.r1[index],
                     self.v0[index], self.v1[index], self.r_edges, self.n_v)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the whole grid, goal row included."""
        return self.r_edges.size - 1, self.n_v

    def on_grid(self, values: NDArray[np.int64], goal: int) -> NDArray[np.int64]:
        """Per-cell ``values`` laid out on the whole grid, the goal row filled with ``goal``."""
        out = np.full(self.shape, goal, dtype=np.int64)
        out[self.rows, self.cols] = values
        return out


def columns(v: NDArray[np.float64], n_v: int) -> NDArray[np.int64]:
    """Column j of the cell (v_j, v_{j+1}] holding each unwrapped v (may exceed n_v)."""
    return np.ceil((v + math.pi) / (2.0 * math.pi / n_v)).astype(np.int64) - 1


class RangeMax:
    """Largest value over rectangles of a grid periodic in its columns: a 2-D sparse table
    (four lookups per query; rectangles up to MAX_ROWS × MAX_COLUMNS)."""

    def __init__(self, grid: NDArray[np.int64]) -> None:
        doubled = np.concatenate([grid, grid], axis=1)
        n_r, n_c = doubled.shape
        levels_r, levels_c = MAX_ROWS.bit_length(), MAX_COLUMNS.bit_length()
        table = np.zeros((levels_r, levels_c, n_r, n_c), dtype=grid.dtype)
        table[0, 0] = doubled
        for b in range(1, levels_c):
            h = 1 << (b - 1)
            table[0, b, :, :n_c - h] = np.maximum(table[0, b - 1, :, :n_c - h],
                                                  table[0, b - 1, :, h:])
        for a in range(1, levels_r):
            h = 1 << (a - 1)
            table[a, :, :n_r - h] = np.maximum(table[a - 1, :, :n_r - h], table[a - 1, :, h:])
        self.table, self.n_v = table, grid.shape[1]

    def query(self, i_lo: NDArray[np.int64], height: NDArray[np.int64],
              j_lo: NDArray[np.int64], width: NDArray[np.int64]) -> NDArray[np.int64]:
        """Max over rows [i_lo, i_lo + height), columns [j_lo, j_lo + width) (mod n_v);
        0 for an empty rectangle."""
        t = self.table
        empty = (height <= 0) | (width <= 0)
        h, w = np.clip(height, 1, MAX_ROWS), np.clip(width, 1, MAX_COLUMNS)
        a = np.floor(np.log2(h)).astype(np.int64)
        b = np.floor(np.log2(w)).astype(np.int64)
        i_lo, j_lo = np.clip(i_lo, 0, t.shape[2] - 1), np.mod(j_lo, self.n_v)
        i2 = np.clip(i_lo + h - (1 << a), 0, t.shape[2] - 1)
        j2 = j_lo + w - (1 << b)
        got = np.maximum(np.maximum(t[a, b, i_lo, j_lo], t[a, b, i2, j_lo]),
                         np.maximum(t[a, b, i_lo, j2], t[a, b, i2, j2]))
        return np.where(empty, 0, got)


@dataclass(frozen=True)
class _Level:
    """The boxes of one sample (M,): each one's root cell, the mode that moved it there,
    its box, arrival and rectangle, and the edges (parent index at the previous sample,
    child index here)."""

    root: NDArray[np.int64]
    mode: NDArray[np.int64]
    box: NDArray[np.float64]        # (M, 4): r_lo, r_hi, v_lo, v_hi
    done: NDArray[np.bool_]
    rect: NDArray[np.int64]         # (M, 4): i_lo, height, j_lo, width
    why: NDArray[np.int64]          # 0: may retire; LEAVE, WIDE, DEADLOCK (no mode holds)
    parent: NDArray[np.int64]       # edges into this level
    child: NDArray[np.int64]


def _normalise(box: NDArray[np.float64], rho: float) -> tuple[NDArray[np.float64],
                                                             NDArray[np.bool_]]:
    """Drop the part inside the goal disc (r ≤ ρ has stopped) and wrap v: (box, done)."""
    out = box.copy()
    done = out[:, 1] <= rho
    out[:, 0] = np.maximum(out[:, 0], rho)
    width = out[:, 3] - out[:, 2]
    full = ~(width < 2.0 * math.pi)
    lo = math.pi - np.mod(math.pi - out[:, 2], 2.0 * math.pi)
    out[:, 2] = np.where(full, -math.pi, lo)
    out[:, 3] = np.where(full, math.pi, lo + width)
    return out, done


def _rectangles(cells: Cells, box: NDArray[np.float64]) -> tuple[NDArray[np.int64],
                                                               NDArray[np.int64]]:
    """The rectangle of cells covering each box, and why it cannot retire (0: it can)."""
    r_edges, n_v = cells.r_edges, cells.n_v
    i_lo = np.searchsorted(r_edges, box[:, 0], side="right") - 1
    i_hi = np.searchsorted(r_edges, box[:, 1], side="right") - 1
    j_lo = columns(box[:, 2], n_v)
    j_hi = np.where(box[:, 3] - box[:, 2] >= 2.0 * math.pi, j_lo + n_v - 1,
                    columns(box[:, 3], n_v))
    height, width = i_hi - i_lo + 1, np.minimum(j_hi - j_lo + 1, n_v)
    leave = box[:, 1] >= r_edges[-1]
    wide = (height > MAX_ROWS) | (width > MAX_COLUMNS)
    why = np.where(leave, LEAVE, np.where(wide, WIDE, 0))
    rect = np.stack([np.minimum(i_lo, r_edges.size - 2), height, np.mod(j_lo, n_v), width],
                    axis=1)
    return rect, why


def _merge(root: NDArray[np.int64], box: NDArray[np.float64], plane: NDArray[np.float64],
           done: NDArray[np.bool_], parent: NDArray[np.int64]
           ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
                      NDArray[np.bool_], NDArray[np.int64], NDArray[np.int64]]:
    """Merge the moving boxes of a group (``root``: any key, such as root cell and mode)
    with more than MAX_PIECES into MAX_PIECES hulls of boxes neighbouring in r (sorted by
    their middle; v unwrapped next to the first box of each hull; their plane boxes into
    the plane hull).  Returns (group, box, plane, done, edge parent, edge child) of the
    new level."""
    moving = np.flatnonzero(~done)
    count = np.bincount(root[moving], minlength=int(root.max(initial=-1)) + 1)
    order = moving[np.lexsort((box[moving, 0] + box[moving, 1], root[moving]))]
    start = np.r_[0, np.cumsum(count)][root[order]]
    rank = np.arange(order.size) - start
    group = (rank * MAX_PIECES) // np.maximum(count[root[order]], MAX_PIECES)
    key = np.full(root.size, -1, dtype=np.int64)
    key[order] = root[order] * MAX_PIECES + group
    done_at = np.flatnonzero(done)
    moving_keys, slot = np.unique(key[order], return_inverse=True)
    hull = np.empty((moving_keys.size, 4))
    hull[:, 0::2], hull[:, 1::2] = np.inf, -np.inf
    lo_v = box[order, 2]
    first = np.full(moving_keys.size, np.nan)
    first[slot[::-1]] = lo_v[::-1]
    shift = 2.0 * math.pi * np.round((lo_v - first[slot]) / (2.0 * math.pi))
    np.minimum.at(hull[:, 0], slot, box[order, 0])
    np.maximum.at(hull[:, 1], slot, box[order, 1])
    np.minimum.at(hull[:, 2], slot, lo_v - shift)
    np.maximum.at(hull[:, 3], slot, box[order, 3] - shift)
    plane_hull = np.empty((moving_keys.size, 4))
    plane_hull[:, 0::2], plane_hull[:, 1::2] = np.inf, -np.inf
    for k, at in enumerate((np.minimum.at, np.maximum.at) * 2):
        at(plane_hull[:, k], slot, plane[order, k])
    index = np.empty(root.size, dtype=np.int64)
    index[order] = slot
    index[done_at] = moving_keys.size + np.arange(done_at.size)
    new_root = np.concatenate([moving_keys // MAX_PIECES, root[done_at]])
    new_box = np.concatenate([hull, box[done_at]])
    new_plane = np.concatenate([plane_hull, plane[done_at]])
    new_done = np.concatenate([np.zeros(moving_keys.size, dtype=bool), done[done_at]])
    edges = np.unique(np.stack([parent, index], axis=1), axis=0)
    return new_root, new_box, new_plane, new_done, edges[:, 0], edges[:, 1]


@dataclass(frozen=True)
class Tree:
    """The boxes of every sample from every root cell (see the module docstring).

    Attributes
    ----------
    cells : Cells
        The root cells.
    levels : list of _Level
        Sample 1 … STEPS (level 0, the cells themselves, is implicit).
    root_modes : numpy.ndarray of int
        Modes possible on each root cell.
    """

    cells: Cells
    levels: list[_Level]
    root_modes: NDArray[np.int64]

    @classmethod
    def grow(cls, cells: Cells, pieces: Pieces, speeds: list[tuple[float, float]], dt: float,
             bound: float, goal_radius: float, integrator: str, samples: int, *,
             steps: int = STEPS, first: int | None = None, previous: int = -1) -> Tree:
        """Enclose ``steps`` samples from every cell under the law whose guard pieces
        ``pieces`` gives (modes at ``speeds``, (u1 R_min/s, u2 rad/s) per mode);
        ``first``: that mode alone at the first sample; ``previous``: the mode before the
        first sample (−1: none)."""
        n = cells.r0.size
        n_modes = len(speeds)
        root = np.arange(n)
        mode = np.full(n, previous, dtype=np.int64)
        box = np.stack([cells.r0, cells.r1, cells.v0, cells.v1], axis=1)
        plane = plane_of_polar(box)
        done = np.zeros(n, dtype=bool)
        levels: list[_Level] = []
        root_modes = np.ones(n, dtype=np.int64)
        stuck = np.zeros(n, dtype=bool)
        for level in range(steps):
            # in a deep tree, a box that leaves the grid or covers too many cells is not
            # grown further: its bound is NEVER (sound; it would mostly spread)
            moving = np.flatnonzero(~done & ~stuck)
            possible, piece = pieces(box[moving, 0], box[moving, 1], box[moving, 2],
                                     box[moving, 3], level == 0, mode[moving])
            if levels:  # no guard holds: SAFE, the output off; it never arrives
                levels[-1].why[moving[~possible.any(axis=1)]] = DEADLOCK
            if level == 0:
                root_modes = possible.sum(axis=1)
                if first is not None:
                    possible = np.zeros_like(possible)
                    possible[:, first] = True
                    piece[:, first] = box[moving]
            parents, polars, planes, modes = [], [], [], []
            for g, (u1, u2) in enumerate(speeds):
                sel = np.flatnonzero(possible[:, g])
                if sel.size == 0:
                    continue
                p, p_plane = intersect(piece[sel, g], plane[moving[sel]])
                moved = enclose(p[:, 0], np.maximum(p[:, 1], p[:, 0]), p[:, 2],
                                np.maximum(p[:, 3], p[:, 2]), u1, u2, dt, bound,
                                integrator=integrator, samples=samples)
                polar, moved_plane = intersect(
                    np.stack([moved.r_lo, moved.r_hi, moved.v_lo, moved.v_hi], axis=1),
                    enclose_plane(p_plane, u1, u2, dt, bound, integrator=integrator))
                parents.append(moving[sel])
                modes.append(np.full(sel.size, g, dtype=np.int64))
                polars.append(polar)
                planes.append(moved_plane)
            parent = np.concatenate(parents) if parents else np.zeros(0, np.int64)
            raw = np.concatenate(polars) if polars else np.zeros((0, 4))
            raw_plane = np.concatenate(planes) if planes else np.zeros((0, 4))
            raw_mode = np.concatenate(modes) if modes else np.zeros(0, np.int64)
            new_box, new_done = _normalise(raw, goal_radius)
            group, new_box, new_plane, new_done, e_parent, e_child = _merge(
                root[parent] * n_modes + raw_mode, new_box, raw_plane, new_done, parent)
            new_root, new_mode = group // n_modes, group % n_modes
            rect, why = _rectangles(cells, new_box)
            levels.append(_Level(new_root, new_mode, new_box, new_done, rect, why, e_parent,
                                 e_child))
            root, mode, box, plane, done = new_root, new_mode, new_box, new_plane, new_done
            stuck = ((why == LEAVE) | (why == WIDE)) & (steps > STEPS)
            if not (~done & ~stuck).any():
                break
        return cls(cells, levels, root_modes)

    @property
    def size(self) -> int:
        """Boxes over all samples."""
        return sum(level.root.size for level in self.levels)

    def bounds(self, grid_values: NDArray[np.int64]) -> NDArray[np.int64]:
        """Bound (samples) from each root cell given the bounds of the grid's cells (goal
        row 0, NEVER where not certified): (n_r, n_v), or (M, n_r, n_v) per mode of the
        sample before (for a law with hysteresis)."""
        per_mode = grid_values.ndim == 3
        tables = ([RangeMax(g) for g in grid_values] if per_mode else [RangeMax(grid_values)])
        after: NDArray[np.int64] | None = None
        for depth in range(len(self.levels), 0, -1):
            lev = self.levels[depth - 1]
            r = lev.rect
            best = np.full(lev.root.size, NEVER, dtype=np.int64)
            for m, table in enumerate(tables):
                at = np.flatnonzero(lev.mode == m) if per_mode else np.arange(lev.root.size)
                best[at] = table.query(r[at, 0], r[at, 1], r[at, 2], r[at, 3])
            retire = np.where(lev.why == 0, np.minimum(depth + best, NEVER), NEVER)
            value = np.where(lev.done, depth, retire)
            if after is not None:
                nxt = self.levels[depth]
                worst = np.full(lev.root.size, -1, dtype=np.int64)
                np.maximum.at(worst, nxt.parent, after[nxt.child])
                go_on = np.where(worst >= 0, worst, NEVER)
                value = np.where(lev.done, depth, np.minimum(retire, go_on))
            after = value
        first = self.levels[0]
        out = np.full(self.cells.r0.size, -1, dtype=np.int64)
        assert after is not None
        np.maximum.at(out, first.parent, after[first.child])
        return np.where(out >= 0, out, NEVER)

    def why(self) -> NDArray[np.int64]:
        """Per root, the worst reason a box of its tree could not retire (0: none)."""
        out = np.zeros(self.cells.r0.size, dtype=np.int64)
        for lev in self.levels:
            np.maximum.at(out, lev.root, np.where(lev.done, 0, lev.why))
        return out


def solve(trees: dict[int, list[Tree]], cells: Cells, limit: int,
          n_modes: int) -> dict[int, NDArray[np.int64]]:
    """Least bounds (samples) of ``cells`` by value iteration from the goal disc, each
    root taking the best of the trees grown from it (NEVER where not certified within
    ``limit`` samples).

    ``trees`` by the mode of the sample before their roots: ``{-1: [...]}`` alone for a
    memoryless law (any mode before), else also one entry per mode 0 … n_modes − 1 (a
    box retires on the bounds of the cells given the mode that moved it there).
    """
    value = {p: np.full(cells.r0.size, NEVER, dtype=np.int64) for p in trees}
    index = {p: [(t.cells.rows - 1) * cells.n_v + t.cells.cols for t in ts]
             for p, ts in trees.items()}
    memoryless = set(trees) == {-1}
    for _ in range(limit + 1):
        grid = (cells.on_grid(value[-1], 0) if memoryless else
                np.stack([cells.on_grid(value[m], 0) for m in range(n_modes)]))
        new = {p: v.copy() for p, v in value.items()}
        for p, ts in trees.items():
            for tree, at in zip(ts, index[p], strict=True):
                new[p][at] = np.minimum(new[p][at], tree.bounds(grid))
        if all(np.array_equal(new[p], value[p]) for p in trees):
            break
        value = new
    return {p: np.where(v <= limit, v, NEVER) for p, v in value.items()}


def self_dependent(tree: Tree) -> NDArray[np.bool_]:
    """Roots with a box still moving at the last sample whose rectangle holds the root's
    own cell: they need a deeper tree to be certified."""
    cells, last = tree.cells, tree.levels[-1]
    rect, row, col = last.rect, cells.rows[last.root], cells.cols[last.root]
    inside = ((rect[:, 0] <= row) & (row < rect[:, 0] + rect[:, 1])
              & (np.mod(col - rect[:, 2], cells.n_v) < rect[:, 3]) & ~last.done)
    out = np.zeros(cells.r0.size, dtype=bool)
    out[last.root[inside]] = True
    return out
