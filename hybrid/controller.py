"""The controller: the one place the control law lives, and its TOML file.

A :class:`Controller` bundles the modes (name, u1, u2, drive frequency), the guard
layout, the threshold schedule, the goal radius, the sample time, R_min in mm, an
evidence table and a content hash.  The simulator and the bench executor call the
same object: :meth:`Controller.observe` then :meth:`Controller.select`.

File format (schema version 1)::

    schema_version = 1
    name = "paper"
    description = "..."
    sample_time = 0.0666666        # s
    goal_radius = 0.25             # R_min units
    rmin_mm = 30.0                 # mm, converts normalised lengths at the bench
    hysteresis = 0.0               # rad
    content_hash = "sha256:..."    # of every other field, canonical JSON

    [modes."S+"]                   # in code order
    u1 = 0.37                      # 1/s (R_min per second), signed
    u2 = 0.0                       # rad/s, world frame (negative = clockwise)
    frequency_hz = 30.0            # drive frequency that selects this motion

    [schedule]                     # see hybrid.schedules.PowerSchedule / KnotSchedule
    kind = "power"
    far = 0.1
    ...

    [layout]                       # see hybrid.guards.layout_from_dict
    name = "paper"
    [[layout.guards]]
    mode = "R"
    [[layout.guards.cells]]
    lo = { pi = 0.0, vt = 1.0, closed = false }
    hi = { pi = 1.0, vt = 0.0, closed = true }

    [robot]                        # optional: the robot file it was tuned for
    content_hash = "sha256:..."    # that file's content hash
    name = "bench-1"               # that file's robot name

    [[evidence]]                   # optional, any number
    metric = "reach_rate"
    value = 0.98
    ci = [0.97, 0.99]
    runs = 5000
    source = "softdubins simulate ..."
    conditions = { noise = "gauss", amplitude = 0.01 }

Loading validates every field and raises :class:`ValueError` naming the field for a
malformed, out-of-range or tampered (hash mismatch) file.

**Tuned for a robot.**  :func:`on_robot` puts a controller on a robot file's modes
(its motions ``S+``, ``S-`` and ``R`` become the modes, its R_min the controller's)
and records that file in the ``[robot]`` table (:class:`RobotRecord`), which the
content hash covers.  A controller without the table (every file written before it
existed) is for no robot in particular, and keeps the hash it always had.

**Placeholders.**  The paper gives neither the drive frequencies nor R_min in mm.
:func:`paper_controller` uses S- 10 Hz, S+ 30 Hz, R 50 Hz — ordered as §II
describes (backward at low, forward at medium, turning at high frequency) — and
R_min = 30 mm; calibrate both on the bench and override them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.automaton import DONE, SAFE, Automaton, Observation, observe
from hybrid.checks import (
    check_int,
    check_number,
    check_table,
    check_text,
    content_hash,
    read_record,
    write_record,
)
from hybrid.checks import verify_hash as check_hash
from hybrid.guards import LAYOUTS, Layout, PartitionError, layout_from_dict
from hybrid.modes import PAPER_MODES, Mode
from hybrid.schedules import PAPER_SCHEDULE, Schedule, schedule_from_dict

if TYPE_CHECKING:
    from hybrid.robot import Robot

__all__ = [
    "DEFAULT_FREQUENCIES_HZ",
    "DEFAULT_GOAL_RADIUS",
    "DEFAULT_RMIN_MM",
    "DEFAULT_SAMPLE_TIME",
    "SCHEMA_VERSION",
    "Controller",
    "ModeSpec",
    "Observation",
    "RobotRecord",
    "controller_from_dict",
    "load_controller",
    "modes_from_robot",
    "on_robot",
    "paper_controller",
    "save_controller",
]

SCHEMA_VERSION: Final = 1
#: Camera frame period of the paper's bench, s (15 frames per second).
DEFAULT_SAMPLE_TIME: Final = 1.0 / 15.0
#: Reach radius in R_min units (the paper does not state one; 1/4 of R_min is about
#: ten times the largest step per sample, 0.027).
DEFAULT_GOAL_RADIUS: Final = 0.25
#: Placeholder R_min in mm (the paper does not give it).
DEFAULT_RMIN_MM: Final = 30.0
#: Placeholder drive frequencies in Hz (the paper does not give them).
DEFAULT_FREQUENCIES_HZ: Final[Mapping[str, float]] = MappingProxyType(
    {"S+": 30.0, "S-": 10.0, "R": 50.0})

#: Limits checked on load (and on construction).
LIMITS: Final[Mapping[str, tuple[float, float]]] = MappingProxyType({
    "u1": (-10.0, 10.0),            # 1/s
    "u2": (-10.0, 10.0),            # rad/s
    "frequency_hz": (1e-3, 1e5),    # Hz
    "sample_time": (1e-4, 10.0),    # s
    "goal_radius": (1e-6, 100.0),   # R_min units
    "rmin_mm": (1e-3, 1e5),         # mm
})

_TOP_FIELDS: Final = ("schema_version", "name", "description", "sample_time", "goal_radius",
                      "rmin_mm", "hysteresis", "modes", "schedule", "layout", "robot",
                      "evidence", "content_hash")
_EVIDENCE_FIELDS: Final = {"metric", "value", "ci", "runs", "source", "note", "conditions"}
_HASH_PATTERN: Final = re.compile(r"sha256:[0-9a-f]{64}")


@dataclass(frozen=True)
class ModeSpec:
    """One actuated mode of the controller.

    Parameters
    ----------
    name : str
        Mode name (e.g. ``"S+"``); ``"DONE"`` and ``"SAFE"`` are reserved.
    u1 : float
        Normalised linear velocity, 1/s, signed (negative: backward).
    u2 : float
        World-frame yaw rate, rad/s (negative: clockwise, right turn).
    frequency_hz : float
        Drive frequency that selects this motion, Hz.
    """

    name: str
    u1: float
    u2: float
    frequency_hz: float

    def __post_init__(self) -> None:
        where = f"modes.{self.name}"
        check_text("modes name", self.name)
        if self.name in (DONE, SAFE):
            raise ValueError(f"modes: the name {self.name!r} is reserved")
        for key in ("u1", "u2", "frequency_hz"):
            object.__setattr__(self, key, check_number(f"{where}.{key}", getattr(self, key),
                                                  LIMITS[key]))

    @property
    def mode(self) -> Mode:
        """The kinematic :class:`hybrid.modes.Mode`."""
        return Mode(self.name, self.u1, self.u2)

    def to_dict(self) -> dict[str, float]:
        """Return ``{"u1", "u2", "frequency_hz"}`` (the name is the table key)."""
        return {"u1": self.u1, "u2": self.u2, "frequency_hz": self.frequency_hz}


@dataclass(frozen=True)
class RobotRecord:
    """The robot file a controller was tuned for (the ``[robot]`` table).

    Parameters
    ----------
    content_hash : str
        The robot file's content hash, ``"sha256:<64 hex digits>"``
        (:attr:`hybrid.robot.Robot.content_hash`).
    name : str
        The robot's name in that file.
    """

    content_hash: str
    name: str

    def __post_init__(self) -> None:
        if not (isinstance(self.content_hash, str) and _HASH_PATTERN.fullmatch(self.content_hash)):
            raise ValueError(f"robot.content_hash must be 'sha256:' and 64 hex digits, got "
                             f"{self.content_hash!r}")
        check_text("robot.name", self.name)

    @classmethod
    def of(cls, robot: Robot) -> RobotRecord:
        """The record of ``robot``: its content hash and name."""
        return cls(robot.content_hash, robot.name)

    def to_dict(self) -> dict[str, str]:
        """Return ``{"content_hash", "name"}``."""
        return {"content_hash": self.content_hash, "name": self.name}


def _evidence_entry(i: int, entry: Any) -> dict[str, Any]:
    where = f"evidence[{i}]"
    if not isinstance(entry, Mapping):
        raise ValueError(f"{where} must be a table, got {entry!r}")
    for key in entry:
        if key not in _EVIDENCE_FIELDS:
            raise ValueError(f"{where}.{key} is not a known field")
    for key in ("metric", "value"):
        if key not in entry:
            raise ValueError(f"{where}.{key} is missing")
    out: dict[str, Any] = {"metric": check_text(f"{where}.metric", entry["metric"]),
                           "value": check_number(f"{where}.value", entry["value"])}
    if "ci" in entry:
        ci = entry["ci"]
        if not isinstance(ci, list | tuple) or len(ci) != 2:
            raise ValueError(f"{where}.ci must be [low, high], got {ci!r}")
        lo, hi = (check_number(f"{where}.ci", c) for c in ci)
        if not lo <= out["value"] <= hi:
            raise ValueError(f"{where}.ci must satisfy low <= value <= high, got {ci!r}")
        out["ci"] = [lo, hi]
    if "runs" in entry:
        runs = entry["runs"]
        out["runs"] = check_int(f"{where}.runs", runs, 1)
    for key in ("source", "note"):
        if key in entry:
            out[key] = check_text(f"{where}.{key}", entry[key], empty=True)
    if "conditions" in entry:
        out["conditions"] = _conditions(f"{where}.conditions", entry["conditions"])
    return out


def _conditions(where: str, data: Any) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise ValueError(f"{where} must be a table, got {data!r}")
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, bool | str):
            out[key] = value
        elif isinstance(value, int | float):
            out[key] = check_number(f"{where}.{key}", value)
        elif isinstance(value, list | tuple):
            out[key] = [check_number(f"{where}.{key}", x) for x in value]
        else:
            raise ValueError(f"{where}.{key} must be a string, number, boolean or list of "
                             f"numbers, got {value!r}")
    return out


@dataclass(frozen=True, eq=False)
class Controller:
    """A complete feedback controller (the only place the control law lives).

    Parameters
    ----------
    modes : mapping of str to ModeSpec
        The actuated modes, in code order.
    layout : Layout
        Guard layout over (s/s0, v); checked to be a partition.
    schedule : Schedule
        Threshold v_t(s/s0), rad.
    goal_radius : float
        Reach radius, R_min units.
    sample_time : float
        Control period, s.
    rmin_mm : float
        R_min in mm (length unit of the normalised frame at the bench).
    hysteresis : float, optional
        Guard widening for the previous mode, rad (0: none, as in the paper).
    name, description : str, optional
        Identification.
    evidence : sequence of dict, optional
        Evidence records (see the module docstring).
    robot : RobotRecord, optional
        The robot file it was tuned for (None: no robot in particular).
    """

    modes: Mapping[str, ModeSpec]
    layout: Layout
    schedule: Schedule
    goal_radius: float = DEFAULT_GOAL_RADIUS
    sample_time: float = DEFAULT_SAMPLE_TIME
    rmin_mm: float = DEFAULT_RMIN_MM
    hysteresis: float = 0.0
    name: str = "controller"
    description: str = ""
    evidence: tuple[Mapping[str, Any], ...] = ()
    robot: RobotRecord | None = None
    automaton: Automaton = field(init=False, repr=False)

    def __post_init__(self) -> None:
        modes = dict(self.modes)
        if not modes:
            raise ValueError("modes must not be empty")
        for key, spec in modes.items():
            if not isinstance(spec, ModeSpec) or spec.name != key:
                raise ValueError(f"modes.{key} must be a ModeSpec named {key!r}, got {spec!r}")
        freqs = [m.frequency_hz for m in modes.values()]
        for i, f in enumerate(freqs):
            for j in range(i):
                if math.isclose(f, freqs[j], rel_tol=1e-6):
                    names = list(modes)
                    raise ValueError(f"modes.{names[i]}.frequency_hz equals that of "
                                     f"{names[j]} ({f!r} Hz): frequencies must be distinct")
        object.__setattr__(self, "modes", MappingProxyType(modes))
        for key in ("goal_radius", "sample_time", "rmin_mm"):
            object.__setattr__(self, key, check_number(key, getattr(self, key), LIMITS[key],
                                                  low_open=True))
        object.__setattr__(self, "hysteresis",
                           check_number("hysteresis", self.hysteresis, (0.0, math.pi / 2)))
        check_text("name", self.name)
        check_text("description", self.description, empty=True)
        object.__setattr__(self, "evidence",
                           tuple(_evidence_entry(i, e) for i, e in enumerate(self.evidence)))
        if self.robot is not None and not isinstance(self.robot, RobotRecord):
            raise ValueError(f"robot must be a RobotRecord or None, got {self.robot!r}")
        try:
            automaton = Automaton(tuple(modes), self.layout, self.schedule, self.goal_radius,
                                  self.hysteresis)
        except PartitionError as exc:
            raise ValueError(f"layout: {exc}") from exc
        except ValueError as exc:
            raise ValueError(f"layout: {exc}") from None
        object.__setattr__(self, "automaton", automaton)

    # ------------------------------------------------------------- the law
    @property
    def mode_names(self) -> tuple[str, ...]:
        """Actuated mode names, in code order."""
        return tuple(self.modes)

    def observe(self, pose: ArrayLike, goal_xy: ArrayLike, s0: ArrayLike) -> Observation:
        """Observation (s, s/s0, v, valid) of poses; see :func:`hybrid.automaton.observe`.

        Parameters
        ----------
        pose : array_like, shape (..., 3)
            ``[x, y, theta]``, world frame, normalised lengths (R_min = 1), rad.
        goal_xy : array_like, shape (..., 2)
            Goal positions, world frame, normalised.
        s0 : array_like, shape (...)
            Distance to the goal when it was set, normalised.
        """
        return observe(pose, goal_xy, s0)

    def threshold(self, s_ratio: ArrayLike) -> NDArray[np.float64]:
        """Threshold v_t in rad at normalised distances ``s_ratio`` = s/s0."""
        return self.schedule(s_ratio)

    def select_codes(self, obs: Observation,
                     previous: NDArray[np.intp] | None = None) -> NDArray[np.intp]:
        """Vectorised selection as integer codes (modes in order, then DONE, SAFE)."""
        return self.automaton.select_codes(obs, previous)

    def select(self, obs: Observation, previous: ArrayLike | None = None) -> NDArray[np.str_]:
        """Vectorised mode selection.

        Parameters
        ----------
        obs : Observation
            From :meth:`observe`.
        previous : array_like of str, optional
            The modes chosen at the previous sample (same shape; None or "" for none).
            Used for hysteresis and to keep DONE absorbing.

        Returns
        -------
        numpy.ndarray of str
            Names among :attr:`mode_names` + ``("DONE", "SAFE")``.
        """
        prev = None if previous is None else self.automaton.codes_of(previous)
        return self.automaton.names_of(self.automaton.select_codes(obs, prev))

    # ---------------------------------------------------------- frequencies
    def frequency_of(self, name: str) -> float:
        """Drive frequency in Hz of mode ``name``.

        Raises
        ------
        ValueError
            For DONE and SAFE (output off: they have no frequency) and unknown names.
        """
        if name in (DONE, SAFE):
            raise ValueError(f"mode {name!r} turns the output off; it has no frequency")
        if name not in self.modes:
            raise ValueError(f"unknown mode {name!r}; expected one of {list(self.modes)}")
        return self.modes[name].frequency_hz

    def velocities(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(u1, u2)`` arrays indexed by code; DONE and SAFE have zero velocity."""
        u1 = np.array([m.u1 for m in self.modes.values()] + [0.0, 0.0])
        u2 = np.array([m.u2 for m in self.modes.values()] + [0.0, 0.0])
        return u1, u2

    # --------------------------------------------------------------- record
    def content(self) -> dict[str, Any]:
        """Every field except the hash, as plain TOML-compatible data (``robot`` only
        when set, so that a controller for no robot keeps the hash it always had)."""
        content: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "name": self.name,
            "description": self.description,
            "sample_time": self.sample_time,
            "goal_radius": self.goal_radius,
            "rmin_mm": self.rmin_mm,
            "hysteresis": self.hysteresis,
            "modes": {n: m.to_dict() for n, m in self.modes.items()},
            "schedule": self.schedule.to_dict(),
            "layout": self.layout.to_dict(),
            "evidence": [dict(e) for e in self.evidence],
        }
        if self.robot is not None:
            content["robot"] = self.robot.to_dict()
        return content

    @property
    def content_hash(self) -> str:
        """``"sha256:<hex>"`` of the canonical JSON of :meth:`content`."""
        return content_hash(self.content())

    def to_dict(self) -> dict[str, Any]:
        """:meth:`content` plus ``content_hash``."""
        return {**self.content(), "content_hash": self.content_hash}

    def replace(self, **changes: Any) -> Controller:
        """A copy with some constructor fields changed (``layout`` may be a name)."""
        fields = self._fields()
        fields.update(changes)
        if isinstance(fields["layout"], str):
            fields["layout"] = _named_layout(fields["layout"])
        return Controller(**fields)

    def _fields(self) -> dict[str, Any]:
        """The constructor fields (``modes`` as a plain dict)."""
        fields = {k: getattr(self, k) for k in ("layout", "schedule", "goal_radius",
                                                 "sample_time", "rmin_mm", "hysteresis", "name",
                                                 "description", "evidence", "robot")}
        return {"modes": dict(self.modes), **fields}

    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        """Pickle as the constructor fields (a read-only ``modes`` proxy does not pickle).

        The copy is rebuilt by the constructor: validated, with the same content hash.
        """
        return _controller_of, (self._fields(),)


