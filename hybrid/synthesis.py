"""The ``synthesis`` guard layout: each sample takes the first mode of the fastest path.

The optimal paths partition the observation space by their first mode; this layout is
that partition.  Relative to a point goal the closed loop depends only on the distance
s (R_min units) and the deviation v (rad, (−π, π], v > 0: goal to the right), so the law
is a function of (s, v) — not of s/s0: the schedule and its s0 play no part.

**The rule.**  With T*(s, v) the time of the fastest path into the goal disc
(:func:`hybrid.disc_goals.time_to_disc`, the planner's complete time-optimal family at
the controller's mode speeds), mode m is worth

    Q_m(s, v) = Δ + T*(successor of (s, v) after holding m for one sample Δ),

the sampled-data Bellman look-ahead.  Where the optimal path's first segment lasts
longer than Δ, argmin Q_m is that segment's mode; where it is shorter, the look-ahead
picks what is best for a law that holds its mode for a whole sample.

**The table** (the form the law runs in: a bench computer needs no planner).  T* is
stored at the nodes of a grid in (log s, v) — ``n_d`` distances from just outside the
goal radius ρ to ``d_max``, ``n_v`` deviations — and interpolated bilinearly (periodic
in v); T* = 0 inside the disc, and beyond ``d_max`` the law acts as at ``d_max``.  The
first row is at ρ(1 + 10⁻⁶), not at ρ: just outside the rim T* jumps from 0 to the
time of a turn where the goal is to the side, and interpolating from the rim's 0 would
make a robot beside the disc believe it has arrived (it then chatters S+/S− along the
rim).  The table values are the planner's at the nodes (tested at random nodes); the
table's choice and the exact rule's agree except within about a cell of a boundary
where T* jumps (tested).

**Pose goals.**  For a goal with a heading φ, T* is evaluated online (no table) from the
planner's closed-form time to a pose (:func:`hybrid.disc_goals.time_to_pose`), aimed at
the arrival headings that whole samples of R can reach (:func:`heading_lattice`).  See
:meth:`SynthesisLayout.q_values`.

**Robustness to noise.**  The fastest paths are fragile: T* jumps where the goal
leaves the forward cone on the left (the robot cannot turn left), and a noisy heading
crosses that edge.  With ``spread`` σ > 0 rad, each Q is the expectation over a
deviation v + ε, ε ~ N(0, σ(s)²) (3-point Gauss–Hermite: v, v ± √3 σ(s), weights 2/3,
1/6, 1/6), which keeps the law away from the edge.  σ(s) = σ·(1 − ρ/s) fades out at
the rim: the average treats the heading error as drawn afresh at every sample, and
beside the disc that makes "S+ then S−, each with a chance to enter" look better than
the turn that really gets there (a noise-free robot then chatters along the rim, never
entering).  Goals with a heading are looked ahead at without it: averaged over headings
wider than their heading window, the look-ahead cannot aim into the window.  The
previous mode is kept while its Q is within ``hysteresis`` seconds of the best — two
modes' Q differ by at most about 2Δt, so useful values are a fraction of Δt — and for
at least ``dwell`` samples after a switch, so that noise near a boundary
does not chatter.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_choice, check_int, check_number, check_table, check_text
from hybrid.geometry import TWO_PI, wrap_pi
from hybrid.modes import ModeSet, propagate

__all__ = ["KIND", "SynthesisGrid", "SynthesisLayout", "heading_lattice", "line_turn_line",
           "successors", "synthesis_from_dict"]

#: The ``kind`` of a synthesis layout in a controller file.
KIND: Final = "synthesis"
#: The modes of the planner's family, in guard order.
SYNTHESIS_MODES: Final = ("S+", "S-", "R")
_FIELDS: Final = ("kind", "name", "description", "family", "objective", "hysteresis", "spread",
                  "dwell", "speeds", "grid", "values")
_GRID_FIELDS: Final = ("n_d", "n_v", "d_max")
#: At most this many arrival headings a pose look-ahead aims at (:func:`heading_lattice`).
LATTICE_HEADINGS: Final = 9
#: ``SOFTDUBINS_SYNTHESIS=numpy``: the NumPy choice even where the compiled one is ready.
ENGINE_VARIABLE: Final = "SOFTDUBINS_SYNTHESIS"
#: The first row of the table lies this fraction outside the goal radius.
RIM: Final = 1e-6


@dataclass(frozen=True)
class SynthesisGrid:
    """The nodes of the value table.

    Parameters
    ----------
    n_d : int
        Distances, from the goal radius to ``d_max``, geometric (≥ 2).
    n_v : int
        Deviations, uniform on [−π, π) (≥ 8).
    d_max : float
        Largest distance of the table, R_min units.
    """

    n_d: int = 48
    n_v: int = 180
    d_max: float = 32.0

    def __post_init__(self) -> None:
        check_int("grid.n_d", self.n_d, 2, 4096)
        check_int("grid.n_v", self.n_v, 8, 8192)
        object.__setattr__(self, "d_max", check_number("grid.d_max", self.d_max, (1e-3, 1e6)))

    def distances(self, goal_radius: float) -> NDArray[np.float64]:
        """Node distances, R_min units: r · (d_max/r)^(k/(n_d−1)) from r = ρ(1 + :data:`RIM`)."""
        rim = goal_radius * (1.0 + RIM)
        if not self.d_max > rim:
            raise ValueError(f"grid.d_max must exceed the goal radius {goal_radius!r}, got "
                             f"{self.d_max!r}")
        return np.asarray(rim * (self.d_max / rim) ** np.linspace(0.0, 1.0, self.n_d))

    def deviations(self) -> NDArray[np.float64]:
        """Node deviations, rad, uniform on [−π, π)."""
        return np.asarray(-math.pi + np.arange(self.n_v) * (TWO_PI / self.n_v))

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"n_d", "n_v", "d_max"}``."""
        return {"n_d": self.n_d, "n_v": self.n_v, "d_max": self.d_max}


