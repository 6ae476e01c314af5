"""The bench file: everything about one bench that is neither the controller, the robot
nor the camera calibration.

A :class:`Bench` holds the function generator's connection and drive signal, the
tracker's marker colours and plausibility limits, and the executor's run settings
(timeouts, pose filter, log ``fsync``).  ``softdubins deploy --bench FILE`` reads it;
``softdubins bench --out FILE`` writes a default one.  Like the controller and robot
files it is TOML with a schema version (1), validated field by field, and carries a
content hash: a file edited by hand without re-hashing is refused.  Its sections are
``[generator]`` (``resource``, ``backend``, ``amplitude_vpp``, ``offset_v``, ``limit_v``,
``timeout_s``), ``[tracker]`` with the HSV windows ``[tracker.front]`` and
``[tracker.back]`` (``h_lo`` ... ``v_hi``, OpenCV HSV, inclusive; ``h_lo > h_hi`` wraps the
hue through 0), and ``[executor]``; the README shows a complete file.

Every ``[generator]`` key is required (the drive signal of a kilovolt amplifier is
never left to a default), and so are ``front``, ``back`` and ``foot_distance_mm`` of
``[tracker]``.  The other ``[tracker]`` and ``[executor]`` keys are the fields of
:class:`~hardware.tracker.TrackerConfig` and :class:`~hardware.executor_config.ExecutorConfig`
(derived from the dataclasses, so a setting added to them becomes a bench setting
without a change here); one left out takes the config's default.  ``softdubins bench``
writes them all.

Loading validates every key with the checks of
:class:`~hardware.generator.GeneratorConfig`, :class:`~hardware.tracker.TrackerConfig`,
:class:`~hardware.tracker.HSVRange` and :class:`~hardware.executor_config.ExecutorConfig`
(they are built at load time) and raises :class:`ValueError` naming the file, the
TOML key and the value.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final, TypeVar

from hardware.executor_config import ExecutorConfig
from hardware.generator import GeneratorConfig
from hardware.tracker import HSVRange, TrackerConfig
from hybrid.checks import (
    HashedRecord,
    check_int,
    check_number,
    check_table,
    check_text,
    load_record,
    record_from_dict,
    write_record,
)

__all__ = [
    "BENCH_SCHEMA_VERSION",
    "EXECUTOR_PER_RUN",
    "SIM",
    "Bench",
    "bench_from_dict",
    "executor_keys",
    "load_bench",
    "save_bench",
    "tracker_keys",
]

BENCH_SCHEMA_VERSION: Final = 1
#: The ``resource`` of the simulated DG822 (:func:`hardware.generator.sim_backend`).
SIM: Final = "sim"
#: ExecutorConfig fields that belong to one run, not to the bench.
EXECUTOR_PER_RUN: Final = ("goals_mm", "goal_headings", "arm", "expected_hash")
#: TrackerConfig fields held as ``[tracker.front]`` / ``[tracker.back]`` HSV tables.
_MARKERS: Final = ("front", "back")

_TOP_FIELDS: Final = ("schema_version", "name", "description", "generator", "tracker",
                      "executor", "content_hash")
_GENERATOR_FIELDS: Final = ("resource", "backend", "amplitude_vpp", "offset_v", "limit_v",
                            "timeout_s")
_TRACKER_REQUIRED: Final = ("front", "back", "foot_distance_mm")
_HSV_FIELDS: Final = ("h_lo", "h_hi", "s_lo", "s_hi", "v_lo", "v_hi")
#: Bounds of the bench's own, on top of the configs' checks (inclusive; a key not listed
#: has only its config's).  For a pair, the bounds of each value.
_LIMITS: Final[Mapping[str, tuple[float, float]]] = MappingProxyType({
    "timeout_s": (1e-3, 600.0),          # s
    "foot_distance_mm": (0.0, 1e4),      # mm
    "roi_margin_mm": (-1e4, 1e4),        # mm
})
_INT_LIMITS: Final[Mapping[str, tuple[int, int]]] = MappingProxyType({
    "min_area_px": (1, 10**8), "kernel_px": (1, 255), "coarse_factor": (1, 64),
    "h": (0, 179), "s": (0, 255), "v": (0, 255),
})
#: A frequency standing in for the controller's at load time (the electrical checks of
#: GeneratorConfig do not depend on it), Hz.
_PLACEHOLDER_HZ: Final = 1.0


def _config_keys(cls: type, exclude: Sequence[str]) -> dict[str, Any]:
    """Init fields of the dataclass ``cls`` but ``exclude``, with their defaults
    (``dataclasses.MISSING`` for none), in field order."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init or f.name in exclude:
            continue
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
        else:
            out[f.name] = dataclasses.MISSING
    return out