def _controller_of(fields: dict[str, Any]) -> Controller:
    """Rebuild a pickled :class:`Controller` from its constructor fields."""
    return Controller(**fields)


def _named_layout(name: str) -> Layout:
    if name not in LAYOUTS:
        raise ValueError(f"layout must be one of {sorted(LAYOUTS)}, got {name!r}")
    return LAYOUTS[name]


def paper_controller(**overrides: Any) -> Controller:
    """The paper's controller: modes of eq. (16–18), eq. (19) schedule, Table III layout.

    Defaults: goal radius :data:`DEFAULT_GOAL_RADIUS` (0.25 R_min), sample time 1/15 s,
    no hysteresis, placeholder frequencies :data:`DEFAULT_FREQUENCIES_HZ` and
    placeholder R_min :data:`DEFAULT_RMIN_MM` (the paper gives neither).

    Parameters
    ----------
    **overrides
        Any :class:`Controller` field; ``layout`` may be a built-in name
        (``"paper"``, ``"rsminus"``, ``"forward"``), and ``frequencies`` a mapping
        mode name → Hz replacing some of the default frequencies.
    """
    freqs = dict(DEFAULT_FREQUENCIES_HZ)
    freqs.update(overrides.pop("frequencies", {}))
    layout = overrides.pop("layout", "paper")
    if isinstance(layout, str):
        layout = _named_layout(layout)
    modes = {m.name: ModeSpec(m.name, m.u1, m.u2, freqs[m.name])
             for m in (PAPER_MODES.forward, PAPER_MODES.backward, PAPER_MODES.right)
             if m.name in layout.mode_names}
    fields: dict[str, Any] = {"modes": modes, "layout": layout, "schedule": PAPER_SCHEDULE,
                              "name": "paper" if layout.name == "paper" else f"paper-{layout.name}",
                              "description": layout.description}
    fields.update(overrides)
    return Controller(**fields)


