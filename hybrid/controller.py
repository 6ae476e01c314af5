"""The controller: the one place the control law lives.

A :class:`Controller` bundles the modes (name, u1, u2, drive frequency), the guard
layout, the threshold schedule, the goal radius, the sample time, R_min in mm, an
evidence table and a content hash.  The simulator and the bench executor call the
same object: :meth:`Controller.observe` then :meth:`Controller.select`.

The TOML file (its format, loading and validation) is :mod:`hybrid.controller_file`.

**Tuned for a robot**: see :mod:`hybrid.robot_modes` and :class:`RobotRecord`.

**Placeholders.**  The paper gives neither the drive frequencies nor R_min in mm.
:func:`paper_controller` uses S- 10 Hz, S+ 30 Hz, R 50 Hz — ordered as §II
describes (backward at low, forward at medium, turning at high frequency) — and
R_min = 30 mm; calibrate both on the bench and override them.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.automaton import DONE, SAFE, Automaton, Observation, observe
from hybrid.checks import (
    HashedRecord,
    check_distinct_hz,
    check_int,
    check_number,
    check_table,
    check_text,
)
from hybrid.guards import LAYOUTS, Layout
from hybrid.modes import PAPER_MODES, Mode, ModeSet
from hybrid.partition import PartitionError
from hybrid.schedules import PAPER_SCHEDULE, Schedule
from hybrid.synthesis import KIND as SYNTHESIS
from hybrid.synthesis import SynthesisLayout

if TYPE_CHECKING:
    from hybrid.robot import Robot

__all__ = [
    "DEFAULT_FREQUENCIES_HZ",
    "DEFAULT_GOAL_RADIUS",
    "DEFAULT_HEADING_TOLERANCE",
    "DEFAULT_RMIN_MM",
    "DEFAULT_SAMPLE_TIME",
    "LAYOUT_NAMES",
    "SCHEMA_VERSION",
    "Controller",
    "ModeSpec",
    "RobotRecord",
    "paper_controller",
    "planner_modes",
]

SCHEMA_VERSION: Final = 1
#: Camera frame period of the paper's bench, s (15 frames per second).
DEFAULT_SAMPLE_TIME: Final = 1.0 / 15.0
#: Reach radius in R_min units (the paper does not state one; 1/4 of R_min is about
#: ten times the largest step per sample, 0.027).
DEFAULT_GOAL_RADIUS: Final = 0.25
#: Heading tolerance of a pose goal, rad (5°).
DEFAULT_HEADING_TOLERANCE: Final = math.radians(5.0)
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

_EVIDENCE_FIELDS: Final = ("metric", "value", "ci", "runs", "source", "note", "conditions")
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
    entry = check_table(where, entry, _EVIDENCE_FIELDS, ("metric", "value"))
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
        out["runs"] = check_int(f"{where}.runs", entry["runs"], 1)
    for key in ("source", "note"):
        if key in entry:
            out[key] = check_text(f"{where}.{key}", entry[key], empty=True)
    if "conditions" in entry:
        out["conditions"] = _conditions(f"{where}.conditions", entry["conditions"])
    return out


def _conditions(where: str, data: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in check_table(where, data).items():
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
class Controller(HashedRecord):
    """A complete feedback controller (the only place the control law lives).

    Parameters
    ----------
    modes : mapping of str to ModeSpec
        The actuated modes, in code order.
    layout : Layout or SynthesisLayout
        Guard layout over (s/s0, v), checked to be a partition; or the optimal
        synthesis over (s, v) (:mod:`hybrid.synthesis`), whose table must have been
        computed for these modes and this goal radius.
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
    heading_tolerance : float, optional
        For a goal with a heading (a pose; the synthesis layout only): the largest
        |θ − φ| at which it counts as reached, rad (default 5°).
    name, description : str, optional
        Identification.
    evidence : sequence of dict, optional
        Evidence records (see :mod:`hybrid.controller_file`).
    robot : RobotRecord, optional
        The robot file it was tuned for (None: no robot in particular).
    """

    modes: Mapping[str, ModeSpec]
    layout: Layout | SynthesisLayout
    schedule: Schedule
    goal_radius: float = DEFAULT_GOAL_RADIUS
    sample_time: float = DEFAULT_SAMPLE_TIME
    rmin_mm: float = DEFAULT_RMIN_MM
    hysteresis: float = 0.0
    heading_tolerance: float = DEFAULT_HEADING_TOLERANCE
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
        check_distinct_hz("modes", {n: m.frequency_hz for n, m in modes.items()})
        object.__setattr__(self, "modes", MappingProxyType(modes))
        for key in ("goal_radius", "sample_time", "rmin_mm"):
            object.__setattr__(self, key, check_number(key, getattr(self, key), LIMITS[key],
                                                  low_open=True))
        object.__setattr__(self, "hysteresis",
                           check_number("hysteresis", self.hysteresis, (0.0, math.pi / 2),
                                        high_open=True))
        object.__setattr__(self, "heading_tolerance",
                           check_number("heading_tolerance", self.heading_tolerance,
                                        (0.0, math.pi), low_open=True))
        check_text("name", self.name)
        check_text("description", self.description, empty=True)
        object.__setattr__(self, "evidence",
                           tuple(_evidence_entry(i, e) for i, e in enumerate(self.evidence)))
        if self.robot is not None and not isinstance(self.robot, RobotRecord):
            raise ValueError(f"robot must be a RobotRecord or None, got {self.robot!r}")
        try:
            automaton = Automaton(tuple(modes), self.layout, self.schedule, self.goal_radius,
                                  self.hysteresis, velocities=tuple(
                                      (m.u1, m.u2) for m in modes.values()),
                                  sample_time=self.sample_time,
                                  heading_tolerance=self.heading_tolerance)
        except PartitionError as exc:
            raise ValueError(f"layout: {exc}") from exc
        except ValueError as exc:
            raise ValueError(f"layout: {exc}") from None
        object.__setattr__(self, "automaton", automaton)

    @property
    def mode_names(self) -> tuple[str, ...]:
        """Actuated mode names, in code order."""
        return tuple(self.modes)

    def observe(self, pose: ArrayLike, goal_xy: ArrayLike, s0: ArrayLike,
                goal_heading: ArrayLike | None = None) -> Observation:
        """Observation (s, s/s0, v, valid; the heading error) of poses; see
        :func:`hybrid.automaton.observe`.

        Parameters
        ----------
        pose : array_like, shape (..., 3)
            ``[x, y, theta]``, world frame, normalised lengths (R_min = 1), rad.
        goal_xy : array_like, shape (..., 2)
            Goal positions, world frame, normalised.
        s0 : array_like, shape (...)
            Distance to the goal when it was set, normalised.
        goal_heading : array_like, shape (...), optional
            Goal headings φ, world frame, rad (NaN: none).
        """
        return observe(pose, goal_xy, s0, goal_heading)

    @property
    def law_hash(self) -> str:
        """SHA-256 of the feedback law alone (layout, schedule, modes, goal radius, sample
        time, hysteresis): a certificate in the evidence is tied to it, so a law changed
        after certification is seen to have lost its certificate."""
        return hashlib.sha256(repr((self.layout.to_dict(), self.schedule.to_dict(),
                                    {n: m.to_dict() for n, m in self.modes.items()},
                                    self.goal_radius, self.sample_time, self.hysteresis)
                                   ).encode()).hexdigest()

    def certificate_text(self) -> str:
        """One line on the worst-case certificate in the evidence (``certify --export``)."""
        record = next((e for e in self.evidence if e.get("metric") == "certified_share"), None)
        if record is None:
            return "certificate: none (softdubins certify --export adds one)"
        c = record.get("conditions", {})
        valid = c.get("layout_hash") == self.law_hash
        return (f"certificate: {record['value']:.4f} of the starts r <= {c.get('start_radius')} "
                f"R_min reach within {c.get('horizon_s')} s under every noise bounded by "
                f"{c.get('bound')} (s0 {c.get('s0')} R_min, {record.get('note', '')})"
                + ("" if valid else "; NOT VALID: the law changed after it was certified"))

    @property
    def heading_problem(self) -> str | None:
        """Why it cannot steer to a goal heading, or None where it can: the synthesis
        layout can, with a heading tolerance no narrower than half of what one sample of
        R turns (whole samples of R would step over a narrower window)."""
        if not isinstance(self.layout, SynthesisLayout):
            return (f"layout {self.layout.name!r} steers to points, not headings: a goal "
                    f"heading needs the synthesis layout")
        step = abs(self.modes["R"].u2) * self.sample_time
        if 2.0 * self.heading_tolerance < step:
            return (f"heading_tolerance {math.degrees(self.heading_tolerance):.3g} deg is less "
                    f"than half the turn of one sample of R ({math.degrees(step):.3g} deg at "
                    f"{self.sample_time:.4g} s): whole samples of R step over the window; "
                    f"widen it to at least {math.degrees(step) / 2:.3g} deg or sample faster")
        return None

    @property
    def steers_headings(self) -> bool:
        """Whether it can steer to a goal heading (:attr:`heading_problem`)."""
        return self.heading_problem is None

    def check_goal_heading(self, heading: ArrayLike | None) -> None:
        """Refuse a goal heading (finite entries of ``heading``, rad) it cannot steer to,
        saying why (:attr:`heading_problem`)."""
        if (heading is not None and np.isfinite(np.asarray(heading, dtype=float)).any()
                and self.heading_problem is not None):
            raise ValueError(self.heading_problem)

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

    def content(self) -> dict[str, Any]:
        """Every field except the hash, as plain TOML-compatible data (``robot`` only
        when set and ``heading_tolerance`` only when not the default, so that a controller
        keeps the hash it had before these fields existed)."""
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
        if self.heading_tolerance != DEFAULT_HEADING_TOLERANCE:
            content["heading_tolerance"] = self.heading_tolerance
        return content

    def replace(self, **changes: Any) -> Controller:
        """A copy with some constructor fields changed (``layout`` may be a name)."""
        fields = {**self._fields(), **changes}
        if isinstance(fields["layout"], str):
            fields["layout"] = _named_layout(fields["layout"], fields["modes"],
                                             fields["goal_radius"])
        return Controller(**fields)


def planner_modes(modes: Mapping[str, ModeSpec]) -> ModeSet:
    """The modes S+, S- and R as the planner's :class:`~hybrid.modes.ModeSet`."""
    missing = [m for m in ("S+", "S-", "R") if m not in modes]
    if missing:
        raise ValueError(f"the synthesis layout needs the modes S+, S- and R; missing {missing}")
    return ModeSet(*(modes[m].mode for m in ("S+", "S-", "R")))