def executor_keys() -> dict[str, Any]:
    """The ``[executor]`` keys and their defaults (``dataclasses.MISSING`` for none):
    every init field of :class:`~hardware.executor_config.ExecutorConfig` except
    :data:`EXECUTOR_PER_RUN`, in field order."""
    return _config_keys(ExecutorConfig, EXECUTOR_PER_RUN)


def tracker_keys() -> dict[str, Any]:
    """The ``[tracker]`` keys and their defaults: every init field of
    :class:`~hardware.tracker.TrackerConfig`, ``front`` and ``back`` (HSVRange) included."""
    return _config_keys(TrackerConfig, ())


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # an annotation that does not resolve: fall back to the defaults
        return {}


def _hint(cls: type, name: str, default: Any) -> Any:
    hint = _hints(cls).get(name)
    if hint is None and default is not dataclasses.MISSING and default is not None:
        hint = type(default)
    return hint


def _setting(where: str, hint: Any, value: Any) -> Any:
    """``value`` checked against the annotation ``hint`` (TOML arrays become tuples).

    Annotations this does not know are passed through to the config's own checks.
    """
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where} must be true or false, got {value!r}")
        return value
    if hint is int:
        return check_int(where, value)
    if hint is float:
        return check_number(where, value)
    if hint is str:
        return check_text(where, value, empty=True)
    if origin in (typing.Union, types.UnionType):
        others = [a for a in args if a is not type(None)]
        if len(others) == 1:
            return _setting(where, others[0], value)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ValueError(f"{where} must be an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_setting(f"{where}[{i}]", args[0], v) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ValueError(f"{where} must be an array of {len(args)} values, got {value!r}")
        return tuple(_setting(f"{where}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value,
                                                                                   strict=True)))
    return tuple(value) if isinstance(value, list) else value  # (TOML has no tuples)


def _bounded(where: str, key: str, value: Any) -> Any:
    """``value`` within the bench's own bounds of ``key`` (if it has any)."""
    if key in _INT_LIMITS:
        check_int(where, value, *_INT_LIMITS[key])
    elif key in _LIMITS:
        for v in value if isinstance(value, tuple) else (value,):
            check_number(where, v, _LIMITS[key])
    return value


def _settings(section: str, cls: type, keys: Mapping[str, Any], data: Mapping[str, Any]
              ) -> dict[str, Any]:
    """The ``keys`` of ``data`` (a checked table) checked against ``cls``'s annotations and
    the bench's bounds, in field order; a key without a default must be given."""
    out: dict[str, Any] = {}
    for key, default in keys.items():
        if key in data:
            value = _setting(f"{section}.{key}", _hint(cls, key, default), data[key])
            out[key] = _bounded(f"{section}.{key}", key, value)
        elif default is dataclasses.MISSING:
            raise ValueError(f"{section}.{key} is missing")
    return out


def _plain(value: Any) -> Any:
    """TOML/JSON-ready data: tuples become lists, HSV windows tables."""
    if isinstance(value, HSVRange):
        (h_lo, s_lo, v_lo), (h_hi, s_hi, v_hi) = value.lower, value.upper
        return {"h_lo": h_lo, "h_hi": h_hi, "s_lo": s_lo, "s_hi": s_hi, "v_lo": v_lo,
                "v_hi": v_hi}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _defaults(keys: Mapping[str, Any]) -> dict[str, Any]:
    """The defaults a file can hold (not None, not missing, JSON-finite)."""
    return {k: v for k, v in keys.items() if v is not dataclasses.MISSING and v is not None
            and not (isinstance(v, float) and not math.isfinite(v))}


