"""The hybrid automaton: modes + guards + priority + terminal DONE and SAFE modes.

Mode selection, highest priority first:

1. ``SAFE`` — the observation is not valid (NaN/inf pose or goal, bad s0).  Output
   off.  Not absorbing: selection resumes when observations are valid again (the
   bench executor may choose to abort instead).
2. ``DONE`` — s ≤ goal radius (and, for a goal with a heading, |θ − φ| ≤ the heading
   tolerance).  Output off.  Absorbing: once ``previous`` is DONE
   the automaton stays DONE (:func:`hybrid.loop.control_step` resets ``previous``
   when it moves on to the next waypoint).
3. Hysteresis (optional, margin h rad): if the previous mode's guard, widened by h
   on both sides in v, still holds the observation, keep the previous mode.
4. The layout's guards, in priority order (a valid layout is a partition, so at
   most one holds; an observation held by none — impossible for a checked layout —
   gives SAFE).

A :class:`~hybrid.synthesis.SynthesisLayout` replaces 3 and 4 by its own choice on
(s, v): the best one-sample look-ahead, with its hysteresis (s) and dwell (samples).

Internally modes are integer codes: 0 … M-1 the layout's modes in the controller's
mode order, then ``M`` = DONE and ``M + 1`` = SAFE.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.geometry import check_finite, wrap_pi
from hybrid.guards import Layout, deviation_angle
from hybrid.partition import check_partition
from hybrid.schedules import Schedule
from hybrid.synthesis import SynthesisLayout

__all__ = ["DONE", "SAFE", "Automaton", "Observation", "observe"]

#: Terminal mode: goal reached, output off.
DONE: Final = "DONE"
#: Safety mode: no valid observation, output off.
SAFE: Final = "SAFE"


@dataclass(frozen=True)
class Observation:
    """What the feedback law sees, for a batch of robots.

    Attributes
    ----------
    s : numpy.ndarray
        Distance to the goal, normalised (R_min = 1); NaN where invalid.
    s_ratio : numpy.ndarray
        s / s0, dimensionless (0 when s0 = s = 0, inf when only s0 = 0).
    v : numpy.ndarray
        Deviation angle, rad in (-π, π] (v > 0: goal to the right).
    valid : numpy.ndarray of bool
        False where the pose, goal or s0 is NaN/inf, or s0 < 0.
    heading_error : numpy.ndarray or None
        wrap(θ − φ), rad in (−π, π], for goals with a heading φ (NaN where the goal has
        none); None when no goal has one.
    """

    s: NDArray[np.float64]
    s_ratio: NDArray[np.float64]
    v: NDArray[np.float64]
    valid: NDArray[np.bool_]
    heading_error: NDArray[np.float64] | None = None

    def to_dict(self) -> dict[str, Any]:
        """Return the fields as lists (``heading_error`` when there is one)."""
        keys = ("s", "s_ratio", "v", "valid") + (() if self.heading_error is None
                                                 else ("heading_error",))
        return {k: np.asarray(getattr(self, k)).tolist() for k in keys}


def observe(pose: ArrayLike, goal_xy: ArrayLike, s0: ArrayLike,
            goal_heading: ArrayLike | None = None) -> Observation:
    """Compute the observation (s, s/s0, v, valid; the heading error) from poses.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        ``[x, y, theta]``, world frame, normalised lengths (R_min = 1), rad.
    goal_xy : array_like, shape (..., 2)
        Goal position, world frame, normalised; broadcast against ``pose``.
    s0 : array_like, shape (...)
        Distance to the goal when it was set, normalised, ≥ 0.
    goal_heading : array_like, shape (...), optional
        Goal heading φ, world frame, rad (NaN: none).

    Returns
    -------
    Observation
        Invalid entries (non-finite input, s0 < 0) have ``valid`` False and NaN fields.
    """
    p = np.asarray(pose, dtype=float)
    g = np.asarray(goal_xy, dtype=float)
    if p.shape[-1:] != (3,):
        raise ValueError(f"pose must have shape (..., 3), got {p.shape}")
    if g.shape[-1:] != (2,):
        raise ValueError(f"goal_xy must have shape (..., 2), got {g.shape}")
    s0a = np.asarray(s0, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        dx = g[..., 0] - p[..., 0]
        dy = g[..., 1] - p[..., 1]
        s = np.hypot(dx, dy)
        valid = (np.isfinite(p).all(axis=-1) & np.isfinite(g).all(axis=-1)
                 & np.isfinite(s0a) & (s0a >= 0.0))
        ratio = np.where(s0a > 0.0, s / np.where(s0a > 0.0, s0a, 1.0),
                         np.where(s == 0.0, 0.0, np.inf))
        v = deviation_angle(p, g)
    valid = np.asarray(valid)
    error = None if goal_heading is None else wrap_pi(p[..., 2] - np.asarray(goal_heading))
    if valid.all():
        return Observation(np.asarray(s), np.asarray(ratio), np.asarray(v), valid, error)
    nan = np.nan
    return Observation(np.where(valid, s, nan), np.where(valid, ratio, nan),
                       np.where(valid, v, nan), valid,
                       None if error is None else np.where(valid, error, nan))


@functools.lru_cache(maxsize=256)
def _check_once(layout: Layout, schedule: Schedule) -> None:
    """Partition check on construction (every boundary, a 101 x 721 grid), cached."""
    check_partition(layout, schedule, n_ratio=101, n_angle=721)


@dataclass(frozen=True)
class Automaton:
    """Guard-based mode selection with terminal and safety modes.

    Parameters
    ----------
    mode_names : tuple of str
        The controller's modes, in code order (codes 0 … M-1).
    layout : Layout
        Guard layout; every guard must name one of ``mode_names``.
    schedule : Schedule
        Threshold v_t(s/s0), rad.
    goal_radius : float
        Reach radius, normalised (R_min units), > 0.
    hysteresis : float, optional
        Margin h ≥ 0, rad, by which the previous mode's guard is widened.
    check : bool, optional
        Run :func:`hybrid.partition.check_partition` on construction (at every cell
        boundary and on a 101 × 721 grid; cached per layout and schedule).
    velocities : tuple of (float, float), optional
        (u1 1/s, u2 rad/s) of each mode in code order: what a synthesis layout looks
        ahead with.
    sample_time : float, optional
        Its look-ahead, s.
    heading_tolerance : float, optional
        Largest |θ − φ| at which a goal with a heading φ counts as reached, rad.
    """

    mode_names: tuple[str, ...]
    layout: Layout | SynthesisLayout
    schedule: Schedule
    goal_radius: float
    hysteresis: float = 0.0
    check: bool = True
    velocities: tuple[tuple[float, float], ...] = ()
    sample_time: float = 0.0
    heading_tolerance: float = math.radians(5.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode_names", tuple(self.mode_names))
        for name in self.layout.mode_names:
            if name not in self.mode_names:
                raise ValueError(f"layout {self.layout.name!r} uses mode {name!r}, which is "
                                 f"not among the modes {list(self.mode_names)}")
        if DONE in self.mode_names or SAFE in self.mode_names:
            raise ValueError(f"mode names {DONE!r} and {SAFE!r} are reserved")
        radius = float(check_finite("goal_radius", self.goal_radius))
        if radius <= 0.0:
            raise ValueError(f"goal_radius must be > 0, got {self.goal_radius!r}")
        h = float(check_finite("hysteresis", self.hysteresis))
        if not 0.0 <= h < math.pi / 2:
            raise ValueError(f"hysteresis must be in [0, pi/2) rad, got {self.hysteresis!r}")
        object.__setattr__(self, "goal_radius", radius)
        object.__setattr__(self, "hysteresis", h)
        tol = float(check_finite("heading_tolerance", self.heading_tolerance))
        if not 0.0 < tol <= math.pi:
            raise ValueError(f"heading_tolerance must be in (0, pi] rad, got "
                             f"{self.heading_tolerance!r}")
        object.__setattr__(self, "heading_tolerance", tol)
        if isinstance(self.layout, SynthesisLayout):
            self._check_synthesis(self.layout)
        elif self.check:
            _check_once(self.layout, self.schedule)

    def _check_synthesis(self, layout: SynthesisLayout) -> None:
        if self.hysteresis:
            raise ValueError(f"hysteresis (rad) widens threshold guards; the synthesis layout "
                             f"has its own (layout.hysteresis, s): set it to 0, got "
                             f"{self.hysteresis!r}")
        if len(self.velocities) != len(self.mode_names) or not self.sample_time > 0.0:
            raise ValueError("a synthesis layout needs the modes' velocities and the sample time")
        if abs(layout.goal_radius - self.goal_radius) > 1e-12 * self.goal_radius:
            raise ValueError(f"the synthesis table was computed for goal radius "
                             f"{layout.goal_radius!r}, not {self.goal_radius!r}: rebuild it")
        for name, speeds in layout.speeds.items():
            mine = self.velocities[self.mode_names.index(name)]
            if not np.allclose(mine, speeds, rtol=1e-12, atol=0.0):
                raise ValueError(f"the synthesis table was computed for {name} at (u1, u2) = "
                                 f"{list(speeds)}, not {list(mine)}: rebuild it")

    @property
    def done_code(self) -> int:
        """Integer code of DONE (= number of modes)."""
        return len(self.mode_names)

    @property
    def safe_code(self) -> int:
        """Integer code of SAFE (= number of modes + 1)."""
        return len(self.mode_names) + 1

    @property
    def names(self) -> tuple[str, ...]:
        """All names indexed by code: the modes, then DONE and SAFE."""
        return (*self.mode_names, DONE, SAFE)

    @functools.cached_property
    def _codes(self) -> NDArray[np.intp]:
        """Mode code of each guard, in the layout's priority order."""
        return np.array([self.mode_names.index(m) for m in self.layout.mode_names], dtype=np.intp)

    @functools.cached_property
    def _guard_of_code(self) -> NDArray[np.intp]:
        """Guard index of each code (-1 for DONE, SAFE and modes without a guard); the
        last entry maps the code -1 ("none") to -1."""
        table = np.full(self.safe_code + 2, -1, dtype=np.intp)
        table[self._codes] = np.arange(self._codes.size)
        return table

    def select_codes(self, obs: Observation,
                     previous: NDArray[np.intp] | None = None) -> NDArray[np.intp]:
        """Vectorised mode selection; returns integer codes (see the module docstring).

        Parameters
        ----------
        obs : Observation
            Batch of observations.
        previous : numpy.ndarray of int, optional
            Previous codes (same shape), for DONE absorption and hysteresis; any
            negative entry means "none".
        """
        return self.decide(obs, previous)[0]

    @functools.cached_property
    def _guard_velocities(self) -> NDArray[np.float64]:
        """(u1, u2) of each guard's mode, (n_guards, 2)."""
        return np.asarray([self.velocities[c] for c in self._codes], dtype=float)

    def decide(self, obs: Observation, previous: NDArray[np.intp] | None = None,
               held: NDArray[np.int64] | None = None
               ) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        """:meth:`select_codes` and the threshold v_t (rad) it used, in one evaluation.

        The threshold is that of s/s0 where the observation is valid and v_t(0) elsewhere
        (0 for a synthesis layout, which has none).  ``held``: samples the previous
        code has been selected in a row (for a synthesis layout's dwell).
        """
        shape = np.shape(obs.s)
        valid = np.asarray(obs.valid, dtype=bool)
        all_valid = bool(valid.all())
        v = np.asarray(obs.v) if all_valid else np.where(valid, obs.v, 0.0)
        gcodes = self._codes
        prev_guard = None
        if previous is not None:
            prev_guard = self._guard_of_code[np.clip(np.asarray(previous), -1, self.safe_code)]
        error = obs.heading_error
        if error is not None and not all_valid:
            error = np.where(valid, error, np.nan)
        if isinstance(self.layout, SynthesisLayout):
            s = np.asarray(obs.s) if all_valid else np.where(valid, obs.s, 1.0)
            vt = np.zeros(np.shape(s))
            index = self.layout.guard_index(s, v, self._guard_velocities, self.sample_time,
                                            prev_guard, held, error, self.heading_tolerance)
        else:
            if error is not None and np.isfinite(error).any():
                raise ValueError(f"layout {self.layout.name!r} steers to points: a goal with "
                                 f"a heading needs the synthesis layout")
            r = np.asarray(obs.s_ratio) if all_valid else np.where(valid, obs.s_ratio, 0.0)
            vt = self.schedule(r)
            if self.layout.distance:  # its cells are over s itself
                r = np.asarray(obs.s) if all_valid else np.where(valid, obs.s, 0.0)
            index = self.layout.guard_index(r, v, vt, prev_guard if self.hysteresis > 0.0
                                            else None, self.hysteresis)
        chosen = np.where(index >= 0, gcodes[index], self.safe_code).astype(np.intp)
        arrived = np.asarray(obs.s) <= self.goal_radius
        if error is not None:  # a goal heading must be met too (NaN: the goal has none)
            arrived &= ~(np.abs(error) > self.heading_tolerance)
        chosen[arrived] = self.done_code
        if previous is not None:
            prev = np.broadcast_to(np.asarray(previous), shape)
            chosen[prev == self.done_code] = self.done_code
        if not all_valid:
            chosen[~valid] = self.safe_code
        return chosen, vt

    def codes_of(self, names: ArrayLike) -> NDArray[np.intp]:
        """Codes of mode names (unknown names, None and "" give -1)."""
        arr = np.asarray(names, dtype=object)
        lookup = {n: i for i, n in enumerate(self.names)}
        flat = [lookup.get(x, -1) if isinstance(x, str) else -1 for x in arr.ravel()]
        return np.asarray(flat, dtype=np.intp).reshape(arr.shape)

    def names_of(self, codes: ArrayLike) -> NDArray[np.str_]:
        """Mode names of codes."""
        return np.asarray(self.names)[np.asarray(codes, dtype=np.intp)]
