"""Argument and file-field checks shared by every layer, record files, small JSON helpers.

Each check returns the value converted to a plain Python type, or raises
:class:`ValueError` naming the argument (or file field) and the value, so that bad
input never surfaces as a traceback from deep inside NumPy.  NaN and infinity are
bad input everywhere.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "HashedRecord",
    "check_choice",
    "check_distinct_hz",
    "check_int",
    "check_list",
    "check_number",
    "check_table",
    "check_text",
    "check_vector",
    "content_hash",
    "file_hash",
    "load_record",
    "none_if_nan",
    "read_record",
    "record_from_dict",
    "verify_hash",
    "write_record",
]


def check_number(name: str, value: Any, limits: tuple[float, float] | None = None, *,
                 low_open: bool = False, high_open: bool = False) -> float:
    """A finite real number (not a bool), optionally within ``limits``.

    Parameters
    ----------
    name : str
        Argument or field name for the error message.
    value : Any
        The value to check.
    limits : tuple of float, optional
        ``(low, high)``, inclusive.
    low_open, high_open : bool, optional
        Exclude the lower (upper) limit itself.
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"{name} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if limits is not None:
        lo, hi = limits
        if number < lo or number > hi or (low_open and number <= lo) or (
                high_open and number >= hi):
            raise ValueError(f"{name} must be in {'(' if low_open else '['}{lo:g}, {hi:g}"
                             f"{')' if high_open else ']'}, got {value!r}")
    return number


def check_int(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """An integer (not a bool, not a float), optionally within ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = (f">= {low}" if high is None else f"<= {high}" if low is None
                  else f"in [{low}, {high}]")
        raise ValueError(f"{name} must be an integer {bounds}, got {value!r}")
    return int(value)


def check_text(name: str, value: Any, *, empty: bool = False) -> str:
    """A string (non-empty unless ``empty``)."""
    if not isinstance(value, str) or (not empty and not value):
        raise ValueError(f"{name} must be a {'' if empty else 'non-empty '}string, got {value!r}")
    return value


def check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """One of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value


def check_list(name: str, value: Any, what: str = "an array of tables") -> list[Any]:
    """A TOML array (``what`` says what it must be, for the error)."""
    if not isinstance(value, list):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return value


def check_table(name: str, value: Any, fields: Sequence[str] | None = None,
                required: Sequence[str] = ()) -> Mapping[str, Any]:
    """A mapping (a TOML table) whose keys are among ``fields`` and hold ``required``."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a table, got {value!r}")
    if fields is not None:
        for key in value:
            if key not in fields:
                raise ValueError(f"{name}.{key} is not a known field" if name else
                                 f"{key} is not a known field")
    for key in required:
        if key not in value:
            raise ValueError(f"{name}.{key} is missing" if name else f"{key} is missing")
    return value


def check_distinct_hz(table: str, hz: Mapping[str, float], rel_tol: float = 1e-6) -> None:
    """Refuse two entries of ``table`` (name → drive frequency, Hz) at the same frequency."""
    names = list(hz)
    for i, a in enumerate(names):
        for b in names[:i]:
            if math.isclose(hz[a], hz[b], rel_tol=rel_tol):
                raise ValueError(f"{table}.{a}.frequency_hz equals that of {b} ({hz[a]!r} Hz): "
                                 "frequencies must be distinct")


def content_hash(content: Mapping[str, Any]) -> str:
    """``"sha256:<hex>"`` of the canonical JSON of ``content`` (sorted keys, no NaN)."""
    text = json.dumps(content, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def file_hash(path: str | Path) -> str:
    """``"sha256:<hex>"`` of a file's bytes (a log, an image: what a record rests on)."""
    return "sha256:" + hashlib.sha256(Path(path).read_bytes()).hexdigest()


def none_if_nan(x: float) -> float | None:
    """``x``, or None where it is NaN or infinite (JSON has no NaN)."""
    return x if math.isfinite(x) else None


def check_vector(name: str, value: ArrayLike, size: int, what: str) -> NDArray[np.float64]:
    """A finite float vector of ``size`` entries (``what`` names them, e.g. "(x, y)")."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what}, got {value!r}") from None
    if arr.shape != (size,):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def write_record(data: Mapping[str, Any], path: str | Path) -> Path:
    """Write a record (a controller or robot file's data) as TOML; returns the path."""
    import tomli_w

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("wb") as fh:
        tomli_w.dump(data, fh)
    return out


def read_record(path: str | Path) -> dict[str, Any]:
    """Read a TOML record; ValueError naming the file if it is not valid (UTF-8) TOML."""
    with Path(path).open("rb") as fh:
        try:
            return tomllib.load(fh)
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: not valid TOML: {exc}") from None


def verify_hash(stored: Any, actual: str) -> None:
    """Refuse a record whose stored content hash is not that of its contents."""
    if stored != actual:
        raise ValueError(f"content_hash {stored!r} does not match the file's contents "
                         f"({actual}): the file was edited or damaged")


class HashedRecord:
    """A frozen dataclass record (a controller, robot or bench file): its file data is
    :meth:`content` plus its hash, and it pickles as its constructor fields."""

    def content(self) -> dict[str, Any]:
        """Every field except the hash, as plain TOML-compatible data."""
        raise NotImplementedError

    @property
    def content_hash(self) -> str:
        """``"sha256:<hex>"`` of the canonical JSON of :meth:`content`."""
        return content_hash(self.content())

    def to_dict(self) -> dict[str, Any]:
        """:meth:`content` plus ``content_hash``."""
        return {**self.content(), "content_hash": self.content_hash}

    def _fields(self) -> dict[str, Any]:
        """The constructor fields (read-only mappings as plain dicts)."""
        return {f.name: dict(v) if isinstance(v := getattr(self, f.name), MappingProxyType)
                else v for f in dataclasses.fields(self) if f.init}  # type: ignore[arg-type]

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the constructor fields (a read-only mapping does not pickle); the copy
        is rebuilt by the constructor: validated, with the same content hash."""
        return _rebuilt, (type(self), self._fields())


_R = TypeVar("_R", bound=HashedRecord)


def _rebuilt(cls: Callable[..., _R], fields: dict[str, Any]) -> _R:
    return cls(**fields)


def record_from_dict(data: Mapping[str, Any], version: int, build: Callable[[], _R],
                     verify: bool = True) -> _R:
    """``build()``, once ``data["schema_version"]`` is ``version`` (checked first) and, if
    ``verify``, the built record's content hash is the one ``data`` stores."""
    found = data["schema_version"]
    if isinstance(found, bool) or found != version:
        raise ValueError(f"schema_version must be {version}, got {found!r}")
    record = build()
    if verify:
        verify_hash(data["content_hash"], record.content_hash)
    return record


def load_record(path: str | Path, from_dict: Callable[[dict[str, Any]], _R],
                kind: str | None = None) -> _R:
    """Read the TOML record at ``path`` and build it with ``from_dict``; ``kind`` (e.g.
    ``"robot"``) names the file in every ValueError (``robot file 'PATH': ...``)."""
    try:
        return from_dict(read_record(path))
    except ValueError as exc:
        if kind is None:
            raise
        raise ValueError(f"{kind} file {str(path)!r}: {exc}") from None