@dataclass(frozen=True)
class Bench(HashedRecord):
    """One bench: generator connection and drive signal, tracker, executor settings.

    Parameters
    ----------
    resource : str
        VISA resource of the DG822, or ``"sim"`` for the simulated instrument.
    backend : str
        pyvisa backend (``""``: the system VISA; ignored for ``"sim"``).
    amplitude_vpp : float
        Sine amplitude at the generator output (high-Z load), V peak-to-peak.
    offset_v : float
        DC offset, V.
    limit_v : float
        Generator voltage limit, V (at most 10 V).
    timeout_s : float
        Instrument I/O timeout, s.
    tracker : TrackerConfig or mapping of str to Any
        Marker colours and limits of the foot tracker: a TrackerConfig (every field
        kept), or TrackerConfig keyword arguments (see :func:`tracker_keys`; ``front``,
        ``back`` and ``foot_distance_mm`` required, the others default).
    executor : mapping of str to Any
        ExecutorConfig keyword arguments (see :func:`executor_keys`); the settings not
        given take ExecutorConfig's defaults.
    name, description : str
        Identification.
    """

    resource: str = SIM
    backend: str = ""
    amplitude_vpp: float = 2.0
    offset_v: float = 0.0
    limit_v: float = 5.0
    timeout_s: float = 2.0
    tracker: Mapping[str, Any] = field(default_factory=lambda: _defaults(tracker_keys()))
    executor: Mapping[str, Any] = field(default_factory=lambda: _defaults(executor_keys()))
    name: str = "bench"
    description: str = ""

    def __post_init__(self) -> None:
        check_text("name", self.name)
        check_text("description", self.description, empty=True)
        check_text("generator.resource", self.resource)
        check_text("generator.backend", self.backend, empty=True)
        for key in ("amplitude_vpp", "offset_v", "limit_v", "timeout_s"):
            object.__setattr__(self, key, check_number(f"generator.{key}", getattr(self, key),
                                                       _LIMITS.get(key)))
        self.generator_config((_PLACEHOLDER_HZ,))  # GeneratorConfig's electrical checks
        tracker = self.tracker
        if isinstance(tracker, TrackerConfig):
            tracker = {k: getattr(tracker, k) for k in tracker_keys()}
        if not isinstance(tracker, Mapping):
            raise ValueError(f"tracker must be a TrackerConfig or a table, got {tracker!r}")
        settings = _tracker_from_dict({k: _plain(v) for k, v in tracker.items()})
        object.__setattr__(self, "tracker", MappingProxyType(settings))
        object.__setattr__(self, "executor", MappingProxyType(_executor(self.executor)))

    def __hash__(self) -> int:
        return hash(self.content_hash)

    def generator_config(self, frequencies_hz: Sequence[float]) -> GeneratorConfig:
        """The generator settings for a controller's mode frequencies.

        Parameters
        ----------
        frequencies_hz : sequence of float
            The controller's mode frequencies, Hz (the only ones the DG822 may be set to).

        Raises
        ------
        ValueError
            Naming the ``[generator]`` key, if the settings are refused.
        """
        return _built("generator", GeneratorConfig, tuple(frequencies_hz),
                      amplitude_vpp=self.amplitude_vpp, offset_v=self.offset_v,
                      limit_v=self.limit_v, timeout_s=self.timeout_s)

    def tracker_config(self) -> TrackerConfig:
        """The tracker settings (marker colours, foot distance, search windows)."""
        return TrackerConfig(**self.tracker)

    def executor_settings(self) -> dict[str, Any]:
        """ExecutorConfig keyword arguments (all but ``goals_mm``, ``arm``,
        ``expected_hash``); the settings the bench does not give take their defaults."""
        return dict(self.executor)

    @property
    def simulated(self) -> bool:
        """Whether the generator is the simulated DG822."""
        return self.resource == SIM

    def replace(self, **changes: Any) -> Bench:
        """A validated copy with some fields changed; ``tracker`` and ``executor`` may
        hold only the settings to change (merged over this bench's)."""
        for key in ("tracker", "executor"):
            if isinstance(changes.get(key), Mapping):
                changes[key] = {**getattr(self, key), **changes[key]}
        return dataclasses.replace(self, **changes)

    def content(self) -> dict[str, Any]:
        """Every field except the hash, as plain TOML-compatible data."""
        return {
            "schema_version": BENCH_SCHEMA_VERSION, "name": self.name,
            "description": self.description,
            "generator": {k: getattr(self, k) for k in _GENERATOR_FIELDS},
            "tracker": {k: _plain(v) for k, v in self.tracker.items()},
            "executor": {k: _plain(v) for k, v in self.executor.items()},
        }


