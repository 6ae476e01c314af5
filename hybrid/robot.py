"""The robot model: what the robot really does, apart from what the controller believes.

A :class:`Robot` is the plant of the closed loop.  The controller (its modes, guards
and schedule) only chooses a drive frequency; the robot answers with a motion.  Two
files keep the two apart: ``controller.toml`` says what we decide, ``robot.toml``
what the robot does.  The nominal robot of a controller (:func:`nominal_robot`)
moves exactly as the controller's modes say; a mismatched robot (slower, wider
turns, noisier, late) is another robot, never another controller.

A robot holds motions per drive frequency (``u1`` in R_min/s, ``u2`` in rad/s, CCW
positive), its length unit ``rmin_mm``, the integrator (Euler, eq. 20, or exact arcs),
process noise, disturbances (:class:`Disturbance`: the paper's air-blower kicks, §V-C,
and a drift) and a latency in samples (the README's robot-file table lists the fields);
the simulator and the twin look a motion up by the frequency the controller drives.

The optional **response** is what the robot does at *any* drive frequency: rows
(:class:`ResponseRow`: frequency, speed in mm/s, yaw rate in rad/s) linearly interpolated;
outside the table's range the robot stands still (no measurement says it moves there).
A frequency with a motion of its own takes that motion; any other takes the table's.
``softdubins identify`` writes the table it measured, with ``evidence`` (the logs'
hashes and frame counts).

The TOML file (its format, loading and validation) is :mod:`hybrid.robot_file`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from hybrid.checks import (
    HashedRecord,
    check_choice,
    check_distinct_hz,
    check_int,
    check_number,
    check_table,
    check_text,
)

__all__ = [
    "INTEGRATORS",
    "NOISE_KINDS",
    "RESPONSE_CLASSES",
    "ROBOT_SCHEMA_VERSION",
    "Disturbance",
    "Kick",
    "Motion",
    "ResponseRow",
    "Robot",
    "check_noise",
    "check_response",
    "nominal_robot",
]

ROBOT_SCHEMA_VERSION: Final = 1
NOISE_KINDS: Final = ("none", "gauss", "uniform")
#: Labels of a response row: the three modes, a left turn (the robot has no left mode),
#: any other motion (a backward arc), no motion.
RESPONSE_CLASSES: Final = ("S+", "S-", "R", "left", "other", "none")
INTEGRATORS: Final = ("euler", "exact")
_LIMITS: Final[Mapping[str, tuple[float, float]]] = MappingProxyType({
    "u1": (-10.0, 10.0), "u2": (-10.0, 10.0), "frequency_hz": (1e-3, 1e5),
    "rmin_mm": (1e-3, 1e5), "amplitude": (0.0, 10.0), "drift": (-10.0, 10.0),
    "speed_mm_s": (-1e4, 1e4), "yaw_rate_rad_s": (-10.0, 10.0),
})
#: Frequencies closer than this (relative) are the same drive frequency.
FREQ_RTOL: Final = 1e-6


def check_noise(noise: str, amplitude: float) -> float:
    """Validate a noise model of eq. (20); returns the amplitude as a float.

    Parameters
    ----------
    noise : {"none", "gauss", "uniform"}
        Noise kind.
    amplitude : float
        a ≥ 0 (R_min units on x, y; rad on θ).
    """
    check_choice("noise", noise, NOISE_KINDS)
    return check_number("amplitude", amplitude, _LIMITS["amplitude"])


@dataclass(frozen=True)
class Motion:
    """What the robot does while it is driven at one frequency.

    Parameters
    ----------
    frequency_hz : float
        Drive frequency, Hz.
    u1 : float
        Velocity along the heading, R_min per second (+ forward, - backward).
    u2 : float
        Yaw rate, rad/s, counter-clockwise positive (a right turn is negative).
    """

    frequency_hz: float
    u1: float
    u2: float

    def __post_init__(self) -> None:
        for key in ("frequency_hz", "u1", "u2"):
            object.__setattr__(self, key, check_number(key, getattr(self, key), _LIMITS[key],
                                                       low_open=key == "frequency_hz"))

    def to_dict(self) -> dict[str, float]:
        """Return ``{"frequency_hz", "u1", "u2"}``."""
        return {"frequency_hz": self.frequency_hz, "u1": self.u1, "u2": self.u2}


@dataclass(frozen=True)
class ResponseRow:
    """What the robot does at one drive frequency, in physical units (a measured row).

    Parameters
    ----------
    frequency_hz : float
        Drive frequency, Hz.
    speed_mm_s : float
        Speed along the heading, mm/s (+ forward, - backward).
    yaw_rate_rad_s : float
        Yaw rate, rad/s, counter-clockwise positive (a right turn is negative).
    label : str, optional
        The class identification gave it (:data:`RESPONSE_CLASSES`), or None; file key
        ``class``.  Informative only: the motion is the numbers.
    """

    frequency_hz: float
    speed_mm_s: float
    yaw_rate_rad_s: float
    label: str | None = None

    def __post_init__(self) -> None:
        for key in ("frequency_hz", "speed_mm_s", "yaw_rate_rad_s"):
            object.__setattr__(self, key, check_number(key, getattr(self, key), _LIMITS[key],
                                                       low_open=key == "frequency_hz"))
        if self.label is not None:
            check_choice("class", self.label, RESPONSE_CLASSES)

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"frequency_hz", "speed_mm_s", "yaw_rate_rad_s"[, "class"]}``."""
        out: dict[str, Any] = {"frequency_hz": self.frequency_hz,
                               "speed_mm_s": self.speed_mm_s,
                               "yaw_rate_rad_s": self.yaw_rate_rad_s}
        if self.label is not None:
            out["class"] = self.label
        return out