def successors(s: NDArray[np.float64], v: NDArray[np.float64], u1: float, u2: float,
               dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(s, v) after holding velocities (u1 1/s, u2 rad/s) for ``dt`` s from (s, v): the
    exact arc from (0, 0, v) with the goal at (s, 0)."""
    pose = np.stack([np.zeros_like(s), np.zeros_like(s), v], axis=-1)
    moved = propagate(pose, u1, u2, dt)
    dx, dy = s - moved[..., 0], -moved[..., 1]
    return np.hypot(dx, dy), wrap_pi(moved[..., 2] - np.arctan2(dy, dx))


@dataclass(frozen=True, eq=False)
class SynthesisLayout:
    """The optimal synthesis as a guard layout (see the module docstring).

    Parameters
    ----------
    values : array_like, shape (n_d, n_v)
        T* at the grid's nodes, s.
    goal_radius : float
        The goal radius the values were computed for, R_min units.
    speeds : mapping of str to (float, float)
        (u1 1/s, u2 rad/s) of S+, S- and R the values were computed for; a controller
        whose modes differ refuses the layout.
    grid : SynthesisGrid
        The nodes.
    hysteresis : float, optional
        Keep the previous mode while its Q is within this many seconds of the best, s.
    spread : float, optional
        Standard deviation of the heading error each Q is averaged over far from the
        goal, rad (0: the noise-free look-ahead); it fades as 1 − ρ/s.  Point goals
        only: a goal with a heading is always looked ahead at noise-free.
    dwell : int, optional
        Keep a mode for at least this many samples after switching to it.
    family, objective : str, optional
        The planner's family (``"complete"``) and objective (``"time"``) of T*.
    name, description : str, optional
        Identification.
    """

    values: NDArray[np.float64]
    goal_radius: float
    speeds: Mapping[str, tuple[float, float]]
    grid: SynthesisGrid = SynthesisGrid()
    hysteresis: float = 0.0
    spread: float = 0.0
    dwell: int = 0
    family: str = "complete"
    objective: str = "time"
    name: str = KIND
    description: str = ("The first mode of the fastest path to the goal disc: a one-sample "
                        "look-ahead on the planner's optimal time, from a table.")

    def __post_init__(self) -> None:
        values = np.array(self.values, dtype=float)
        shape = (self.grid.n_d, self.grid.n_v)
        if values.shape != shape:
            raise ValueError(f"layout.values must have shape {shape} (grid.n_d, grid.n_v), got "
                             f"{values.shape}")
        if not np.isfinite(values).all() or (values < 0).any():
            bad = np.argwhere(~(np.isfinite(values) & (values >= 0)))[0]
            raise ValueError(f"layout.values must be finite and >= 0 s, got "
                             f"{float(values[tuple(bad)])!r} at row {bad[0]}, column {bad[1]}")
        values.setflags(write=False)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "goal_radius", check_number(
            "layout.goal_radius", self.goal_radius, (1e-6, 100.0), low_open=True))
        self.grid.distances(self.goal_radius)  # d_max > goal radius
        speeds = check_table("layout.speeds", self.speeds, SYNTHESIS_MODES, SYNTHESIS_MODES)
        object.__setattr__(self, "speeds", dict({
            m: tuple(check_number(f"layout.speeds.{m}", x) for x in _pair(m, speeds[m]))
            for m in SYNTHESIS_MODES}))
        object.__setattr__(self, "hysteresis", check_number(
            "layout.hysteresis", self.hysteresis, (0.0, 3600.0)))
        object.__setattr__(self, "spread", check_number(
            "layout.spread", self.spread, (0.0, math.pi / 2)))
        check_int("layout.dwell", self.dwell, 0, 10_000)
        check_choice("layout.family", self.family, ("complete",))
        check_choice("layout.objective", self.objective, ("time",))
        check_text("layout.name", self.name)
        check_text("layout.description", self.description, empty=True)

    @property
    def mode_names(self) -> tuple[str, ...]:
        """The modes it chooses among, in guard order."""
        return SYNTHESIS_MODES

    def replace(self, **changes: Any) -> SynthesisLayout:
        """A copy with some fields changed (for instance ``hysteresis`` or ``dwell``)."""
        return dataclasses.replace(self, **changes)

    @functools.cached_property
    def _log_d(self) -> NDArray[np.float64]:
        """log of the node distances."""
        return np.log(self.grid.distances(self.goal_radius))

    @functools.cached_property
    def _modes(self) -> ModeSet:
        """The speeds as the planner's ModeSet."""
        from hybrid.modes import Mode

        return ModeSet(*(Mode(m, *self.speeds[m]) for m in SYNTHESIS_MODES))

    def optimal_time(self, s: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
        """T*(s, v) interpolated from the table, s (0 inside the goal radius)."""
        log_d = self._log_d
        ss = np.asarray(s, dtype=float)
        ls = np.log(np.maximum(ss, self.goal_radius))
        ls = np.minimum(ls, log_d[-1])
        i = np.clip(np.searchsorted(log_d, ls, side="right") - 1, 0, log_d.size - 2)
        fu = (ls - log_d[i]) / (log_d[i + 1] - log_d[i])
        x = (np.asarray(v, dtype=float) + math.pi) * (self.grid.n_v / TWO_PI)
        j = np.floor(x)
        fv = x - j
        j = j.astype(np.intp) % self.grid.n_v
        j1 = (j + 1) % self.grid.n_v
        t = self.values
        low = (1.0 - fv) * t[i, j] + fv * t[i, j1]
        high = (1.0 - fv) * t[i + 1, j] + fv * t[i + 1, j1]
        return np.asarray(np.where(ss <= self.goal_radius, 0.0,
                                   (1.0 - np.maximum(fu, 0.0)) * low + np.maximum(fu, 0.0) * high))

    def q_values(self, s: ArrayLike, v: ArrayLike, velocities: NDArray[np.float64],
                 dt: float, heading_error: ArrayLike | None = None,
                 heading_tolerance: float = math.radians(5.0)) -> NDArray[np.float64]:
        """Q of each mode (rows, guard order) at observations (s, v), s.

        Parameters
        ----------
        s, v : array_like
            Distance to the goal (R_min units) and deviation (rad).
        velocities : numpy.ndarray, (n_guards, 2)
            (u1 1/s, u2 rad/s) of each guard's mode, as the controller believes them.
        dt : float
            Sample time, s.
        heading_error : array_like, optional
            wrap(θ − φ), rad, where the goal has a heading φ (NaN where it has none): there
            T* is the time to arrive within the goal radius and ``heading_tolerance``
            (rad) in whole samples of R (:meth:`_pose_time`, evaluated online).
        """
        ss, vv = np.asarray(s, dtype=float), np.asarray(v, dtype=float)
        error = None if heading_error is None else np.asarray(heading_error, dtype=float)
        pose = None if error is None else np.broadcast_to(np.isfinite(error), ss.shape)

        # Every (deviation shift, mode) at once: one online pose evaluation per call.
        if self.spread == 0.0:
            shifts = [np.zeros_like(ss)]
        else:
            side = math.sqrt(3.0) * self.spread * np.maximum(1.0 - self.goal_radius / ss, 0.0)
            shifts = [-side, np.zeros_like(ss), side]
        moved = [successors(ss, vv + eps, u1, u2, dt) for eps in shifts for u1, u2 in velocities]
        s1 = np.stack([m[0] for m in moved])
        v1 = np.stack([m[1] for m in moved])
        t = self.optimal_time(s1, v1)
        if error is not None and pose is not None and pose.any():
            first = len(shifts) // 2 * len(velocities)  # the unshifted look-ahead: see the end
            rows = slice(first, first + len(velocities))
            e1 = np.stack([np.broadcast_to(error + u2 * dt, ss.shape) for _, u2 in velocities])
            where = np.broadcast_to(pose, e1.shape)
            t[rows][where] = self._pose_time(s1[rows][where], v1[rows][where], e1[where],
                                             heading_tolerance, dt)
        q = (dt + t).reshape(len(shifts), len(velocities), *ss.shape)
        if len(shifts) == 1:
            return q[0]
        # Not for a pose: averaged over headings ±√3σ wider than its heading window, the
        # look-ahead cannot aim into that window (with the tuned spread 0.18 rad, 13 % of
        # the pose starts of `optimality --pose` failed; with 0.05 rad, 10 %).
        mean = np.asarray((q[0] + 4.0 * q[1] + q[2]) / 6.0)
        return mean if pose is None else np.where(pose, q[1], mean)

    def _pose_time(self, s: NDArray[np.float64], v: NDArray[np.float64],
                   error: NDArray[np.float64], tolerance: float,
                   dt: float) -> NDArray[np.float64]:
        """T* to a pose at distance s, deviation v and heading error ``error`` (rad),
        for a law that turns in whole samples of R.

        Only R turns the robot, by δ = |u2_R|·Δt per sample, so the headings it can
        arrive with are θ − kδ, k = 0, 1, …: a lattice that its own R samples leave
        unchanged.  T* is the least, over the lattice headings within ``tolerance`` of
        the goal's (:func:`heading_lattice`), of the planner's time to the goal point
        with that heading and of a line, k samples of R and a line into the goal disc
        (:func:`line_turn_line`).  (Aimed at headings off the lattice, a plan may end
        with a fraction of a sample of R.  A robot whose heading is within tolerance but
        whose line misses the disc by a little then believes a small turn will do, one
        the sampled law cannot make, and it chatters S+/S− beside the line.)"""
        from hybrid.disc_goals import time_to_pose

        step = abs(self._modes.right.u2) * dt
        final, turns = heading_lattice(error, tolerance, step)
        valid = np.isfinite(final)
        beta = v - error + np.where(valid, final, 0.0)  # arrival headings, planning frame
        to_point = time_to_pose(v[None, :], beta, s[None, :], modes=self._modes)
        whole = np.isfinite(turns) & valid
        into_disc = np.where(whole, line_turn_line(
            s, v, np.where(whole, turns, 0.0), dt, self._modes, self.goal_radius)[0], np.inf)
        best = np.where(valid, np.minimum(to_point, into_disc), np.inf).min(axis=0)
        return np.where((np.abs(wrap_pi(error)) <= tolerance) & (s <= self.goal_radius), 0.0,
                        best)

    def guard_index(self, s: ArrayLike, v: ArrayLike, velocities: NDArray[np.float64],
                    dt: float, previous: ArrayLike | None = None,
                    held: ArrayLike | None = None, heading_error: ArrayLike | None = None,
                    heading_tolerance: float = math.radians(5.0)) -> NDArray[np.intp]:
        """The guard of each observation: argmin Q, or the previous guard (−1: none)
        while its Q is within :attr:`hysteresis` of the best or it has been held fewer
        than :attr:`dwell` samples (``held``).  Goals with a heading (``heading_error``
        finite; see :meth:`q_values`) are steered to that pose.  Point goals are chosen
        compiled (:mod:`hybrid.synthesis_kernel`) once it is in numba's cache, NumPy
        until then; poses in NumPy."""
        ss, vv = np.asarray(s, dtype=float), np.asarray(v, dtype=float)
        shape = np.broadcast_shapes(ss.shape, vv.shape)
        prev = np.broadcast_to(np.asarray(-1 if previous is None else previous, dtype=np.int64),
                               shape)
        kept = np.broadcast_to(np.asarray(0 if held is None else held, dtype=np.int64), shape)
        poses = heading_error is not None and bool(np.isfinite(heading_error).any())
        kernel = None if poses else _compiled()
        if kernel is not None:
            out = np.empty(int(np.prod(shape)), dtype=np.int64)

            def flat(x: NDArray[Any], dtype: Any) -> NDArray[Any]:  # writable C copies
                return np.array(np.broadcast_to(x, shape).ravel(), dtype=dtype)

            kernel.choose(flat(ss, np.float64), flat(vv, np.float64), flat(prev, np.int64),
                          flat(kept, np.int64), self.values,
                          self._log_d,
                          np.array(velocities, dtype=np.float64), float(dt),
                          self.goal_radius, self.spread, self.hysteresis, self.dwell, out)
            return out.reshape(shape).astype(np.intp)
        q = self.q_values(np.broadcast_to(ss, shape), np.broadcast_to(vv, shape), velocities, dt,
                          heading_error if poses else None, heading_tolerance)
        best = np.argmin(q, axis=0)
        keep = np.zeros(best.shape, dtype=bool)
        if self.hysteresis > 0.0:
            q_prev = np.take_along_axis(q, np.clip(prev, 0, None)[None, ...], axis=0)[0]
            keep |= q_prev <= q.min(axis=0) + self.hysteresis
        if self.dwell > 0:
            keep |= kept < self.dwell
        return np.asarray(np.where((prev >= 0) & keep, prev, best), dtype=np.intp)

    def to_dict(self) -> dict[str, Any]:
        """The file form: parameters and the value table (rows of s)."""
        return {"kind": KIND, "name": self.name, "description": self.description,
                "family": self.family, "objective": self.objective,
                "hysteresis": self.hysteresis, "spread": self.spread, "dwell": self.dwell,
                "speeds": {m: list(u) for m, u in self.speeds.items()},
                "grid": self.grid.to_dict(), "values": self.values.tolist()}


def line_turn_line(s: NDArray[np.float64], v: NDArray[np.float64], turns: NDArray[np.float64],
                   dt: float, modes: ModeSet, goal_radius: float
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The fastest path of a straight line, k samples of R, then a straight line into the
    goal disc, from distance s (R_min) and deviation v (rad).

    The first line (S+ or S−, of signed length L) moves the last one sideways by
    L·sin(kδ), so that the time is continuous across the edge of the lines that hit the
    disc: it is the least over L = 0 and the L that put the last line through the centre
    or half-way to either edge (not on the edge: noise would knock it off).  The
    disc aimed at is smaller than the goal's by half a sample's step of the last line (a
    line that grazes the disc is crossed between two samples) and by k times the most a
    sample of R may move the robot off its exact arc, |u1_R·u2_R|·Δt² (Euler's chord is
    half of it), so that a plan still holds one sample later, one turn sample fewer.

    Parameters
    ----------
    s, v : numpy.ndarray, (N,)
        Distance to the goal (R_min units) and deviation (rad).
    turns : numpy.ndarray, (K, N)
        k, samples of R.
    dt : float
        Sample time, s.
    modes : hybrid.modes.ModeSet
        The mode speeds.
    goal_radius : float
        R_min units.

    Returns
    -------
    time, first : numpy.ndarray, (K, N)
        The path's time, s (inf: no such path enters the disc), and L, R_min units
        (> 0: forward).
    """
    pose = np.stack(np.broadcast_arrays(0.0, 0.0, v), axis=-1)
    moved = propagate(pose, modes.right.u1, modes.right.u2, turns * dt)
    gx, gy = s - moved[..., 0], -moved[..., 1]
    cos, sin = np.cos(moved[..., 2]), np.sin(moved[..., 2])
    along, offset = gx * cos + gy * sin, gy * cos - gx * sin  # offset > 0: goal to the left
    turn = v - moved[..., 2]
    shift, slide = np.sin(turn), np.cos(turn)  # of the last line per unit of the first
    sideways = np.abs(shift) > 1e-9
    drift = abs(modes.right.u1 * modes.right.u2) * dt * dt
    best, first = np.full(moved.shape[:-1], np.inf), np.zeros(moved.shape[:-1])
    for sign, mode in ((1.0, modes.forward), (-1.0, modes.backward)):
        rim = goal_radius - 0.5 * abs(mode.u1) * dt
        radius = np.maximum(rim - turns * drift, 0.25 * rim)
        for aim in (None, -0.5 * radius, 0.0, 0.5 * radius):  # the last line's offset
            length = (np.zeros_like(along) if aim is None else
                      np.where(sideways, (offset - aim) / np.where(sideways, shift, 1.0), 0.0))
            miss = np.abs(offset - length * shift)
            ahead = sign * (along - length * slide)
            chord = np.sqrt(np.maximum(radius**2 - miss**2, 0.0))  # half of it
            time = (np.where(length >= 0.0, length / modes.forward.u1, length / modes.backward.u1)
                    + np.maximum(ahead - chord, 0.0) / abs(mode.u1))
            time = np.where((miss <= radius * (1.0 + 1e-12)) & (ahead > 0.0), time, np.inf)
            better = time < best
            best, first = np.where(better, time, best), np.where(better, length, first)
    return np.asarray(turns * dt + best), first


def heading_lattice(error: ArrayLike, tolerance: float, step: float
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The heading errors within ``tolerance`` that whole samples of R reach.

    Parameters
    ----------
    error : array_like, (N,)
        Heading error θ − φ now, rad.
    tolerance : float
        Heading tolerance, rad.
    step : float
        Turn of one R sample, δ = |u2_R|·Δt, rad (> 0).

    Returns
    -------
    final, turns : numpy.ndarray, (K, N)
        Heading errors error − kδ within ``tolerance`` (NaN: none in this row) and their
        k: those reached before a full turn, then those reached after one (the
        planner's paths to them hold a loop), each at most :data:`LATTICE_HEADINGS`
        rows, every j-th of the lattice where it is denser.  Where the window is
        narrower than δ and neither turn reaches it, the one entry is the goal heading
        itself (final 0) with k NaN.
    """
    u = wrap_pi(np.asarray(error, dtype=float))
    tol = tolerance * (1.0 - 1e-9)  # a heading on the edge is not counted reached
    per_window = math.floor(2.0 * tol / step) + 1
    stride = math.ceil(per_window / LATTICE_HEADINGS)
    rows = stride * np.arange(math.ceil(per_window / stride), dtype=float)[:, None]
    finals: list[NDArray[np.float64]] = []
    turns: list[NDArray[np.float64]] = []
    for base in (u, u + TWO_PI):
        k = np.maximum(np.ceil((base - tol) / step), 0.0)[None, :] + rows
        final = base[None, :] - k * step
        finals.append(np.where(final >= -tol, final, np.nan))
        turns.append(k)
    final, k = np.concatenate(finals), np.concatenate(turns)
    missed = ~np.isfinite(final).any(axis=0)  # a coarse step jumps the window both times
    final[0, missed], k[0, missed] = 0.0, np.nan
    return final, k


def synthesis_from_dict(data: Mapping[str, Any], goal_radius: float) -> SynthesisLayout:
    """Build a synthesis layout from :meth:`SynthesisLayout.to_dict` output (the
    controller's ``goal_radius``, R_min units); raises naming the bad field."""
    check_table("layout", data, _FIELDS, ("kind", "speeds", "grid", "values"))
    grid_data = check_table("layout.grid", data["grid"], _GRID_FIELDS, _GRID_FIELDS)
    values = data["values"]
    if not (isinstance(values, list) and all(isinstance(row, list) for row in values)
            and all(isinstance(x, int | float) and not isinstance(x, bool)
                    for row in values for x in row)):
        raise ValueError("layout.values must be an array of arrays of numbers (seconds)")
    rows = {len(row) for row in values}
    if len(rows) > 1:
        raise ValueError(f"layout.values rows must have equal lengths, got {sorted(rows)}")
    keys = ("name", "description", "family", "objective", "hysteresis", "spread", "dwell")
    return SynthesisLayout(np.asarray(values, dtype=float), goal_radius, data["speeds"],
                           SynthesisGrid(**grid_data),
                           **{k: data[k] for k in keys if k in data})


def _pair(mode: str, value: Any) -> tuple[Any, Any]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise ValueError(f"layout.speeds.{mode} must be [u1, u2], got {value!r}")
    return value[0], value[1]


def _compiled() -> Any:
    """:mod:`hybrid.synthesis_kernel` when it is compiled (or may be compiled now: see
    :mod:`hybrid.kernel_prepare`), else None (NumPy, while it compiles in the
    background; also where numba is not installed, or with ``SOFTDUBINS_SYNTHESIS=numpy``).
    Decided once per process: a bench run does not stall mid-run loading the compiled
    code when the background compilation finishes (the executor decides before its
    first frame, :meth:`hardware.executor.Executor.warm_up`)."""
    if os.environ.get(ENGINE_VARIABLE) == "numpy":
        return None
    if not _CHOICE:
        _CHOICE.append(_find_compiled())
    return _CHOICE[0]


#: The compiled choice, once decided in this process.
_CHOICE: list[Any] = []


def _find_compiled() -> Any:
    try:
        from hybrid import synthesis_kernel
    except ImportError:  # pragma: no cover - numba missing
        return None
    from hybrid.kernel_prepare import ready_or_background

    return ready_or_background(synthesis_kernel)
