"""The robot model: what the robot really does, apart from what the controller believes.

A :class:`Robot` is the plant of the closed loop.  The controller (its modes, guards
and schedule) only chooses a drive frequency; the robot answers with a motion.  Two
files keep the two apart: ``controller.toml`` says what we decide, ``robot.toml``
what the robot does.  The nominal robot of a controller (:func:`nominal_robot`)
moves exactly as the controller's modes say; a mismatched robot (slower, wider
turns, noisier, late) is another robot, never another controller.

What a robot holds:

* **motions** — per drive frequency, the velocities ``u1`` (R_min per second along
  the heading, + forward) and ``u2`` (rad/s, counter-clockwise positive: a right
  turn is negative), keyed by a mode name for readers.  The simulator and the twin
  look a motion up by the frequency the controller (or the instrument) drives.
* **rmin_mm** — the robot's length unit, mm: the nominal minimum turning radius in
  which ``u1``, the noise, the kicks and the drift are expressed (as in the
  controller file).  A turning motion's radius is ``|u1/u2|`` of that unit.
* **integrator** — ``"euler"`` (paper eq. 20) or ``"exact"`` arcs
  (:func:`hybrid.modes.propagate`) over one sample.
* **process noise** — ``"none"``, ``"gauss"`` (``a·N(0, 1)``) or ``"uniform"``
  (``a·U[-1, 1]``) added to x, y (R_min units) and θ (rad) after every driven sample.
* **disturbances** (:class:`Disturbance`) — pose kicks at given times (the paper's
  air blower, §V-C) and a constant drift velocity.
* **latency** — ``latency_frames`` samples between a command and the motion it
  selects (the robot stands still until its first command arrives).
* **response** (optional) — what the robot does at *any* drive frequency: a table of
  rows (:class:`ResponseRow`: frequency, speed in mm/s, yaw rate in rad/s), linearly
  interpolated between rows; outside the table's range the robot stands still (no
  measurement says it moves there).  A frequency with a motion of its own takes that
  motion; any other frequency takes the table's.  ``softdubins identify`` writes the
  table it measured, with ``evidence`` (the logs' hashes and frame counts).

File format (schema version 1)::

    schema_version = 1
    name = "nominal"
    description = "..."
    rmin_mm = 30.0            # mm, the length unit of this file
    integrator = "euler"      # or "exact"
    latency_frames = 0        # samples
    content_hash = "sha256:..."

    [motions."S+"]
    frequency_hz = 30.0
    u1 = 0.37                 # R_min/s, + forward
    u2 = 0.0                  # rad/s, CCW positive

    [[response]]              # optional, rows in increasing frequency
    frequency_hz = 30.0
    speed_mm_s = 11.1         # along the heading; + forward, - backward
    yaw_rate_rad_s = 0.0      # CCW positive: a right (clockwise) turn is negative
    class = "S+"              # optional label: S+ | S- | R | left | other | none

    [noise]
    kind = "gauss"            # none | gauss | uniform
    amplitude = 0.01          # per sample: R_min units on x, y; rad on theta

    [disturbance]
    drift = [0.0, 0.0]        # R_min/s, world frame
    [[disturbance.kicks]]
    time = 10.0               # s
    dx = 0.0                  # R_min units
    dy = 1.5
    dtheta = 0.0              # rad
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from hybrid.checks import (
    check_choice,
    check_int,
    check_number,
    check_table,
    check_text,
    content_hash,
    read_record,
    write_record,
)
from hybrid.checks import verify_hash as check_hash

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
    "load_robot",
    "nominal_robot",
    "robot_from_dict",
    "save_robot",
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
_TOP_FIELDS: Final = ("schema_version", "name", "description", "rmin_mm", "integrator",
                      "latency_frames", "motions", "response", "noise", "disturbance",
                      "evidence", "content_hash")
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


def _check_response(rows: Sequence[ResponseRow]) -> tuple[ResponseRow, ...]:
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
class Robot:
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
        object.__setattr__(self, "response", _check_response(self.response))
        if not motions and not self.response:
            raise ValueError("motions must not be empty (or give a response table)")
        if not isinstance(self.evidence, Mapping):
            raise ValueError(f"evidence must be a table, got {self.evidence!r}")
        object.__setattr__(self, "evidence", MappingProxyType(dict(self.evidence)))
        for key, motion in motions.items():
            check_text("motions name", key)
            if not isinstance(motion, Motion):
                raise ValueError(f"motions.{key} must be a Motion, got {motion!r}")
        names = list(motions)
        for i, a in enumerate(names):
            for b in names[:i]:
                if math.isclose(motions[a].frequency_hz, motions[b].frequency_hz,
                                rel_tol=FREQ_RTOL):
                    raise ValueError(f"motions.{a}.frequency_hz equals that of {b} "
                                     f"({motions[a].frequency_hz!r} Hz): frequencies must be "
                                     "distinct")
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

    def __reduce__(self) -> tuple[Any, ...]:
        # MappingProxyType does not pickle: rebuild from plain fields (for worker processes).
        return (_rebuild, (dict(self.motions), {**self._fields(), "source": self.source}))

    def _fields(self) -> dict[str, Any]:
        fields = {k: getattr(self, k) for k in ("rmin_mm", "integrator", "noise", "amplitude",
                                                 "disturbance", "latency_frames", "response",
                                                 "name", "description")}
        return {**fields, "evidence": dict(self.evidence)}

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
        fields = {"motions": dict(self.motions), **self._fields(), "source": self.source}
        fields.update(changes)
        return Robot(**fields)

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

    # --------------------------------------------------------------- record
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

    @property
    def content_hash(self) -> str:
        """``"sha256:<hex>"`` of the canonical JSON of :meth:`content`."""
        return content_hash(self.content())

    def to_dict(self) -> dict[str, Any]:
        """:meth:`content` plus ``content_hash``."""
        return {**self.content(), "content_hash": self.content_hash}

    def record(self) -> dict[str, Any]:
        """Which robot a result was obtained on: ``{"path", "content_hash", "name"}``
        (path None for a robot built in code, such as a nominal robot)."""
        return {"path": self.source, "content_hash": self.content_hash, "name": self.name}


def _rebuild(motions: dict[str, Motion], fields: dict[str, Any]) -> Robot:
    return Robot(motions=motions, **fields)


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


# ----------------------------------------------------------------------- file I/O

def save_robot(robot: Robot, path: str | Path) -> Path:
    """Write ``robot`` as TOML (with its content hash); returns the path."""
    return write_record(robot.to_dict(), path)


def load_robot(path: str | Path) -> Robot:
    """Read and validate a robot file.

    Raises
    ------
    ValueError
        Naming the field, for a malformed, out-of-range or tampered file.
    OSError
        If the file cannot be read.
    """
    try:
        return robot_from_dict(read_record(path), source=str(path))
    except ValueError as exc:
        raise ValueError(f"robot file {str(path)!r}: {exc}") from None


def robot_from_dict(data: Mapping[str, Any], *, verify_hash: bool = True,
                    source: str | None = None) -> Robot:
    """Build a robot from file data, validating every field by name."""
    check_table("", data, _TOP_FIELDS, ("schema_version", "rmin_mm", "content_hash"))
    version = data["schema_version"]
    if isinstance(version, bool) or version != ROBOT_SCHEMA_VERSION:
        raise ValueError(f"schema_version must be {ROBOT_SCHEMA_VERSION}, got {version!r}")
    noise = check_table("noise", data.get("noise", {}), ("kind", "amplitude"))
    robot = Robot(
        motions=_motions_from_dict(data.get("motions", {})), rmin_mm=data["rmin_mm"],
        integrator=data.get("integrator", "euler"), noise=noise.get("kind", "none"),
        amplitude=noise.get("amplitude", 0.0),
        disturbance=_disturbance_from_dict(data.get("disturbance", {})),
        latency_frames=data.get("latency_frames", 0),
        response=_response_from_list(data.get("response", [])),
        evidence=check_table("evidence", data.get("evidence", {})),
        name=data.get("name", "robot"),
        description=data.get("description", ""), source=source)
    if verify_hash:
        check_hash(data["content_hash"], robot.content_hash)
    return robot


def _motions_from_dict(data: Any) -> dict[str, Motion]:
    table = check_table("motions", data)
    out = {}
    for name, spec in table.items():
        where = f"motions.{name}"
        spec = check_table(where, spec, ("frequency_hz", "u1", "u2"),
                           ("frequency_hz", "u1", "u2"))
        try:
            out[name] = Motion(spec["frequency_hz"], spec["u1"], spec["u2"])
        except ValueError as exc:
            raise ValueError(f"{where}.{exc}") from None
    return out


def _response_from_list(data: Any) -> tuple[ResponseRow, ...]:
    if not isinstance(data, list):
        raise ValueError(f"response must be an array of tables ([[response]]), got {data!r}")
    rows = []
    for i, spec in enumerate(data):
        where = f"response[{i}]"
        spec = check_table(where, spec, ("frequency_hz", "speed_mm_s", "yaw_rate_rad_s", "class"),
                           ("frequency_hz", "speed_mm_s", "yaw_rate_rad_s"))
        try:
            rows.append(ResponseRow(spec["frequency_hz"], spec["speed_mm_s"],
                                    spec["yaw_rate_rad_s"], spec.get("class")))
        except ValueError as exc:
            raise ValueError(f"{where}.{exc}") from None
    return _check_response(rows)


def _disturbance_from_dict(data: Any) -> Disturbance:
    table = check_table("disturbance", data, ("drift", "kicks"))
    drift = table.get("drift", [0.0, 0.0])
    if not isinstance(drift, list) or len(drift) != 2:
        raise ValueError(f"disturbance.drift must be [vx, vy], got {drift!r}")
    kicks = table.get("kicks", [])
    if not isinstance(kicks, list):
        raise ValueError(f"disturbance.kicks must be an array of tables, got {kicks!r}")
    out = []
    for i, k in enumerate(kicks):
        k = check_table(f"disturbance.kicks[{i}]", k, ("time", "dx", "dy", "dtheta"), ("time",))
        out.append(Kick(**k))
    return Disturbance(kicks=tuple(out), drift=(drift[0], drift[1]))