def _executor(data: Any) -> dict[str, Any]:
    """Checked executor settings, in ExecutorConfig's field order; an ExecutorConfig is
    built from them so that its own checks apply."""
    keys = executor_keys()
    out = _settings("executor", ExecutorConfig, keys, _table("executor", data, keys))
    _built("executor", ExecutorConfig, goals_mm=((0.0, 0.0),), **out)
    return out


def _tracker_from_dict(data: Any) -> dict[str, Any]:
    """Checked tracker settings (``front``, ``back`` as HSVRange), in TrackerConfig's field
    order; a TrackerConfig is built from them so that its own checks apply."""
    keys = tracker_keys()
    table = _table("tracker", data, keys, _TRACKER_REQUIRED)
    settings = _settings("tracker", TrackerConfig,
                         {k: v for k, v in keys.items() if k not in _MARKERS}, table)
    out: dict[str, Any] = {k: _hsv_from_dict(f"tracker.{k}", table[k]) for k in _MARKERS}
    out.update(settings)
    out = {k: out[k] for k in keys if k in out}
    _built("tracker", TrackerConfig, **out)
    return out


def _hsv_from_dict(where: str, data: Any) -> HSVRange:
    table = _table(where, data, _HSV_FIELDS, _HSV_FIELDS)
    v = {k: check_int(f"{where}.{k}", table[k], *_INT_LIMITS[k[0]]) for k in _HSV_FIELDS}
    for c in "sv":  # the hue alone may wrap
        if v[f"{c}_lo"] > v[f"{c}_hi"]:
            raise ValueError(f"{where}.{c}_lo must be <= {c}_hi, got {v[f'{c}_lo']} > "
                             f"{v[f'{c}_hi']}")
    return _built(where, HSVRange, (v["h_lo"], v["s_lo"], v["v_lo"]),
                  (v["h_hi"], v["s_hi"], v["v_hi"]))


_T = TypeVar("_T")


def _built(where: str, make: Callable[..., _T], *args: Any, **kwargs: Any) -> _T:
    """``make(*args, **kwargs)``; a config's refusal is a ValueError naming ``where``."""
    try:
        return make(*args, **kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def _table(name: str, value: Any, fields: Sequence[str] | Mapping[str, Any],
           required: Sequence[str] = ()) -> Mapping[str, Any]:
    """A TOML table with keys among ``fields`` (listed in the error) holding ``required``."""
    allowed = list(fields)
    try:
        return check_table(name, value, allowed, required)
    except ValueError as exc:
        if "is not a known field" in str(exc):
            raise ValueError(f"{exc} (allowed: {', '.join(allowed)})") from None
        raise


def save_bench(bench: Bench, path: str | Path) -> Path:
    """Write ``bench`` as TOML (with its content hash); returns the path."""
    return write_record(bench.to_dict(), path)


def load_bench(path: str | Path) -> Bench:
    """Read and validate a bench file.

    Raises
    ------
    ValueError
        Naming the file and the TOML key, for a malformed, out-of-range, incomplete
        or tampered (content hash mismatch) file.
    OSError
        If the file cannot be read.
    """
    return load_record(path, bench_from_dict, "bench")


def bench_from_dict(data: Mapping[str, Any], *, verify_hash: bool = True) -> Bench:
    """Build a bench from file data, validating every key (see :func:`load_bench`)."""
    _table("", data, _TOP_FIELDS, ("schema_version", "generator", "tracker", "content_hash"))
    return record_from_dict(data, BENCH_SCHEMA_VERSION, lambda: _bench(data), verify_hash)


def _bench(data: Mapping[str, Any]) -> Bench:
    gen = _table("generator", data["generator"], _GENERATOR_FIELDS, _GENERATOR_FIELDS)
    return Bench(resource=check_text("generator.resource", gen["resource"]),
                 backend=check_text("generator.backend", gen["backend"], empty=True),
                 amplitude_vpp=gen["amplitude_vpp"], offset_v=gen["offset_v"],
                 limit_v=gen["limit_v"], timeout_s=gen["timeout_s"],
                 tracker=check_table("tracker", data["tracker"]),
                 executor=data.get("executor", {}), name=data.get("name", "bench"),
                 description=data.get("description", ""))