#: What each mode of a robot must do to be usable: (test on (u1, u2), what it must be).
_USABLE: Final[Mapping[str, tuple[Any, str]]] = MappingProxyType({
    "S+": (lambda u1, u2: u1 > 0.0, "move forward (u1 > 0)"),
    "S-": (lambda u1, u2: u1 < 0.0, "move backward (u1 < 0)"),
    "R": (lambda u1, u2: u1 > 0.0 and u2 < 0.0,
          "turn clockwise moving forward (u1 > 0, u2 < 0)"),
})


def _robot_label(robot: Robot) -> str:
    """``robot file 'PATH'``, or ``robot 'NAME'`` for a robot built in code."""
    return f"robot file {robot.source!r}" if robot.source else f"robot {robot.name!r}"


def modes_from_robot(robot: Robot) -> dict[str, ModeSpec]:
    """The modes ``S+``, ``S-`` and ``R`` of a robot: its motions of those names.

    Each becomes a :class:`ModeSpec` with the motion's drive frequency (Hz), ``u1``
    (the robot's R_min per second) and ``u2`` (rad/s, counter-clockwise positive).

    Parameters
    ----------
    robot : hybrid.robot.Robot
        A robot (e.g. identified on the bench, :func:`hybrid.robot.load_robot`).

    Raises
    ------
    ValueError
        Naming the robot file and the mode, if a motion is missing or does not do
        what its mode must (S+ forward, S- backward, R a forward clockwise arc).
    """
    modes = {}
    for name, (usable, must) in _USABLE.items():
        motion = robot.motions.get(name)
        if motion is None:
            raise ValueError(f"{_robot_label(robot)} has no usable mode {name}: it has no "
                             f"motion named {name!r} (its motions: "
                             f"{', '.join(robot.motions) or 'none'})")
        if not usable(motion.u1, motion.u2):
            raise ValueError(f"{_robot_label(robot)} has no usable mode {name}: it must {must}, "
                             f"got u1 = {motion.u1:g} R_min/s, u2 = {motion.u2:g} rad/s")
        modes[name] = ModeSpec(name, motion.u1, motion.u2, motion.frequency_hz)
    return modes