#: Every layout name a command accepts: the threshold layouts and the synthesis.
LAYOUT_NAMES: Final = (*LAYOUTS, SYNTHESIS)


def _named_layout(name: str, modes: Mapping[str, ModeSpec],
                  goal_radius: float) -> Layout | SynthesisLayout:
    """The layout called ``name``; the synthesis one for ``modes`` and ``goal_radius``."""
    if name == SYNTHESIS:
        from hybrid.synthesis_table import synthesis_layout

        return synthesis_layout(planner_modes(modes), goal_radius)
    if name not in LAYOUTS:
        raise ValueError(f"layout must be one of {list(LAYOUT_NAMES)}, got {name!r}")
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
    if layout == SYNTHESIS:
        names: tuple[str, ...] = ("S+", "S-", "R")
    else:
        names = (_named_layout(layout, {}, 0.0) if isinstance(layout, str) else layout).mode_names
    modes = {m.name: ModeSpec(m.name, m.u1, m.u2, freqs[m.name])
             for m in (PAPER_MODES.forward, PAPER_MODES.backward, PAPER_MODES.right)
             if m.name in names}
    if isinstance(layout, str):
        layout = _named_layout(layout, modes, overrides.get("goal_radius", DEFAULT_GOAL_RADIUS))
    fields: dict[str, Any] = {"modes": modes, "layout": layout, "schedule": PAPER_SCHEDULE,
                              "name": "paper" if layout.name == "paper" else f"paper-{layout.name}",
                              "description": layout.description}
    fields.update(overrides)
    return Controller(**fields)
