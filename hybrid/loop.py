"""The one closed-loop step: observe → guards → DONE/SAFE → waypoints and s0 → switches.

:func:`control_step` is the only copy of what happens at a sample.  The simulator
calls it with N runs at once; the bench executor (on the real bench and in the
digital twin) calls it with one robot.  Nothing else decides a mode.

Semantics, fixed once:

* **Goals.**  A :class:`Mission` is a list of goals: waypoints in order, then the
  destination.  A run works on one goal at a time (its *index*).
* **s0** — the reference distance of the threshold schedule v_t(s/s0) — is the
  distance from the pose at which the current goal became current: the start pose
  for the first goal (the bench starts only once the robot is tracked), and the pose
  that reached the previous waypoint for the others.
* **Reaching a waypoint.**  When the controller selects DONE for a goal that is not
  the last, the run moves on to the next goal *at the same sample*: s0 is reset from
  the current pose, the previous mode is forgotten (no hysteresis carries over) and
  the controller selects again.  A pose inside several consecutive goal radii passes
  them all at once.  DONE for the last goal ends the run.
* **Invalid observations** (a NaN pose: tracking lost) select SAFE, which turns the
  output off; SAFE is not absorbing.
* **Switches** count changes between actuated modes; SAFE, DONE and the first mode
  do not count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.automaton import Observation
from hybrid.geometry import check_finite

__all__ = ["Decision", "LoopState", "Mission", "RunGoals", "control_step"]


@dataclass(frozen=True)
class Mission:
    """A sequence of goals (waypoints, then the destination), s0 reset at each.

    Parameters
    ----------
    goals : array_like, shape (K, 2)
        Waypoints in visiting order, the last being the destination; world frame,
        normalised lengths.
    headings : array_like, shape (K,), optional
        The goals' headings φ, world frame, rad; NaN: any heading.  None (default): no
        goal has one.
    """

    goals: NDArray[np.float64]
    headings: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        goals = check_finite("goals", self.goals)
        if goals.ndim != 2 or goals.shape[1] != 2 or goals.shape[0] < 1:
            raise ValueError(f"goals must have shape (K, 2) with K >= 1, got {goals.shape}")
        goals = goals.copy()
        goals.setflags(write=False)
        object.__setattr__(self, "goals", goals)
        if self.headings is not None:
            headings = np.array(self.headings, dtype=float).reshape(-1)
            if headings.shape != (goals.shape[0],) or np.isinf(headings).any():
                raise ValueError(f"headings must be one finite heading (or NaN) per goal, "
                                 f"{goals.shape[0]} of them, got {self.headings!r}")
            headings.setflags(write=False)
            object.__setattr__(self, "headings",
                               headings if np.isfinite(headings).any() else None)

    @classmethod
    def of(cls, goal: ArrayLike, waypoints: ArrayLike | None = None) -> Mission:
        """The mission ``waypoints`` (K, 2) or (K, 3) then ``goal`` (x, y) or (x, y, φ): a
        third entry is a heading, rad (NaN: any); checked by name."""
        rows = [*_goal_rows("waypoints", waypoints), _goal_row("goal", goal)]
        table = np.array(rows, dtype=float)
        return cls(table[:, :2], table[:, 2])

    @property
    def heading(self) -> float:
        """The destination's heading, rad (NaN: any)."""
        return math.nan if self.headings is None else float(self.headings[-1])

    @property
    def size(self) -> int:
        """Number of goals K."""
        return int(self.goals.shape[0])

    def goal_of(self, index: ArrayLike) -> NDArray[np.float64]:
        """Goal positions for goal indices (clipped to the last goal), shape (..., 2);
        a single-goal mission returns its goal, shape (2,), which broadcasts."""
        if self.size == 1:
            return self.goals[0]
        return self.goals[np.clip(np.asarray(index, dtype=np.intp), 0, self.size - 1)]

    def is_final(self, index: ArrayLike) -> NDArray[np.bool_]:
        """Whether each index is the destination."""
        return np.asarray(index) >= self.size - 1

    def heading_of(self, index: ArrayLike) -> NDArray[np.float64] | None:
        """Goal headings for goal indices (clipped like :meth:`goal_of`; NaN: any);
        None when no goal has one."""
        if self.headings is None:
            return None
        return np.asarray(self.headings[np.clip(np.asarray(index, dtype=np.intp), 0,
                                                self.size - 1)])

    def length(self, start_xy: ArrayLike) -> float:
        """Polyline length start → waypoints → goal, normalised."""
        pts = np.vstack([np.asarray(start_xy, dtype=float).reshape(1, 2), self.goals])
        return float(np.hypot(*np.diff(pts, axis=0).T).sum())

    def lengths(self, start_xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Polyline lengths from starts (M, 2) → waypoints → goal, normalised."""
        legs = np.hypot(*np.diff(self.goals, axis=0).T).sum()
        first = self.goals[0] - start_xy
        return np.hypot(first[:, 0], first[:, 1]) + legs

    def distance(self, pose: NDArray[np.float64], index: ArrayLike) -> NDArray[np.float64]:
        """Distance from poses (N, 3) to their goals, normalised."""
        goal = self.goal_of(index)
        return np.hypot(goal[..., 0] - pose[:, 0], goal[..., 1] - pose[:, 1])

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"goals": [[x, y], ...]}`` (and ``"headings"``, NaN as None, when a
        goal has one)."""
        if self.headings is None:
            return {"goals": self.goals.tolist()}
        return {"goals": self.goals.tolist(),
                "headings": [None if math.isnan(h) else float(h) for h in self.headings]}


def _goal_rows(name: str, value: Any) -> list[tuple[float, float, float]]:
    """Rows (x, y, heading or NaN) of goals given as rows (x, y) or (x, y, heading) — they
    may differ in width, a heading for some only — or flat as (x, y) pairs."""
    if value is None:
        return []
    if isinstance(value, np.ndarray) and value.ndim != 2:
        value = value.reshape(-1).tolist()
    if not isinstance(value, np.ndarray | list | tuple):
        raise ValueError(f"{name} must be (x, y) or (x, y, heading) rows, got {value!r}")
    rows: list[Any] = list(value)
    if rows and all(isinstance(x, int | float | np.number) for x in rows):
        if len(rows) % 2:  # flat numbers are (x, y) pairs; headings need rows
            raise ValueError(f"{name} given flat must be (x, y) pairs, got {value!r}")
        rows = [rows[i:i + 2] for i in range(0, len(rows), 2)]
    return [_goal_row(f"{name}[{i}]", row) for i, row in enumerate(rows)]


def _goal_row(name: str, value: Any) -> tuple[float, float, float]:
    """(x, y, heading or NaN) of a goal given as (x, y) or (x, y, heading)."""
    try:
        row = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        row = np.zeros(0)
    if (row.ndim != 1 or row.size not in (2, 3) or not np.isfinite(row[:2]).all()
            or np.isinf(row).any()):
        raise ValueError(f"{name} must be (x, y) or (x, y, heading), finite, got {value!r}")
    return float(row[0]), float(row[1]), float(row[2]) if row.size == 3 else math.nan


@dataclass(frozen=True)
class RunGoals:
    """One destination per run and no waypoints: the :class:`Mission` of runs that do
    not share their goal (same methods; indices are ignored, every goal is final).

    Parameters
    ----------
    goals : numpy.ndarray, shape (N, 2)
        The destination of each run, world frame, normalised lengths.
    headings : numpy.ndarray, shape (N,), optional
        Their headings φ, world frame, rad (NaN: any heading); None: none has one.
    """

    goals: NDArray[np.float64]
    headings: NDArray[np.float64] | None = None

    @property
    def size(self) -> int:
        """Goals per run: 1."""
        return 1

    def goal_of(self, index: ArrayLike) -> NDArray[np.float64]:
        """The runs' goals, (N, 2)."""
        return self.goals

    def is_final(self, index: ArrayLike) -> NDArray[np.bool_]:
        """True for every run."""
        return np.ones(np.shape(index), dtype=bool)

    def heading_of(self, index: ArrayLike) -> NDArray[np.float64] | None:
        """The runs' goal headings (N,), or None."""
        return self.headings

    def distance(self, pose: NDArray[np.float64], index: ArrayLike) -> NDArray[np.float64]:
        """Distance from poses (N, 3) to their goals, normalised."""
        return np.hypot(self.goals[:, 0] - pose[:, 0], self.goals[:, 1] - pose[:, 1])

    def keep(self, mask: NDArray[np.bool_]) -> RunGoals:
        """The goals of the runs where ``mask`` is True."""
        return RunGoals(self.goals[mask], None if self.headings is None else self.headings[mask])


@dataclass
class LoopState:
    """The controller side of N runs between samples (arrays of shape (N,)).

    Attributes
    ----------
    index : numpy.ndarray of int
        Current goal of each run.
    s0 : numpy.ndarray
        Reference distance of the current goal, normalised.
    previous : numpy.ndarray of int
        Code selected at the previous sample (-1: none), for hysteresis and DONE.
    last_actuated : numpy.ndarray of int
        Last actuated mode code (-1: none yet), for counting switches.
    switches : numpy.ndarray of int
        Changes between actuated modes so far.
    goals_reached : numpy.ndarray of int
        Goals reached so far, the destination included.
    held : numpy.ndarray of int
        Samples in a row that ``previous`` has been selected (0: none yet), for a
        minimum dwell.
    """

    index: NDArray[np.intp]
    s0: NDArray[np.float64]
    previous: NDArray[np.intp]
    last_actuated: NDArray[np.intp]
    switches: NDArray[np.int64]
    goals_reached: NDArray[np.int64]
    held: NDArray[np.int64]

    @classmethod
    def start(cls, mission: Mission | RunGoals, pose: NDArray[np.float64]) -> LoopState:
        """The state at the first sample of runs starting at ``pose`` (N, 3)."""
        n = pose.shape[0]
        index = np.zeros(n, dtype=np.intp)
        return cls(index=index, s0=mission.distance(pose, index),
                   previous=np.full(n, -1, dtype=np.intp),
                   last_actuated=np.full(n, -1, dtype=np.intp),
                   switches=np.zeros(n, dtype=np.int64), goals_reached=np.zeros(n, dtype=np.int64),
                   held=np.zeros(n, dtype=np.int64))

    def keep(self, mask: NDArray[np.bool_]) -> None:
        """Drop the runs where ``mask`` is False."""
        for name in ("index", "s0", "previous", "last_actuated", "switches", "goals_reached",
                     "held"):
            setattr(self, name, getattr(self, name)[mask])


@dataclass(frozen=True)
class Decision:
    """What :func:`control_step` decided at one sample.

    Attributes
    ----------
    code : numpy.ndarray of int
        Selected codes: the controller's modes in order, then DONE, SAFE.
    finished : numpy.ndarray of bool
        Runs that reached their destination now.
    observation : Observation
        The observation the final choice was made on (for the current goal).
    threshold : numpy.ndarray
        v_t of that observation, rad (0 where the observation is invalid).
    """

    code: NDArray[np.intp]
    finished: NDArray[np.bool_]
    observation: Observation
    threshold: NDArray[np.float64]


def control_step(controller: Any, mission: Mission | RunGoals, state: LoopState,
                 pose: NDArray[np.float64]) -> Decision:
    """Decide the modes of N runs at one sample and update ``state`` in place.

    Parameters
    ----------
    controller : hybrid.controller.Controller
        The law.
    mission : Mission or RunGoals
        The goals (shared, or one per run).
    state : LoopState
        Controller state of the N runs (updated).
    pose : numpy.ndarray, (N, 3)
        Observed poses, world frame, normalised (R_min units), rad; NaN rows where
        nothing valid is observed.
    """
    automaton = controller.automaton
    done = automaton.done_code
    obs = controller.observe(pose, mission.goal_of(state.index), state.s0,
                             mission.heading_of(state.index))
    code, vt = automaton.decide(obs, state.previous, state.held)
    for _ in range(mission.size - 1):  # a pose may sit inside several consecutive goal radii
        moving = (code == done) & ~mission.is_final(state.index)
        if not moving.any():
            break
        state.goals_reached += moving
        state.index = np.where(moving, state.index + 1, state.index).astype(np.intp)
        state.s0 = np.where(moving, mission.distance(pose, state.index), state.s0)
        state.previous = np.where(moving, -1, state.previous)
        state.held = np.where(moving, 0, state.held)
        obs_next = controller.observe(pose, mission.goal_of(state.index), state.s0,
                                      mission.heading_of(state.index))
        code_next, vt_next = automaton.decide(obs_next, state.previous, state.held)
        code = np.where(moving, code_next, code)
        vt = np.where(moving, vt_next, vt)
        merged = {f: np.where(moving, getattr(obs_next, f), getattr(obs, f))
                  for f in ("s", "s_ratio", "v", "valid")}
        error, before = obs_next.heading_error, obs.heading_error
        obs = Observation(**merged, heading_error=None if error is None else np.where(
            moving, error, np.nan if before is None else before))
    finished = code == done
    state.goals_reached += finished
    actuated = code < done
    state.switches += actuated & (state.last_actuated >= 0) & (code != state.last_actuated)
    state.last_actuated = np.where(actuated, code, state.last_actuated)
    state.held = np.where(code == state.previous, state.held + 1, 1)
    state.previous = code
    return Decision(code=code, finished=finished, observation=obs, threshold=vt)
