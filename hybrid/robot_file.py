"""The robot file: a :class:`hybrid.robot.Robot` as TOML, read and validated.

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

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Final

from hybrid.checks import check_list, check_table, load_record, record_from_dict, write_record
from hybrid.robot import (
    ROBOT_SCHEMA_VERSION,
    Disturbance,
    Kick,
    Motion,
    ResponseRow,
    Robot,
    check_response,
)

__all__ = ["load_robot", "robot_from_dict", "save_robot"]

_TOP_FIELDS: Final = ("schema_version", "name", "description", "rmin_mm", "integrator",
                      "latency_frames", "motions", "response", "noise", "disturbance",
                      "evidence", "content_hash")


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
    return load_record(path, lambda data: robot_from_dict(data, source=str(path)), "robot")


def robot_from_dict(data: Mapping[str, Any], *, verify_hash: bool = True,
                    source: str | None = None) -> Robot:
    """Build a robot from file data, validating every field by name."""
    check_table("", data, _TOP_FIELDS, ("schema_version", "rmin_mm", "content_hash"))
    return record_from_dict(data, ROBOT_SCHEMA_VERSION, lambda: _robot(data, source),
                            verify_hash)


def _robot(data: Mapping[str, Any], source: str | None) -> Robot:
    noise = check_table("noise", data.get("noise", {}), ("kind", "amplitude"))
    return Robot(
        motions=_motions_from_dict(data.get("motions", {})), rmin_mm=data["rmin_mm"],
        integrator=data.get("integrator", "euler"), noise=noise.get("kind", "none"),
        amplitude=noise.get("amplitude", 0.0),
        disturbance=_disturbance_from_dict(data.get("disturbance", {})),
        latency_frames=data.get("latency_frames", 0),
        response=_response_from_list(data.get("response", [])),
        evidence=check_table("evidence", data.get("evidence", {})),
        name=data.get("name", "robot"),
        description=data.get("description", ""), source=source)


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
    rows = []
    for i, spec in enumerate(check_list("response", data, "an array of tables ([[response]])")):
        where = f"response[{i}]"
        spec = check_table(where, spec, ("frequency_hz", "speed_mm_s", "yaw_rate_rad_s", "class"),
                           ("frequency_hz", "speed_mm_s", "yaw_rate_rad_s"))
        try:
            rows.append(ResponseRow(spec["frequency_hz"], spec["speed_mm_s"],
                                    spec["yaw_rate_rad_s"], spec.get("class")))
        except ValueError as exc:
            raise ValueError(f"{where}.{exc}") from None
    return check_response(rows)


def _disturbance_from_dict(data: Any) -> Disturbance:
    table = check_table("disturbance", data, ("drift", "kicks"))
    drift = table.get("drift", [0.0, 0.0])
    if not isinstance(drift, list) or len(drift) != 2:
        raise ValueError(f"disturbance.drift must be [vx, vy], got {drift!r}")
    out = []
    for i, k in enumerate(check_list("disturbance.kicks", table.get("kicks", []))):
        k = check_table(f"disturbance.kicks[{i}]", k, ("time", "dx", "dy", "dtheta"), ("time",))
        out.append(Kick(**k))
    return Disturbance(kicks=tuple(out), drift=(drift[0], drift[1]))