def check_response(rows: Sequence[ResponseRow]) -> tuple[ResponseRow, ...]:
    """The rows as a tuple, checked to be in strictly increasing frequency."""
    rows = tuple(rows)
    for i, row in enumerate(rows):
        if not isinstance(row, ResponseRow):
            raise ValueError(f"response[{i}] must be a ResponseRow, got {row!r}")
        if i and not row.frequency_hz > rows[i - 1].frequency_hz * (1.0 + FREQ_RTOL):
            raise ValueError(f"response[{i}].frequency_hz must be above the row before it "
                             f"({rows[i - 1].frequency_hz!r} Hz), got {row.frequency_hz!r}")
    return rows


@dataclass(frozen=True)
class Kick:
    """An instantaneous pose jump (the paper's wind gust), applied once.

    Parameters
    ----------
    time : float
        When it acts, s, ≥ 0; applied after the sample step that crosses this time.
    dx, dy : float
        Position jump, world frame, R_min units.
    dtheta : float
        Heading jump, rad (counter-clockwise positive).
    """

    time: float
    dx: float = 0.0
    dy: float = 0.0
    dtheta: float = 0.0

    def __post_init__(self) -> None:
        for name in ("time", "dx", "dy", "dtheta"):
            object.__setattr__(self, name, check_number(f"kick.{name}", getattr(self, name)))
        if self.time < 0.0:
            raise ValueError(f"kick.time must be >= 0 s, got {self.time!r}")

    def to_dict(self) -> dict[str, float]:
        """Return ``{"time", "dx", "dy", "dtheta"}``."""
        return {"time": self.time, "dx": self.dx, "dy": self.dy, "dtheta": self.dtheta}