def on_robot(ctrl: Controller, robot: Robot, **changes: Any) -> Controller:
    """``ctrl`` on ``robot``'s modes, recording the robot, in one construction.

    Every mode of ``ctrl`` becomes the robot's mode of that name
    (:func:`modes_from_robot`), ``rmin_mm`` becomes the robot's and ``robot`` its
    :class:`RobotRecord`; the layout, schedule and the rest are kept.

    Parameters
    ----------
    ctrl : Controller
        A controller whose modes are among ``S+``, ``S-``, ``R``.
    robot : hybrid.robot.Robot
        The robot it is for.
    **changes
        Other :class:`Controller` fields to set at the same time.

    Raises
    ------
    ValueError
        As :func:`modes_from_robot`, or for a mode of ``ctrl`` that is not one of these.
    """
    modes = modes_from_robot(robot)
    unknown = [n for n in ctrl.modes if n not in modes]
    if unknown:
        raise ValueError(f"controller {ctrl.name!r} has modes {unknown} that a robot file "
                         f"does not give (only {', '.join(modes)})")
    return ctrl.replace(modes={n: modes[n] for n in ctrl.modes}, rmin_mm=robot.rmin_mm,
                        robot=RobotRecord.of(robot), **changes)


# -------------------------------------------------------------------- file I/O


