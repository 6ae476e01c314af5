"""Argument and file-field checks shared by every layer, record files, small JSON helpers.

Each check returns the value converted to a plain Python type, or raises
:class:`ValueError` naming the argument (or file field) and the value, so that bad
input never surfaces as a traceback from deep inside NumPy.  NaN and infinity are
bad input everywhere.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "check_choice",
    "check_int",
    "check_number",
    "check_table",
    "check_text",
    "check_vector",
    "content_hash",
    "file_hash",
    "none_if_nan",
    "read_record",
    "verify_hash",
    "write_record",
]


def check_number(name: str, value: Any, limits: tuple[float, float] | None = None, *,
                 low_open: bool = False) -> float:
    """A finite real number (not a bool), optionally within ``limits``.

    Parameters
    ----------
    name : str
        Argument or field name for the error message.
    value : Any
        The value to check.
    limits : tuple of float, optional
        ``(low, high)``, inclusive.
    low_open : bool, optional
        Exclude the lower limit itself.
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"{name} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if limits is not None:
        lo, hi = limits
        if number < lo or number > hi or (low_open and number <= lo):
            raise ValueError(f"{name} must be in {'(' if low_open else '['}{lo:g}, {hi:g}], "
                             f"got {value!r}")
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
