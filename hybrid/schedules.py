"""Threshold schedules v_t(s/s0): the paper's eq. (19) and the families tuned against it.

A schedule maps the normalised remaining distance ``r = s / s0`` (r ≥ 0; r > 1
when noise has pushed the robot beyond its start distance) to the threshold
v_t(r) in radians that the guard layouts of :mod:`hybrid.guards` compare the
deviation angle with.  :class:`PowerSchedule` is the knee-and-power family of
eq. (19) (:data:`PAPER_SCHEDULE` with its defaults), :class:`KnotSchedule` a
piecewise-linear one; both satisfy the :class:`Schedule` protocol and round-trip
through ``to_dict`` / :func:`schedule_from_dict`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Final, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.geometry import check_finite

__all__ = [
    "PAPER_EXPONENT",
    "PAPER_SCHEDULE",
    "KnotSchedule",
    "PowerSchedule",
    "Schedule",
    "schedule_from_dict",
]

#: Exponent n of eq. (19): 0.2·(1 - 0.9)^n = 0.1, i.e. n = ln 2 / ln 10.
PAPER_EXPONENT: Final = math.log(2.0) / math.log(10.0)


class Schedule(Protocol):
    """A threshold schedule v_t(r): radians as a function of r = s/s0 ≥ 0."""

    @property
    def kind(self) -> str: ...

    def __call__(self, s_ratio: ArrayLike) -> NDArray[np.float64]: ...

    def to_dict(self) -> dict[str, Any]: ...

    def breakpoints(self) -> tuple[float, ...]: ...

    def __hash__(self) -> int: ...


def _ratio(s_ratio: ArrayLike) -> NDArray[np.float64]:
    r = np.asarray(s_ratio, dtype=float)
    return np.where(r < 0.0, 0.0, r)


@dataclass(frozen=True)
class PowerSchedule:
    """Knee-and-power threshold family; eq. (19) with the default parameters.

    ``v_t(r) = far`` for r > knee (including r > 1, where noise has pushed the robot
    beyond its start distance), and ``v_t(r) = near · (1 - r)^exponent`` for
    0 ≤ r ≤ knee.  The paper's values are far = 0.1, near = 0.2, knee = 0.9 and
    exponent = ln 2 / ln 10, which makes the curve continuous at the knee.

    Parameters
    ----------
    far : float
        Threshold far from the goal (r > knee), rad, in [0, π/2).
    near : float
        Threshold at the goal (r = 0), rad, in [0, π/2).
    knee : float
        Switch point in r, in (0, 1).
    exponent : float
        Power n ≥ 0 of the near branch.
    """

    far: float = 0.1
    near: float = 0.2
    knee: float = 0.9
    exponent: float = PAPER_EXPONENT
    kind: str = field(default="power", init=False)

    def __post_init__(self) -> None:
        for name in ("far", "near", "knee", "exponent"):
            object.__setattr__(self, name, float(check_finite(name, getattr(self, name))))
        for name in ("far", "near"):
            if not 0.0 <= getattr(self, name) < math.pi / 2:
                raise ValueError(f"{name} must be in [0, pi/2) rad, got {getattr(self, name)!r}")
        if not 0.0 < self.knee < 1.0:
            raise ValueError(f"knee must be in (0, 1), got {self.knee!r}")
        if not 0.0 <= self.exponent <= 100.0:
            raise ValueError(f"exponent must be in [0, 100], got {self.exponent!r}")

    @classmethod
    def continuous(cls, far: float, near: float, knee: float) -> PowerSchedule:
        """The member of the family that is continuous at the knee (needs 0 < far ≤ near)."""
        if not 0.0 < far <= near:
            raise ValueError(f"continuity needs 0 < far <= near, got far={far!r}, near={near!r}")
        return cls(far, near, knee, math.log(far / near) / math.log(1.0 - knee))

    def __call__(self, s_ratio: ArrayLike) -> NDArray[np.float64]:
        """Threshold v_t in rad at the normalised distances ``s_ratio`` (negatives read as 0)."""
        r = _ratio(s_ratio)
        base = np.clip(1.0 - r, 0.0, 1.0)
        return np.where(r > self.knee, self.far, self.near * base**self.exponent)

    def breakpoints(self) -> tuple[float, ...]:
        """The r values where the schedule's formula changes."""
        return (0.0, self.knee, 1.0)

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"kind", "far", "near", "knee", "exponent"}``."""
        return {"kind": self.kind, "far": self.far, "near": self.near, "knee": self.knee,
                "exponent": self.exponent}


@dataclass(frozen=True)
class KnotSchedule:
    """Piecewise-linear threshold through knots; constant beyond the last knot.

    Parameters
    ----------
    ratios : sequence of float
        Strictly increasing knot positions in r = s/s0, the first equal to 0.
    values : sequence of float
        v_t at each knot, rad, in [0, π/2).
    """

    ratios: tuple[float, ...]
    values: tuple[float, ...]
    kind: str = field(default="knots", init=False)

    def __post_init__(self) -> None:
        ratios = tuple(float(x) for x in check_finite("ratios", self.ratios).ravel())
        values = tuple(float(x) for x in check_finite("values", self.values).ravel())
        if len(ratios) < 1 or len(ratios) != len(values):
            raise ValueError(f"ratios and values must be non-empty and of equal length, got "
                             f"{len(ratios)} and {len(values)}")
        if ratios[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(ratios)):
            raise ValueError(f"ratios must start at 0 and increase strictly, got {ratios!r}")
        if any(not 0.0 <= x < math.pi / 2 for x in values):
            raise ValueError(f"values must be in [0, pi/2) rad, got {values!r}")
        object.__setattr__(self, "ratios", ratios)
        object.__setattr__(self, "values", values)

    def __call__(self, s_ratio: ArrayLike) -> NDArray[np.float64]:
        """Threshold v_t in rad at the normalised distances ``s_ratio``."""
        return np.asarray(np.interp(_ratio(s_ratio), self.ratios, self.values))

    def breakpoints(self) -> tuple[float, ...]:
        """The knot positions."""
        return self.ratios

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"kind", "ratios", "values"}``."""
        return {"kind": self.kind, "ratios": list(self.ratios), "values": list(self.values)}