def save_controller(ctrl: Controller, path: str | Path) -> Path:
    """Write ``ctrl`` as TOML (with its content hash); returns the path."""
    return write_record(ctrl.to_dict(), path)


def load_controller(path: str | Path) -> Controller:
    """Read and validate a controller file.

    Raises
    ------
    ValueError
        Naming the field, for a malformed, out-of-range or tampered file (a content
        hash that does not match the other fields).
    OSError
        If the file cannot be read.
    """
    return controller_from_dict(read_record(path))


def controller_from_dict(data: Mapping[str, Any], *, verify_hash: bool = True) -> Controller:
    """Build a controller from file data, validating every field (see :func:`load_controller`)."""
    for key in data:
        if key not in _TOP_FIELDS:
            raise ValueError(f"{key} is not a known field of a controller file")
    for key in ("schema_version", "modes", "schedule", "layout", "sample_time", "goal_radius",
                "rmin_mm", "content_hash"):
        if key not in data:
            raise ValueError(f"{key} is missing")
    version = data["schema_version"]
    if isinstance(version, bool) or version != SCHEMA_VERSION:
        raise ValueError(f"schema_version must be {SCHEMA_VERSION}, got {version!r}")
    ctrl = Controller(
        modes=_modes_from_dict(data["modes"]),
        layout=layout_from_dict(data["layout"]),
        schedule=schedule_from_dict(check_table("schedule", data["schedule"])),
        goal_radius=data["goal_radius"],
        sample_time=data["sample_time"],
        rmin_mm=data["rmin_mm"],
        hysteresis=data.get("hysteresis", 0.0),
        name=data.get("name", "controller"),
        description=data.get("description", ""),
        evidence=tuple(_list("evidence", data.get("evidence", []))),
        robot=_robot_record(data["robot"]) if "robot" in data else None,
    )
    if verify_hash:
        check_hash(data["content_hash"], ctrl.content_hash)
    return ctrl


def _robot_record(data: Any) -> RobotRecord:
    table = check_table("robot", data, ("content_hash", "name"), ("content_hash", "name"))
    return RobotRecord(table["content_hash"], table["name"])


def _list(name: str, value: Any) -> Sequence[Any]:
    if not isinstance(value, list):
        raise ValueError(f"{name} must be an array of tables, got {value!r}")
    return value


def _modes_from_dict(data: Any) -> dict[str, ModeSpec]:
    table = check_table("modes", data)
    if not table:
        raise ValueError("modes must not be empty")
    modes = {}
    for name, spec in table.items():
        where = f"modes.{name}"
        spec = check_table(where, spec)
        for key in spec:
            if key not in ("u1", "u2", "frequency_hz"):
                raise ValueError(f"{where}.{key} is not a known field")
        for key in ("u1", "u2", "frequency_hz"):
            if key not in spec:
                raise ValueError(f"{where}.{key} is missing")
        modes[name] = ModeSpec(name, spec["u1"], spec["u2"], spec["frequency_hz"])
    return modes
