"""Worst-case reachability of a guard-set law under bounded noise: the certificate.

**What is certified.**  The sampled closed loop of a controller with a guard layout,
relative to a fixed goal, in the state (r, v) (:mod:`analysis.certify_enclosure`), with
the schedule's reference s0 fixed (a threshold law depends on it; a law over distances,
as :func:`synthesize` makes, does not), the modes' velocities of the controller file,
the chosen integrator and additive process noise bounded by a on each of x, y and θ after
every driven sample (the robot's uniform noise of amplitude a is such a noise; so is any
adversary that chooses it within the bound, a constant bias included).  The mode is
decided at each sample on the true pose (no observation noise, no latency, no dwell) and
held for one sample; the goal is reached when s ≤ the goal radius at a sample.

**The abstraction.**  A grid of cells r0 ≤ r < r1, v0 < v ≤ v1 (row 0 is the goal disc).
From each cell a tree of boxes is grown sample by sample (:mod:`analysis.certify_tree`):
a box is split into the pieces where each guard may hold, evaluated on the whole box
(:mod:`analysis.certify_modes`: a box that straddles a guard takes either mode), and each
piece is moved by its mode through a rigorous enclosure of one held sample with the
noise included, kept both in (r, v) and in the goal's plane coordinates and intersected
(:mod:`analysis.certify_plane`).  A box that may retire is covered by a rectangle of
grid cells; a cell is **certified** with a bound of n samples when every branch of its
tree arrives in the goal disc, or retires on certified cells, within n samples.  The
least bounds are computed by value iteration from the goal disc (each iterate is a valid
bound); a cell whose tree keeps returning to itself gets a deeper tree.  Certified cells
with n·dt ≤ T form the certified region: **from every start in it, under every
admissible disturbance, the closed loop reaches the goal disc within n·dt ≤ T.**  Sound
up to floating-point rounding (a 1e-9 slack) and for the stated model; the grid, the
merging of boxes and the finite trees only make it conservative.

**What is not.**  Every other cell is *failing* when the noise-free loop (an admissible
disturbance) from its centre does not reach within T — a witness that the cell holds a
failing start — and *uncertain* otherwise, with the reason the abstraction gave:
``may leave`` (a box leaves the grid), ``may deadlock`` (a box reaches a place where no
guard holds, or the tree gave no proof), ``may chatter`` (the same, on a cell where
several modes are possible), ``wide`` (a box covers more cells than a rectangle may) or
``horizon`` (certified, but only within more than T).  An uncertain cell is not a
counterexample: it may reach from every start under every disturbance, beyond what the
abstraction proves.

**Synthesis.**  Policy improvement on the same abstraction (:func:`synthesize`): a law
given cell by cell (:func:`certified_layout`, a layout over distances), improved where
a different first mode proves a bound, and certified from scratch each round — sound
whatever the search did; the best law found, not a proven optimum.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.certify_modes import mode_pieces
from analysis.certify_tree import (
    CHATTER,
    DEADLOCK,
    NEVER,
    STEPS,
    Cells,
    Tree,
    self_dependent,
    solve,
)
from hybrid.checks import check_choice, check_int, check_number
from hybrid.controller import Controller
from hybrid.guards import LAYOUTS, Bound, Cell, Guard, Layout
from hybrid.robot import INTEGRATORS

__all__ = [
    "REASONS",
    "STATUSES",
    "Certificate",
    "CertifyGrid",
    "certified_layout",
    "certify",
    "synthesize",
]

_LOG = logging.getLogger(__name__)

#: Cell statuses, by code.
STATUSES: Final = ("certified", "uncertain", "failing", "goal")
#: Why a cell is not certified, by code (0: it is; the codes of
#: :mod:`analysis.certify_graph`).
REASONS: Final = ("", "may leave", "may deadlock", "may chatter", "wide")


@dataclass(frozen=True)
class CertifyGrid:
    """The grid of (r, v) cells and the start set its share is reported on.

    Parameters
    ----------
    start_radius : float
        The start set: goal radius < r ≤ this, every v (R_min).
    margin : float
        The grid reaches this far beyond the start set (R_min): an enclosure beyond it
        ``may leave``.
    dr : float
        Cell size in r, R_min.
    n_v : int
        Cells in v over (−π, π].
    samples : int
        Exact evaluations per axis of each cell's enclosure (m² per cell and mode).
    """

    start_radius: float = 12.0
    margin: float = 1.0
    dr: float = 0.1
    n_v: int = 180
    samples: int = 6

    def __post_init__(self) -> None:
        check_number("start_radius", self.start_radius, (0.0, 1e4), low_open=True)
        check_number("margin", self.margin, (0.0, 1e4))
        check_number("dr", self.dr, (1e-4, 10.0))
        check_int("n_v", self.n_v, 8, 100_000)
        check_int("samples", self.samples, 2, 64)

    def r_edges(self, goal_radius: float) -> NDArray[np.float64]:
        """Row edges, R_min: 0, the goal radius, then every ``dr`` to the outer edge."""
        rows = math.ceil((self.start_radius + self.margin - goal_radius) / self.dr)
        return np.concatenate([[0.0], goal_radius + self.dr * np.arange(rows + 1)])

    def v_fractions(self) -> NDArray[np.float64]:
        """Column edges as multiples of π (the exact numbers a guard's bound stores)."""
        return -1.0 + 2.0 * np.arange(self.n_v + 1) / self.n_v

    def refined(self, factor: int) -> CertifyGrid:
        """The grid with cells ``factor`` times smaller on each axis."""
        return CertifyGrid(self.start_radius, self.margin, self.dr / factor, self.n_v * factor,
                           self.samples)

    def to_dict(self, goal_radius: float) -> dict[str, Any]:
        """``{"start_radius", "margin", "dr", "n_r", "n_v", "dv_deg", "samples", "cells"}``."""
        n_r = self.r_edges(goal_radius).size - 1
        return {"start_radius": self.start_radius, "margin": self.margin, "dr": self.dr,
                "n_r": n_r, "n_v": self.n_v, "dv_deg": 360.0 / self.n_v,
                "samples": self.samples, "cells": n_r * self.n_v}


@dataclass(frozen=True)
class Certificate:
    """The certified region of a controller on a grid (see the module docstring).

    Attributes
    ----------
    controller : Controller
        The law certified.
    bound : float
        Noise bound a, R_min and rad per sample.
    s0 : float
        The schedule's reference distance, R_min.
    horizon : float
        Time bound T, s.
    integrator : str
        The kinematic step certified.
    grid : CertifyGrid
        The cells.
    steps : numpy.ndarray, (n_r, n_v)
        Certified bound on the samples to reach from each cell (row 0: 0, the goal
        disc; :data:`NEVER` where not certified).
    status : numpy.ndarray, (n_r, n_v)
        Index into :data:`STATUSES`.
    reason : numpy.ndarray, (n_r, n_v)
        Index into :data:`REASONS`.
    wall_s : float
        Time to compute, s (for a synthesis: the whole search).
    """

    controller: Controller
    bound: float
    s0: float
    horizon: float
    integrator: str
    grid: CertifyGrid
    steps: NDArray[np.int64]
    status: NDArray[np.int64]
    reason: NDArray[np.int64]
    wall_s: float
    modes: NDArray[np.intp] | None = field(default=None, repr=False)

    @property
    def r_edges(self) -> NDArray[np.float64]:
        """Row edges, R_min."""
        return self.grid.r_edges(self.controller.goal_radius)

    @property
    def v_edges(self) -> NDArray[np.float64]:
        """Column edges, rad."""
        return math.pi * self.grid.v_fractions()

    def start_weights(self) -> NDArray[np.float64]:
        """(n_r, n_v): each cell's share of the start set (see :meth:`start_weights_of`)."""
        return self.start_weights_of(self.grid, self.controller.goal_radius)

    @staticmethod
    def start_weights_of(grid: CertifyGrid, goal_radius: float) -> NDArray[np.float64]:
        """(n_r, n_v): each cell's share of the start set, by area of the plane (a start
        drawn uniformly from the annulus goal radius < r ≤ start radius, heading uniform)."""
        edges = np.minimum(grid.r_edges(goal_radius), grid.start_radius)
        area = np.diff(edges**2)
        area[0] = 0.0
        weights = np.repeat(area[:, None], grid.n_v, axis=1)
        return weights / weights.sum()

    @property
    def certified_share(self) -> float:
        """Share of the start set in certified cells."""
        return float((self.start_weights() * (self.status == 0)).sum())

    def counts(self) -> dict[str, int]:
        """Cells of the start set by status ``{"certified", "uncertain", "failing"}``."""
        inside = self.start_weights() > 0.0
        return {name: int(((self.status == code) & inside).sum())
                for code, name in enumerate(STATUSES[:3])}

    def reasons(self) -> dict[str, int]:
        """Uncertain cells of the start set by reason."""
        inside = (self.start_weights() > 0.0) & (self.status == 1)
        return {REASONS[code]: int(((self.reason == code) & inside).sum())
                for code in range(1, len(REASONS)) if ((self.reason == code) & inside).any()}

    @property
    def region_hash(self) -> str:
        """SHA-256 of the grid and the certified cells: names this exact region."""
        digest = hashlib.sha256()
        digest.update(repr((self.grid, self.bound, self.s0, self.horizon,
                            self.integrator)).encode())
        digest.update(np.ascontiguousarray(self.status == 0).tobytes())
        return digest.hexdigest()

    def table(self) -> list[dict[str, Any]]:
        """One row per cell: r and v bounds, whether it is in the start set, status, reason,
        bound on the time to reach."""
        r, v, dt = self.r_edges, self.v_edges, self.controller.sample_time
        inside = self.start_weights() > 0.0
        out = []
        for i in range(1, r.size - 1):
            for j in range(self.grid.n_v):
                n = int(self.steps[i, j])
                out.append({"r_lo": float(r[i]), "r_hi": float(r[i + 1]),
                            "v_lo": float(v[j]), "v_hi": float(v[j + 1]),
                            "start_set": bool(inside[i, j]), "status": STATUSES[self.status[i, j]],
                            "reason": REASONS[self.reason[i, j]],
                            "time_bound_s": n * dt if n < NEVER else None})
        return out

    def to_dict(self) -> dict[str, Any]:
        """The certificate as JSON-ready data (the ``certify --json`` result)."""
        reach = self.steps[(self.status == 0) & (self.start_weights() > 0)]
        return {
            "bound": self.bound, "s0": self.s0, "integrator": self.integrator,
            "certified_share": self.certified_share,
            "start_set": {"r_min": self.controller.goal_radius,
                          "r_max": self.grid.start_radius, "v": "all",
                          "measure": "area of the plane, heading uniform"},
            "grid": self.grid.to_dict(self.controller.goal_radius),
            "cells": self.counts(), "reasons": self.reasons(),
            "horizon": self.horizon,
            "worst_time_bound_s": (float(reach.max() * self.controller.sample_time)
                                   if reach.size else None),
            "region_hash": self.region_hash, "wall_s": self.wall_s,
            "controller": {"name": self.controller.name, "layout": self.controller.layout.name,
                           "content_hash": self.controller.content_hash},
        }

    def evidence(self) -> dict[str, Any]:
        """The certificate as a controller evidence record (metric ``certified_share``)."""
        return {"metric": "certified_share", "value": self.certified_share,
                "source": "analysis.certify.certify",
                "note": f"region {self.region_hash}",
                "conditions": {"bound": self.bound, "noise": "bounded, each of x, y, theta",
                               "s0": self.s0, "horizon_s": self.horizon,
                               "integrator": self.integrator,
                               "start_radius": self.grid.start_radius,
                               "dr": self.grid.dr, "n_v": self.grid.n_v,
                               "samples": self.grid.samples,
                               "layout_hash": self.controller.law_hash}}


def _check(ctrl: Controller, bound: float, s0: float, horizon: float,
           integrator: str) -> None:
    if not isinstance(ctrl.layout, Layout):
        raise ValueError(f"layout {ctrl.layout.name!r} is a look-ahead on the planner's optimal "
                         f"time, not guard sets: it cannot be certified on cells (certify a "
                         f"threshold layout, or --synthesize one)")
    check_number("bound", bound, (0.0, 1.0))
    check_number("s0", s0, (0.0, 1e4), low_open=True)
    check_number("horizon", horizon, (0.0, 1e5), low_open=True)
    check_choice("integrator", integrator, INTEGRATORS)


def _statuses(ctrl: Controller, cells: Cells, value: NDArray[np.int64],
              reason: NDArray[np.int64], s0: float, horizon: float, integrator: str
              ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """(steps, status, reason) on the whole grid; failing cells by a noise-free witness."""
    from analysis.certify_check import reaches

    certified = reason == 0
    failing = np.zeros_like(certified)
    todo = np.flatnonzero(~certified)
    if todo.size:
        r = 0.5 * (cells.r0[todo] + cells.r1[todo])
        v = 0.5 * (cells.v0[todo] + cells.v1[todo])
        failing[todo] = ~reaches(ctrl, r, v, s0, horizon, integrator=integrator)
    status = np.where(certified, 0, np.where(failing, 2, 1))
    return cells.on_grid(value, 0), cells.on_grid(status, 3), cells.on_grid(reason, 0)


#: Samples of the deeper trees grown from cells that a short tree does not get out of.
DEEP_STEPS: Final = 5 * STEPS


@dataclass(frozen=True)
class _Problem:
    """What a certificate is computed for: the law's layout, the modes by name, the noise
    bound, the schedule's reference, the step and the grid."""

    ctrl: Controller
    names: tuple[str, ...]
    bound: float
    s0: float
    integrator: str
    grid: CertifyGrid
    cells: Cells

    @classmethod
    def of(cls, ctrl: Controller, bound: float, s0: float, integrator: str,
           grid: CertifyGrid) -> _Problem:
        cells = Cells.of(grid.r_edges(ctrl.goal_radius), math.pi * grid.v_fractions())
        return cls(ctrl, tuple(ctrl.modes), bound, s0, integrator, grid, cells)

    def tree(self, layout: Layout, cells: Cells, *, first: int | None = None,
             steps: int = STEPS, previous: int = -1) -> Tree:
        """The tree of pieces of ``layout`` from ``cells``; ``first``: the mode (index in
        :attr:`names`) taken at the first sample; ``previous``: the mode before it (−1:
        none, or any for a law without hysteresis)."""
        ctrl, names = self.ctrl, self.names
        column = np.array([names.index(g.mode) for g in layout.guards])
        speeds = [(ctrl.modes[n].u1, ctrl.modes[n].u2) for n in names]
        h = ctrl.hysteresis

        def on_modes(got: NDArray[np.bool_], piece: NDArray[np.float64]
                     ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
            possible = np.zeros((got.shape[0], len(names)), dtype=bool)
            out = np.zeros((got.shape[0], len(names), 4))
            possible[:, column], out[:, column] = got, piece
            return possible, out

        def pieces(r0: NDArray[np.float64], r1: NDArray[np.float64], v0: NDArray[np.float64],
                   v1: NDArray[np.float64], on_cells: bool, before: NDArray[np.int64]
                   ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
            narrow = on_modes(*mode_pieces(layout, ctrl.schedule, 0.0, self.s0, r0, r1, v0,
                                           v1, cells=on_cells))
            if h == 0.0:
                return narrow
            # hysteresis: the mode before is kept inside its guard widened by h; another
            # mode is taken only inside its own guard
            wide = on_modes(*mode_pieces(layout, ctrl.schedule, h, self.s0, r0, r1, v0, v1,
                                         cells=on_cells))
            kept = before[:, None] == np.arange(len(names))[None, :]
            return (np.where(kept, wide[0], narrow[0]),
                    np.where(kept[:, :, None], wide[1], narrow[1]))

        return Tree.grow(cells, pieces, speeds, ctrl.sample_time, self.bound, ctrl.goal_radius,
                         self.integrator, self.grid.samples, first=first, steps=steps,
                         previous=previous)

    def solve(self, layout: Layout, limit: int) -> tuple[NDArray[np.int64], Tree]:
        """Certified bounds (samples) of every cell under ``layout`` from a start (no mode
        before), deepening the trees of the cells a short one does not get out of; and the
        start's short tree.  A law with hysteresis is solved on cells × the mode before."""
        before = [-1] if self.ctrl.hysteresis == 0.0 else [-1, *range(len(self.names))]
        trees = {p: [self.tree(layout, self.cells, previous=p)] for p in before}
        value = solve(trees, self.cells, limit, len(self.names))
        deepened = 0
        for p in before:
            short = trees[p][0]   # deeper only where no box of the short tree is stuck
            deep = np.flatnonzero((value[p] >= NEVER) & self_dependent(short)
                                  & (short.why() == 0))
            if deep.size:
                trees[p].append(self.tree(layout, self.cells.subset(deep), steps=DEEP_STEPS,
                                          previous=p))
                deepened += deep.size
        if deepened:
            value = solve(trees, self.cells, limit, len(self.names))
        tree = trees[-1][0]
        _LOG.info("%s: %d boxes, %d cells deepened, %d certified", layout.name,
                  sum(t.size for ts in trees.values() for t in ts), deepened,
                  int((value[-1] < NEVER).sum()))
        return value[-1], tree


def _reasons(tree: Tree, value: NDArray[np.int64]) -> NDArray[np.int64]:
    """Reason code per cell (0: certified); see the module docstring."""
    why = tree.why()
    return np.where(value < NEVER, 0, np.where(why > 0, why, np.where(
        tree.root_modes > 1, CHATTER, DEADLOCK)))


def certify(ctrl: Controller, bound: float, *, s0: float = 10.0, horizon: float = 120.0,
            grid: CertifyGrid | None = None, integrator: str = "euler") -> Certificate:
    """Certify the controller's guard layout under noise bounded by ``bound``.

    Parameters
    ----------
    ctrl : Controller
        A controller with a threshold layout.
    bound : float
        Noise bound a on each of x, y (R_min) and θ (rad) per sample, ≥ 0.
    s0 : float, optional
        The schedule's reference distance, R_min (the distance when the goal was set).
    horizon : float, optional
        Time bound T, s.
    grid : CertifyGrid, optional
        The cells (default :class:`CertifyGrid`).
    integrator : {"euler", "exact"}, optional
        The plant's kinematic step.

    Returns
    -------
    Certificate
    """
    _check(ctrl, bound, s0, horizon, integrator)
    grid = grid or CertifyGrid()
    t0 = time.perf_counter()
    problem = _Problem.of(ctrl, bound, s0, integrator, grid)
    assert isinstance(ctrl.layout, Layout)
    value, tree = problem.solve(ctrl.layout, math.floor(horizon / ctrl.sample_time))
    steps, status, reason = _statuses(ctrl, problem.cells, value, _reasons(tree, value), s0,
                                      horizon, integrator)
    return Certificate(ctrl, bound, s0, horizon, integrator, grid, steps, status, reason,
                       time.perf_counter() - t0)


def certified_layout(grid: CertifyGrid, goal_radius: float, mode_of: NDArray[np.intp],
                     names: Sequence[str]) -> Layout:
    """Guard cells of a law given cell by cell: ``mode_of`` (n_r, n_v) indexes ``names``.

    A layout over distances: row i covers s ∈ [r_i, r_{i+1}) R_min (the last row to
    infinity: beyond the grid the law acts as on its outer row), column j covers
    v ∈ (v_j, v_{j+1}]; consecutive columns of one mode merge into one guard cell,
    consecutive equal rows into one row.  Its bounds do not depend on the threshold, so
    the law does not depend on the schedule or on s0.
    """
    ratio = grid.r_edges(goal_radius)
    fractions = grid.v_fractions()
    cells: dict[str, list[Cell]] = {n: [] for n in names}
    start = 0
    for i in range(1, mode_of.shape[0] + 1):
        if i < mode_of.shape[0] and np.array_equal(mode_of[i], mode_of[start]):
            continue
        r_hi = ratio[i] if i < mode_of.shape[0] else math.inf
        row = mode_of[start]
        edges = np.flatnonzero(np.diff(row)) + 1
        for a, b in zip(np.r_[0, edges], np.r_[edges, row.size], strict=True):
            cells[names[row[a]]].append(Cell(Bound(float(fractions[a]), 0.0, False),
                                             Bound(float(fractions[b]), 0.0, True),
                                             float(ratio[start]), float(r_hi)))
        start = i
    return Layout("certified", tuple(Guard(n, tuple(c)) for n, c in cells.items() if c),
                  "Synthesised on the certificate's abstraction: in each cell of its grid "
                  "a mode under which every admissible disturbance reaches the goal.",
                  distance=True)


#: Rounds of policy improvement in :func:`synthesize`.
ROUNDS: Final = 6


def synthesize(ctrl: Controller, bound: float, *, s0: float = 10.0, horizon: float = 120.0,
               grid: CertifyGrid | None = None, integrator: str = "euler",
               rounds: int = ROUNDS) -> tuple[Controller, Certificate]:
    """A law over the grid's cells that certifies a large region, and its certificate.

    Policy improvement on the abstraction: start from the best of the controller's own
    layout, the built-in layouts and the time-optimal law (each taken at every cell's
    centre); certify it; in every cell not certified try each mode at the
    first sample (the law thereafter) and take the one with the best bound that the
    certified cells prove; certify the new law in full; stop when the certified share no
    longer grows, keeping the best law.  Each law is certified from scratch, so the
    result is sound whatever the search did; it is the best law found, not a proven
    optimum.  Where a starting layout's own guard sets certify more than every law found
    cell by cell, that layout is returned: the result certifies at least as much as
    each law it started from.

    Returns
    -------
    (Controller, Certificate)
        The controller with the synthesised layout (``layout.name == "certified"``, no
        hysteresis) or the starting layout that certified more, and its certificate
        (computed on the exported guard cells).
    """
    _check(ctrl, bound, s0, horizon, integrator)
    t0 = time.perf_counter()
    grid = grid or CertifyGrid()
    # laws given cell by cell have no hysteresis
    problem = _Problem.of(ctrl.replace(hysteresis=0.0), bound, s0, integrator, grid)
    cells, layout, limit = problem.cells, ctrl.layout, math.floor(horizon / ctrl.sample_time)
    assert isinstance(layout, Layout)
    names = problem.names
    weights = Certificate.start_weights_of(grid, ctrl.goal_radius)[cells.rows, cells.cols]

    def share_of(policy: NDArray[np.intp]) -> tuple[float, NDArray[np.int64], Layout]:
        law = _table_layout(grid, ctrl.goal_radius, cells, policy, names)
        value, _ = problem.solve(law, limit)
        return float(weights[value < NEVER].sum()), value, law

    laws = _starting_laws(ctrl, names)
    starts = {what: _policy_of(law_ctrl, cells, names, s0) for what, law_ctrl in laws.items()}
    tried = {what: (share_of(p), p) for what, p in starts.items()}
    start = max(tried, key=lambda what: tried[what][0][0])
    (best_share, value, law), policy = tried[start]
    best_policy = policy
    _LOG.info("synthesis starts from %s (certified share %.4f)", start, best_share)
    for round_ in range(rounds):
        todo = np.flatnonzero(value >= NEVER)
        grid_values = cells.on_grid(value, 0)
        bound_now = np.full(todo.size, NEVER, dtype=np.int64)
        choice = policy[todo].copy()
        for m in range(len(names)):
            got = problem.tree(law, cells.subset(todo), first=m).bounds(grid_values)
            better = got < bound_now
            bound_now, choice = np.where(better, got, bound_now), np.where(better, m, choice)
        take = bound_now <= limit
        if not take.any():
            break
        policy = policy.copy()
        policy[todo[take]] = choice[take]
        share, value, law = share_of(policy)
        _LOG.info("synthesis round %d: %d cells changed, certified share %.4f", round_,
                  int(take.sum()), share)
        if share <= best_share:
            break
        best_policy, best_share = policy, share
    law = _table_layout(grid, ctrl.goal_radius, cells, best_policy, names)
    new = ctrl.replace(layout=law, hysteresis=0.0, name=f"{ctrl.name}-certified",
                       description=law.description, evidence=())
    def certified(law_ctrl: Controller) -> Certificate:
        return certify(law_ctrl, bound, s0=s0, horizon=horizon, grid=grid,
                       integrator=integrator)

    best = (new, certified(new))
    for what, law_ctrl in laws.items():  # a layout's own law may certify more than its table
        if isinstance(law_ctrl.layout, Layout):
            cert = certified(law_ctrl)
            if cert.certified_share > best[1].certified_share:
                _LOG.info("no law cell by cell certified more than %s (%.4f)", what,
                          cert.certified_share)
                best = (law_ctrl, cert)
    return best[0], dataclasses.replace(best[1], wall_s=time.perf_counter() - t0)


def _starting_laws(ctrl: Controller, names: Sequence[str]) -> dict[str, Controller]:
    """The laws a synthesis starts from: the controller's own and, on the paper's three
    modes, the built-in layouts and the time-optimal law (without hysteresis)."""
    laws = {"the controller's layout": ctrl}
    if {"S+", "S-", "R"} <= set(names):
        laws |= {f"layout {name}": ctrl.replace(layout=name) for name in LAYOUTS}
        laws["the time-optimal law"] = ctrl.replace(layout="synthesis", hysteresis=0.0)
    return laws


def _table_layout(grid: CertifyGrid, goal_radius: float, cells: Cells,
                  policy: NDArray[np.intp], names: Sequence[str]) -> Layout:
    """The layout of a law given cell by cell (mode indices into ``names``)."""
    mode_of = cells.on_grid(policy, 0)
    mode_of[0] = mode_of[1]
    return certified_layout(grid, goal_radius, mode_of, names)


def _policy_of(ctrl: Controller, cells: Cells, names: Sequence[str],
               s0: float) -> NDArray[np.intp]:
    """The mode (index into ``names``) the controller takes at each cell's centre."""
    r, v = 0.5 * (cells.r0 + cells.r1), 0.5 * (cells.v0 + cells.v1)
    pose = np.stack([np.zeros_like(v), np.zeros_like(v), v], axis=1)
    goal = np.stack([r, np.zeros_like(r)], axis=1)
    codes = ctrl.automaton.select_codes(ctrl.observe(pose, goal, np.full(r.size, s0)))
    chosen = np.asarray(ctrl.automaton.names_of(np.minimum(codes, len(ctrl.mode_names) - 1)))
    return np.array([names.index(str(n)) for n in chosen], dtype=np.intp)
