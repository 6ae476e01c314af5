"""Poses, angle arithmetic and the normalised planning frame (paper §III-B).

Frames (see DESIGN.md): the *world frame* has x to the right, y up and the heading
θ counter-clockwise from +x, in radians.  The *planning frame* of a query has its
origin at the start position and its x-axis pointing at the goal; lengths in it are
divided by the minimum turning radius R_min, so that R_min = 1 (paper eq. 4–5)::

    d = |goal - start| / R_min,   α = θ - γ,   β = φ - γ,   γ = atan2(Δy, Δx),

with α and β reduced to [0, 2π).  When the goal position equals the start position
the bearing γ is undefined; we then take γ = 0 (the world x-axis), which leaves every
path length unchanged because the problem is invariant under rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MAX_PLANNING_DISTANCE",
    "TWO_PI",
    "WRAP_SNAP",
    "PlanningFrame",
    "Pose",
    "check_finite",
    "check_planning_distance",
    "check_positive",
    "mod2pi",
    "planning_frame",
    "wrap_pi",
]

TWO_PI = 2.0 * math.pi

#: Angles within this distance below 2π are snapped to 0 by :func:`mod2pi` (radians).
#: It removes the spurious full loops that floating-point rounding would otherwise
#: create (an arc of 2π - 1e-15 rad is an arc of 0 rad up to rounding).
WRAP_SNAP = 1e-10


def check_finite(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """Return ``value`` as a float array, or raise if any element is NaN or infinite.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : array_like
        Value to check.

    Raises
    ------
    TypeError
        If ``value`` is not numeric.
    ValueError
        If ``value`` holds NaN or infinity.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a real number or array of them, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def check_positive(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise unless it is finite and > 0.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : float
        Value to check.
    """
    number = float(check_finite(name, value))
    if number <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return number


def mod2pi(angle: ArrayLike) -> NDArray[np.float64]:
    """Reduce angles to [0, 2π), snapping values within :data:`WRAP_SNAP` of 2π to 0.

    Parameters
    ----------
    angle : array_like
        Angles in radians.

    Returns
    -------
    numpy.ndarray
        The reduced angles, in radians.
    """
    reduced = np.mod(angle, TWO_PI)
    return np.where(reduced >= TWO_PI - WRAP_SNAP, 0.0, reduced)


def wrap_pi(angle: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to (-π, π].

    Parameters
    ----------
    angle : array_like
        Angles in radians.

    Returns
    -------
    numpy.ndarray
        The wrapped angles, in radians.
    """
    wrapped = math.pi - np.mod(math.pi - np.asarray(angle, dtype=float), TWO_PI)
    # One ulp above π, π - angle rounds so that np.mod returns 2π and the result is
    # -π, outside the half-open range: fold it back onto +π.
    return np.asarray(np.where(wrapped <= -math.pi, math.pi, wrapped))


@dataclass(frozen=True)
class Pose:
    """A planar pose in the world frame.

    Parameters
    ----------
    x, y : float
        Position, in world length units (x right, y up).
    theta : float
        Heading in radians, counter-clockwise from +x.  Stored as given; use
        :meth:`wrapped` for the heading in (-π, π].
    """

    x: float
    y: float
    theta: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "theta"):
            object.__setattr__(self, name, float(check_finite(name, getattr(self, name))))

    @classmethod
    def from_array(cls, values: ArrayLike) -> Pose:
        """Build a pose from ``[x, y, theta]``."""
        arr = check_finite("pose", values)
        if arr.shape != (3,):
            raise ValueError(f"pose must have 3 elements [x, y, theta], got shape {arr.shape}")
        return cls(float(arr[0]), float(arr[1]), float(arr[2]))

    def as_array(self) -> NDArray[np.float64]:
        """Return ``[x, y, theta]``."""
        return np.array([self.x, self.y, self.theta])

    def wrapped(self) -> Pose:
        """Return the same pose with its heading wrapped to (-π, π]."""
        return Pose(self.x, self.y, float(wrap_pi(self.theta)))

    def to_dict(self) -> dict[str, float]:
        """Return ``{"x", "y", "theta"}``."""
        return {"x": self.x, "y": self.y, "theta": self.theta}


@dataclass(frozen=True)
class PlanningFrame:
    """The normalised planning frame of one query (paper eq. 4–5).

    Attributes
    ----------
    alpha : float
        Start heading relative to the start→goal bearing, in [0, 2π) rad.
    beta : float
        Goal heading relative to the bearing, in [0, 2π) rad (0 when the goal
        heading is free).
    d : float
        Start–goal distance divided by R_min (dimensionless).
    gamma : float
        Bearing of the goal from the start in the world frame, rad.
    rmin : float
        Minimum turning radius, world units.
    """

    alpha: float
    beta: float
    d: float
    gamma: float
    rmin: float

    def to_dict(self) -> dict[str, Any]:
        """Return the fields as a dictionary."""
        return {
            "alpha": self.alpha,
            "beta": self.beta,
            "d": self.d,
            "gamma": self.gamma,
            "rmin": self.rmin,
        }


#: Largest start-goal distance of a planning query, in R_min.  A straight of d R_min is
#: rounded to about d · 2.2e-16: at 1e12 that is 2e-4 R_min, beyond it the geometry of the
#: arcs (a few R_min) is lost in the rounding, and near 1e154 the squares overflow.
MAX_PLANNING_DISTANCE: Final = 1e12


def check_planning_distance(start: Pose, goal_x: float, goal_y: float, rmin: float) -> float:
    """The start-goal distance in world units, or ValueError if it exceeds
    :data:`MAX_PLANNING_DISTANCE` R_min (or overflows)."""
    distance = math.hypot(goal_x - start.x, goal_y - start.y)
    if not distance / rmin <= MAX_PLANNING_DISTANCE:
        raise ValueError(
            f"the goal ({goal_x:g}, {goal_y:g}) is {distance / rmin:.3g} R_min from the start "
            f"({start.x:g}, {start.y:g}); the planner works up to {MAX_PLANNING_DISTANCE:g} "
            "R_min (beyond it the rounding of the straight outgrows the arcs)")
    return distance


def planning_frame(
    start: Pose, goal_x: float, goal_y: float, goal_theta: float = 0.0, rmin: float = 1.0
) -> PlanningFrame:
    """Express a query in the normalised planning frame (paper eq. 4–5).

    Parameters
    ----------
    start : Pose
        Start pose, world frame.
    goal_x, goal_y : float
        Goal position, world units.
    goal_theta : float, optional
        Goal heading φ, rad, world frame (ignored by free-heading planners).
    rmin : float, optional
        Minimum turning radius, world units; must be > 0.

    Returns
    -------
    PlanningFrame
    """
    rmin = check_positive("rmin", rmin)
    goal_x, goal_y, goal_theta = (
        float(check_finite(n, v))
        for n, v in (("goal_x", goal_x), ("goal_y", goal_y), ("goal_theta", goal_theta))
    )
    distance = check_planning_distance(start, goal_x, goal_y, rmin)
    dx, dy = goal_x - start.x, goal_y - start.y
    gamma = math.atan2(dy, dx) if distance > 0.0 else 0.0
    return PlanningFrame(
        alpha=float(mod2pi(start.theta - gamma)),
        beta=float(mod2pi(goal_theta - gamma)),
        d=distance / rmin,
        gamma=gamma,
        rmin=rmin,
    )
