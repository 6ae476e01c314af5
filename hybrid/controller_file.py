"""The controller file: a :class:`hybrid.controller.Controller` as TOML, read and validated.

File format (schema version 1)::

    schema_version = 1
    name = "paper"
    description = "..."
    sample_time = 0.0666666        # s
    goal_radius = 0.25             # R_min units
    rmin_mm = 30.0                 # mm, converts normalised lengths at the bench
    hysteresis = 0.0               # rad
    heading_tolerance = 0.0873     # rad, optional (default 5°): pose goals only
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
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Final

from hybrid.checks import (
    check_list,
    check_number,
    check_table,
    load_record,
    record_from_dict,
    write_record,
)
from hybrid.controller import (
    DEFAULT_HEADING_TOLERANCE,
    SCHEMA_VERSION,
    Controller,
    ModeSpec,
    RobotRecord,
)
from hybrid.guards import Layout, layout_from_dict
from hybrid.schedules import schedule_from_dict
from hybrid.synthesis import KIND as SYNTHESIS
from hybrid.synthesis import SynthesisLayout, synthesis_from_dict

__all__ = ["controller_from_dict", "load_controller", "save_controller"]

_TOP_FIELDS: Final = ("schema_version", "name", "description", "sample_time", "goal_radius",
                      "rmin_mm", "hysteresis", "heading_tolerance", "modes", "schedule",
                      "layout", "robot", "evidence", "content_hash")
_MODE_FIELDS: Final = ("u1", "u2", "frequency_hz")
_ROBOT_FIELDS: Final = ("content_hash", "name")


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
    return load_record(path, controller_from_dict)


def controller_from_dict(data: Mapping[str, Any], *, verify_hash: bool = True) -> Controller:
    """Build a controller from file data, validating every field (see :func:`load_controller`)."""
    for key in data:
        if key not in _TOP_FIELDS:
            raise ValueError(f"{key} is not a known field of a controller file")
    check_table("", data, required=("schema_version", "modes", "schedule", "layout",
                                    "sample_time", "goal_radius", "rmin_mm", "content_hash"))
    return record_from_dict(data, SCHEMA_VERSION, lambda: Controller(
        modes=_modes_from_dict(data["modes"]),
        layout=_layout(data),
        schedule=schedule_from_dict(check_table("schedule", data["schedule"])),
        goal_radius=data["goal_radius"],
        sample_time=data["sample_time"],
        rmin_mm=data["rmin_mm"],
        hysteresis=data.get("hysteresis", 0.0),
        heading_tolerance=data.get("heading_tolerance", DEFAULT_HEADING_TOLERANCE),
        name=data.get("name", "controller"),
        description=data.get("description", ""),
        evidence=tuple(check_list("evidence", data.get("evidence", []))),
        robot=(RobotRecord(**check_table("robot", data["robot"], _ROBOT_FIELDS, _ROBOT_FIELDS))
               if "robot" in data else None),
    ), verify_hash)


def _layout(data: Mapping[str, Any]) -> Layout | SynthesisLayout:
    """A threshold layout, or the synthesis (``kind = "synthesis"``, its table for the
    file's goal radius)."""
    layout = check_table("layout", data["layout"])
    if layout.get("kind") == SYNTHESIS:
        return synthesis_from_dict(layout, check_number("goal_radius", data["goal_radius"]))
    return layout_from_dict(layout)


def _modes_from_dict(data: Any) -> dict[str, ModeSpec]:
    table = check_table("modes", data)
    if not table:
        raise ValueError("modes must not be empty")
    modes = {}
    for name, spec in table.items():
        spec = check_table(f"modes.{name}", spec, _MODE_FIELDS, _MODE_FIELDS)
        modes[name] = ModeSpec(name, spec["u1"], spec["u2"], spec["frequency_hz"])
    return modes