#: The paper's schedule, eq. (19).
PAPER_SCHEDULE: Final = PowerSchedule()


def schedule_from_dict(data: Mapping[str, Any]) -> Schedule:
    """Build a schedule from :meth:`to_dict` output; raises naming the bad field."""
    kind = data.get("kind")
    fields = {"power": ("far", "near", "knee", "exponent"), "knots": ("ratios", "values")}
    if not isinstance(kind, str) or kind not in fields:
        raise ValueError(f"schedule.kind must be one of {sorted(fields)}, got {kind!r}")
    extra = set(data) - set(fields[kind]) - {"kind"}
    if extra:
        raise ValueError(f"schedule.{sorted(extra)[0]} is not a field of a {kind} schedule")
    missing = [k for k in fields[kind] if k not in data]
    if missing:
        raise ValueError(f"schedule.{missing[0]} is missing")
    for name in fields[kind]:
        _check_numbers(f"schedule.{name}", data[name], sequence=kind == "knots")
    try:
        if kind == "power":
            return PowerSchedule(**{k: data[k] for k in fields[kind]})
        return KnotSchedule(tuple(data["ratios"]), tuple(data["values"]))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"schedule: {exc}") from None


def _check_numbers(name: str, value: Any, *, sequence: bool) -> None:
    items = value if sequence and isinstance(value, list | tuple) else [value]
    if sequence and not isinstance(value, list | tuple):
        raise ValueError(f"{name} must be a list of numbers, got {value!r}")
    for item in items:
        if isinstance(item, bool) or not isinstance(item, int | float) or not math.isfinite(item):
            raise ValueError(f"{name} must hold finite numbers, got {value!r}")
