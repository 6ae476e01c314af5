"""The robot's motion modes and their exact kinematics (paper eq. 16–18).

Each mode is a constant input ``u = (u1, u2)`` of the unicycle
``ẋ = u1 cos θ, ẏ = u1 sin θ, θ̇ = u2`` written in the world frame (y up, θ
counter-clockwise).  The paper writes the right turn as ``u2 = +0.37`` in an image
frame whose y axis points down; in the world frame a right (clockwise) turn has
``u2 = -0.37`` rad/s.  Velocities are normalised by R_min: ``u1`` in 1/s,
``u2`` in rad/s.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.geometry import check_finite

__all__ = [
    "BACKWARD",
    "FORWARD",
    "MODE_LETTERS",
    "PAPER_MODES",
    "RIGHT",
    "Mode",
    "ModeSet",
    "propagate",
]


@dataclass(frozen=True)
class Mode:
    """One motion mode of the robot.

    Parameters
    ----------
    name : str
        The letter used in path words: ``"R"``, ``"S+"`` or ``"S-"``.
    u1 : float
        Signed normalised linear velocity along the heading, 1/s (R_min per second);
        negative means backward.
    u2 : float
        Signed yaw rate in the world frame, rad/s; negative is clockwise (right).
    """

    name: str
    u1: float
    u2: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "u1", float(check_finite("u1", self.u1)))
        object.__setattr__(self, "u2", float(check_finite("u2", self.u2)))
        if not self.name:
            raise ValueError("name must be a non-empty string")

    @property
    def speed(self) -> float:
        """Path speed |u1|, normalised length per second."""
        return abs(self.u1)

    @property
    def curvature(self) -> float:
        """Signed curvature u2 / u1 in the world frame (1/R_min units; 0 when straight)."""
        return 0.0 if self.u1 == 0.0 else self.u2 / self.u1

    def duration(self, length: float) -> float:
        """Time in seconds to cover ``length`` normalised units of path in this mode."""
        if self.speed == 0.0:
            raise ValueError(f"mode {self.name!r} does not move (u1 = 0)")
        return length / self.speed


#: Forward straight motion ``S+`` (paper: u = [0.37, 0]).
FORWARD: Final = Mode("S+", 0.37, 0.0)
#: Backward straight motion ``S-`` (paper: u = [-0.41, 0]).
BACKWARD: Final = Mode("S-", -0.41, 0.0)
#: Forward clockwise arc ``R`` (paper: u = [0.37, 0.37] in the image frame).
RIGHT: Final = Mode("R", 0.37, -0.37)

#: Word letters in the order they are matched when a word is parsed.
MODE_LETTERS: Final = ("S+", "S-", "R")


@dataclass(frozen=True)
class ModeSet:
    """The three modes of the robot.

    Parameters
    ----------
    forward, backward, right : Mode
        The ``S+``, ``S-`` and ``R`` modes.
    """

    forward: Mode = FORWARD
    backward: Mode = BACKWARD
    right: Mode = RIGHT

    def __post_init__(self) -> None:
        if self.forward.u1 <= 0.0 or self.forward.u2 != 0.0:
            raise ValueError(f"forward must move straight ahead, got {self.forward!r}")
        if self.backward.u1 >= 0.0 or self.backward.u2 != 0.0:
            raise ValueError(f"backward must move straight back, got {self.backward!r}")
        if self.right.u1 <= 0.0 or self.right.u2 >= 0.0:
            raise ValueError(f"right must be a forward clockwise arc, got {self.right!r}")

    @property
    def rmin(self) -> float:
        """Turning radius of the R mode, u1_R / |u2_R|, in normalised units (1 for the paper)."""
        return self.right.u1 / abs(self.right.u2)

    def __getitem__(self, name: str) -> Mode:
        for mode in (self.forward, self.backward, self.right):
            if mode.name == name:
                return mode
        raise KeyError(f"no mode named {name!r}; expected one of {MODE_LETTERS}")

    def __iter__(self) -> Iterator[Mode]:
        return iter((self.forward, self.backward, self.right))


#: The mode set measured in the paper (eq. 16–18).
PAPER_MODES: Final = ModeSet()


def propagate(
    pose: ArrayLike, u1: ArrayLike, u2: ArrayLike, dt: ArrayLike
) -> NDArray[np.float64]:
    """Move poses exactly under constant inputs for a time ``dt`` (closed-form arcs).

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        ``[x, y, theta]`` in the world frame, normalised lengths.
    u1, u2 : array_like
        Linear velocity (1/s) and world-frame yaw rate (rad/s), broadcast against
        ``pose[..., 0]``.
    dt : array_like
        Duration in seconds, broadcast likewise.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        The poses after ``dt``; headings are not wrapped.
    """
    p = np.asarray(pose, dtype=float)
    x, y, theta = p[..., 0], p[..., 1], p[..., 2]
    u1 = np.asarray(u1, dtype=float)
    u2 = np.asarray(u2, dtype=float)
    dt = np.asarray(dt, dtype=float)
    dtheta = u2 * dt
    # Chord factor sin(h)/h, stable at h -> 0: the displacement along the mean heading
    # of an arc of turn 2h is u1*dt*sinc(h).
    half = 0.5 * dtheta
    chord = u1 * dt * np.sinc(half / math.pi)
    mean_heading = theta + half
    out = np.empty((*np.broadcast_shapes(x.shape, chord.shape), 3))
    out[..., 0] = x + chord * np.cos(mean_heading)
    out[..., 1] = y + chord * np.sin(mean_heading)
    out[..., 2] = theta + dtheta
    return out