@dataclass(frozen=True)
class Disturbance:
    """What pushes the robot besides its own motion: kicks and a constant drift.

    Parameters
    ----------
    kicks : sequence of Kick, optional
        Pose jumps at given times.
    drift : tuple of float, optional
        Constant velocity ``(vx, vy)`` added to the position, world frame, R_min/s.
    """

    kicks: tuple[Kick, ...] = ()
    drift: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        kicks = tuple(self.kicks)
        for k in kicks:
            if not isinstance(k, Kick):
                raise ValueError(f"kicks must hold Kick objects, got {k!r}")
        drift = tuple(self.drift)
        if len(drift) != 2:
            raise ValueError(f"drift must be (vx, vy), got {self.drift!r}")
        object.__setattr__(self, "kicks", kicks)
        object.__setattr__(self, "drift", tuple(check_number("drift", v, _LIMITS["drift"])
                                                for v in drift))

    @property
    def none(self) -> bool:
        """True when nothing disturbs the robot."""
        return not self.kicks and not any(self.drift)

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"drift", "kicks"}``."""
        return {"drift": list(self.drift), "kicks": [k.to_dict() for k in self.kicks]}


@dataclass(frozen=True, eq=False)
class Robot(HashedRecord):
    """The plant: motions per drive frequency, integrator, noise, disturbance, latency.

    Parameters
    ----------
    motions : mapping of str to Motion
        Motion per mode name; frequencies must be distinct.  May be empty when a
        ``response`` table says what the robot does.
    rmin_mm : float
        Length unit of this robot (its nominal R_min), mm.
    integrator : {"euler", "exact"}, optional
        Euler step of eq. (20) or exact arcs, over one sample.
    noise : {"none", "gauss", "uniform"}, optional
        Process noise kind, added after each driven sample.
    amplitude : float, optional
        Noise amplitude a ≥ 0: R_min units on x, y, rad on θ, per sample.
    disturbance : Disturbance, optional
        Kicks and drift.
    latency_frames : int, optional
        Samples between a command and the motion it selects, ≥ 0.
    response : sequence of ResponseRow, optional
        The response to any drive frequency, rows in increasing frequency (see the
        module docstring); empty: the robot moves only at its motions' frequencies.
    evidence : mapping, optional
        What the robot was identified from (logs' hashes, frame counts): plain
        TOML-compatible data, part of the content and hash.
    name, description : str, optional
        Identification.
    source : str, optional
        The file it was loaded from (not part of its content or hash; None for a
        robot built in code).
    """

    motions: Mapping[str, Motion]
    rmin_mm: float
    integrator: str = "euler"
    noise: str = "none"
    amplitude: float = 0.0
    disturbance: Disturbance = field(default_factory=Disturbance)
    latency_frames: int = 0
    response: tuple[ResponseRow, ...] = ()
    evidence: Mapping[str, Any] = field(default_factory=dict)
    name: str = "robot"
    description: str = ""
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        motions = dict(self.motions)
        object.__setattr__(self, "response", check_response(self.response))
        if not motions and not self.response:
            raise ValueError("motions must not be empty (or give a response table)")
        check_table("evidence", self.evidence)
        object.__setattr__(self, "evidence", MappingProxyType(dict(self.evidence)))
        for key, motion in motions.items():
            check_text("motions name", key)
            if not isinstance(motion, Motion):
                raise ValueError(f"motions.{key} must be a Motion, got {motion!r}")
        check_distinct_hz("motions", {n: m.frequency_hz for n, m in motions.items()},
                          FREQ_RTOL)
        object.__setattr__(self, "motions", MappingProxyType(motions))
        object.__setattr__(self, "rmin_mm", check_number("rmin_mm", self.rmin_mm,
                                                         _LIMITS["rmin_mm"], low_open=True))
        check_choice("integrator", self.integrator, INTEGRATORS)
        object.__setattr__(self, "amplitude", check_noise(self.noise, self.amplitude))
        if not isinstance(self.disturbance, Disturbance):
            raise ValueError(f"disturbance must be a Disturbance, got {self.disturbance!r}")
        object.__setattr__(self, "latency_frames",
                           check_int("latency_frames", self.latency_frames, 0, 1000))
        check_text("name", self.name)
        check_text("description", self.description, empty=True)

    @property
    def noisy(self) -> bool:
        """Whether any process noise is added."""
        return self.noise != "none" and self.amplitude > 0.0

    def motion_at(self, frequency_hz: float) -> Motion | None:
        """The motion driven at ``frequency_hz``, or None where the robot stands still.

        A motion of the robot's own at this frequency (relative tolerance 1e-6) comes
        first; else the response table, interpolated linearly between its rows; outside
        the table's range (or without one), None.
        """
        hz = check_number("frequency_hz", frequency_hz)
        for motion in self.motions.values():
            if math.isclose(motion.frequency_hz, hz, rel_tol=FREQ_RTOL):
                return motion
        rows = self.response
        if not rows or not (rows[0].frequency_hz * (1 - FREQ_RTOL) <= hz
                            <= rows[-1].frequency_hz * (1 + FREQ_RTOL)):
            return None
        f = [r.frequency_hz for r in rows]
        speed = float(np.interp(hz, f, [r.speed_mm_s for r in rows]))
        yaw = float(np.interp(hz, f, [r.yaw_rate_rad_s for r in rows]))
        return Motion(hz, speed / self.rmin_mm, yaw)

    def velocities_for(self, frequencies_hz: Sequence[float], unit_mm: float
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(u1, u2)`` of the motions at ``frequencies_hz``, in lengths of ``unit_mm``.

        Parameters
        ----------
        frequencies_hz : sequence of float
            The drive frequency of each controller mode, in code order.
        unit_mm : float
            The length unit of the caller's frame (the controller's R_min, mm).

        Returns
        -------
        u1, u2 : numpy.ndarray
            One entry per frequency, then two zeros (DONE and SAFE: output off).

        Raises
        ------
        ValueError
            If the robot has neither a motion at one of the frequencies nor a response
            table (with a table, a frequency outside its range stands still: zeros).
        """
        scale = self.rmin_mm / unit_mm
        u1, u2 = [], []
        for hz in frequencies_hz:
            motion = self.motion_at(hz)
            if motion is None and self.response:
                motion = Motion(hz, 0.0, 0.0)
            if motion is None:
                raise ValueError(f"robot {self.name!r} has no motion at {hz:g} Hz; it moves at "
                                 f"{sorted(m.frequency_hz for m in self.motions.values())} Hz")
            u1.append(motion.u1 * scale)
            u2.append(motion.u2)
        return np.array([*u1, 0.0, 0.0]), np.array([*u2, 0.0, 0.0])

    def replace(self, **changes: Any) -> Robot:
        """A copy with some constructor fields changed; ``source`` stays the file it
        derives from unless given (its content hash tells whether it still is that file)."""
        return Robot(**{**self._fields(), **changes})

    def scaled(self, *, speed: float = 1.0, rmin: float = 1.0) -> Robot:
        """A mismatched robot: every u1, u2 times ``speed``; turning radii times ``rmin``.

        Parameters
        ----------
        speed : float, optional
            Factor on every velocity (same radii, faster or slower robot), > 0.
        rmin : float, optional
            Factor on every turning radius (yaw rates divided by it), > 0.
        """
        for name, value in (("speed", speed), ("rmin", rmin)):
            check_number(f"{name} scale", value, (0.0, 100.0), low_open=True)
        motions = {n: Motion(m.frequency_hz, m.u1 * speed, m.u2 * speed / rmin)
                   for n, m in self.motions.items()}
        response = tuple(ResponseRow(r.frequency_hz, r.speed_mm_s * speed,
                                     r.yaw_rate_rad_s * speed / rmin, r.label)
                         for r in self.response)
        return self.replace(motions=motions, response=response)

    def content(self) -> dict[str, Any]:
        """Every field except the hash, as plain TOML-compatible data."""
        content: dict[str, Any] = {
            "schema_version": ROBOT_SCHEMA_VERSION, "name": self.name,
            "description": self.description, "rmin_mm": self.rmin_mm,
            "integrator": self.integrator, "latency_frames": self.latency_frames,
            "motions": {n: m.to_dict() for n, m in self.motions.items()},
            "noise": {"kind": self.noise, "amplitude": self.amplitude},
            "disturbance": self.disturbance.to_dict(),
        }
        # Only when present: a file without them keeps the hash it always had.
        if self.response:
            content["response"] = [r.to_dict() for r in self.response]
        if self.evidence:
            content["evidence"] = dict(self.evidence)
        return content

    def record(self) -> dict[str, Any]:
        """Which robot a result was obtained on: ``{"path", "content_hash", "name"}``
        (path None for a robot built in code, such as a nominal robot)."""
        return {"path": self.source, "content_hash": self.content_hash, "name": self.name}


def nominal_robot(controller: Any, **changes: Any) -> Robot:
    """The robot that moves exactly as ``controller``'s modes say.

    Parameters
    ----------
    controller : hybrid.controller.Controller
        Its modes (u1, u2, frequency) and R_min in mm become the robot's motions.
    **changes
        Robot fields to set (noise, amplitude, integrator, disturbance, ...).
    """
    motions = {n: Motion(m.frequency_hz, m.u1, m.u2) for n, m in controller.modes.items()}
    fields: dict[str, Any] = {"motions": motions, "rmin_mm": controller.rmin_mm,
                              "name": f"{controller.name}-nominal",
                              "description": f"the nominal robot of controller "
                                             f"{controller.name!r}"}
    fields.update(changes)
    return Robot(**fields)
