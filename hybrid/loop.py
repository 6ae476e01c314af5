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
    heading : float, optional
        The destination's heading φ, world frame, rad; NaN (default): any heading.
    """

    goals: NDArray[np.float64]
    heading: float = math.nan

    def __post_init__(self) -> None:
        goals = check_finite("goals", self.goals)
        if goals.ndim != 2 or goals.shape[1] != 2 or goals.shape[0] < 1:
            raise ValueError(f"goals must have shape (K, 2) with K >= 1, got {goals.shape}")
        goals = goals.copy()
        goals.setflags(write=False)
        object.__setattr__(self, "goals", goals)
        if not math.isnan(self.heading):
            object.__setattr__(self, "heading", float(check_finite("heading", self.heading)))

    @classmethod
    def of(cls, goal: ArrayLike, waypoints: ArrayLike | None = None) -> Mission:
        """The mission ``waypoints`` (K, 2) then ``goal`` (x, y) or (x, y, φ rad), checked
        by name."""
        g = check_finite("goal", goal).reshape(-1)
        if g.shape == (3,):
            return cls(cls.of(g[:2], waypoints).goals, float(g[2]))
        if g.shape != (2,):
            raise ValueError(f"goal must be (x, y) or (x, y, heading), got {goal!r}")
        wp = np.zeros((0, 2)) if waypoints is None else check_finite("waypoints", waypoints)
        if wp.size and (wp.ndim > 2 or wp.size % 2):
            raise ValueError(f"waypoints must be (x, y) pairs, got {waypoints!r}")
        wp = wp.reshape(-1, 2) if wp.size else np.zeros((0, 2))
        return cls(np.vstack([wp, g[None, :]]))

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
        """Goal headings for goal indices (NaN: a waypoint, or a destination without one);
        None when the destination has no heading."""
        if math.isnan(self.heading):
            return None
        return np.where(self.is_final(index), self.heading, np.nan)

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
        """Return ``{"goals": [[x, y], ...]}`` (and ``"heading"`` when there is one)."""
        heading = {} if math.isnan(self.heading) else {"heading": self.heading}
        return {"goals": self.goals.tolist(), **heading}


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
        error, before = obs_next.heading_error, obs.heading_error  # the destination's only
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
