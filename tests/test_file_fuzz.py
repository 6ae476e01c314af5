"""Fuzz test of every file the toolkit loads: controller, robot, calibration and bench.

A valid saved file of each kind is mutated (a key deleted or given a value of another
type, NaN, infinity, huge or negative numbers, empty strings; unknown keys; another
schema version; the file truncated, a byte flipped, a table or key duplicated) and
loaded.  Each mutated file must either load or be refused with one of the documented
exceptions — :class:`ValueError` (TOML and UTF-8 decode errors are ValueErrors) or
:class:`OSError` — whose message is one non-empty line.  Any other exception
(TypeError, KeyError, IndexError, AttributeError, ...) fails the test, and so does a
message that runs over several lines.  The command line gives the same refusals as
one line on stderr.
"""

from __future__ import annotations

import copy
import datetime
import functools
import json
import math
import re
import tempfile
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hardware.bench import Bench, load_bench, save_bench
from hardware.calibration import (
    Calibration,
    load_calibration,
    save_calibration,
    scale_calibration,
)
from hybrid.cli import main
from hybrid.controller import paper_controller
from hybrid.controller_file import load_controller, save_controller
from hybrid.robot import Disturbance, Kick, nominal_robot
from hybrid.robot_file import load_robot, save_robot

CTRL = paper_controller(evidence=({"metric": "reach_rate", "value": 0.5, "ci": [0.4, 0.6],
                                   "runs": 10, "source": "s", "conditions": {"a": 1.0}},))
ROBOT = nominal_robot(CTRL, noise="gauss", amplitude=0.01,
                      disturbance=Disturbance((Kick(1.0, dx=0.5),), (0.01, 0.0)))
CAL = Calibration(scale_calibration(0.5, (320, 240)).homography, (320, 240),
                  camera_matrix=np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0],
                                          [0.0, 0.0, 1.0]]),
                  dist_coeffs=np.array([-0.1, 0.01, 0.0, 0.0, 0.0]))


def _save_calibration(path: Path) -> Path:
    return save_calibration(CAL, path, reference={"image": "floor.png",
                                                  "points_u_v_x_y": [[0.0, 0.0, 0.0, 0.0]]})


#: kind -> (file name, writer, loader)
KINDS: dict[str, tuple[str, Callable[[Path], Any], Callable[[Path], Any]]] = {
    "controller": ("c.toml", lambda p: save_controller(CTRL, p), load_controller),
    "robot": ("r.toml", lambda p: save_robot(ROBOT, p), load_robot),
    "calibration": ("cal.toml", _save_calibration, load_calibration),
    "calibration-json": ("cal.json", _save_calibration, load_calibration),
    "bench": ("b.toml", lambda p: save_bench(Bench(), p), load_bench),
}


@functools.cache
def _original(kind: str) -> bytes:
    """The valid saved file of ``kind``, as bytes."""
    name, write, _ = KINDS[kind]
    with tempfile.TemporaryDirectory() as folder:
        return Path(write(Path(folder) / name)).read_bytes()


# ---------------------------------------------------------------------- mutations

#: Replacement values: other types, non-finite, huge, negative, empty.
ODD_VALUES = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -1.0, 0.0, -0.0,
                     0, -1, 1, 2**63 - 1, -(2**63), True, False, "", " ", "sim", "x" * 300,
                     "\n", [], [1.0], [1.0, 2.0], ["a", 1], [[1.0, 2.0], [3.0]], [[]], {},
                     {"a": 1}, {"kind": "power"}, [{"a": 1}], datetime.date(2024, 1, 1),
                     datetime.time(12, 0)]),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.one_of(st.integers(-5, 300), st.floats(-1e3, 1e3)), max_size=5),
)
VERSIONS = st.sampled_from([0, 2, -1, "1", 1.0, True, [1], {}, 2**63 - 1])
VERSION_KEYS = ("schema_version", "format_version")


def _paths(data: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path of nested TOML data (tables, arrays and their elements)."""
    out = [path] if path else []
    if isinstance(data, dict):
        for key, value in data.items():
            out += _paths(value, (*path, key))
    elif isinstance(data, list):
        for i, value in enumerate(data):
            out += _paths(value, (*path, i))
    return out


def _tables(data: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Key paths of every table (the top level included)."""
    out = [path] if isinstance(data, dict) else []
    if isinstance(data, dict | list):
        items = data.items() if isinstance(data, dict) else enumerate(data)
        for key, value in items:
            out += _tables(value, (*path, key))
    return out


def _node(data: Any, path: tuple[Any, ...]) -> Any:
    for key in path:
        data = data[key]
    return data


def _change(draw: st.DrawFn, data: dict[str, Any]) -> None:
    """One structural change of ``data``, in place."""
    op = draw(st.sampled_from(["delete", "set", "set", "unknown", "version"]))
    if op in ("delete", "set"):
        paths = _paths(data)
        if not paths:
            return
        path = draw(st.sampled_from(paths))
        parent = _node(data, path[:-1])
        if op == "delete":
            del parent[path[-1]]
        else:
            parent[path[-1]] = copy.deepcopy(draw(ODD_VALUES))  # never the shared constant
    elif op == "unknown":
        table = _node(data, draw(st.sampled_from(_tables(data))))
        table[draw(st.sampled_from(["unknown", "extra_key", "x"]))] = copy.deepcopy(
            draw(ODD_VALUES))
    else:
        data[draw(st.sampled_from(VERSION_KEYS))] = copy.deepcopy(draw(VERSIONS))


@st.composite
def data_mutations(draw: st.DrawFn, text: bytes, suffix: str) -> bytes:
    """One to three structural changes of the file's data, written back as TOML (JSON)."""
    data = json.loads(text) if suffix == ".json" else tomllib.loads(text.decode())
    for _ in range(draw(st.integers(1, 3))):
        _change(draw, data)
    if suffix == ".json":
        return json.dumps(data, default=str).encode()  # JSON has no dates: strings
    return tomli_w.dumps(data).encode()


@st.composite
def byte_mutations(draw: st.DrawFn, text: bytes) -> bytes:
    """A change of the file's bytes: truncated, a byte flipped, a line duplicated."""
    op = draw(st.sampled_from(["truncate", "flip", "duplicate", "insert", "replace"]))
    if op == "replace":  # another file altogether (valid JSON that is not a table, too)
        return draw(st.sampled_from([b"", b"[]", b"1", b"null", b'"text"', b"{}", b"\xff",
                                     b"\xef\xbb\xbf" + text, text.replace(b"\n", b"\r")]))
    if op == "truncate":
        return text[:draw(st.integers(0, len(text) - 1))]
    if op == "flip":
        i = draw(st.integers(0, len(text) - 1))
        return text[:i] + bytes([text[i] ^ draw(st.integers(1, 255))]) + text[i + 1:]
    lines = text.splitlines(keepends=True)
    if op == "duplicate":  # a table header or a key line, again at the end
        line = draw(st.sampled_from(lines))
        return text + b"\n" + line
    i = draw(st.integers(0, len(lines)))
    extra = draw(st.sampled_from([b"unknown = 1\n", b"[unknown]\n", b"[[x]]\n", b"= 3\n",
                                  b"\xff\xfe\n", b"schema_version = 2\n"]))
    return b"".join(lines[:i]) + extra + b"".join(lines[i:])


def _mutations(text: bytes, suffix: str) -> st.SearchStrategy[bytes]:
    return st.one_of(data_mutations(text, suffix), byte_mutations(text))


# ---------------------------------------------------------------------- the property

def _loads_or_refuses(load: Callable[[Path], Any], path: Path) -> str:
    """Load ``path``; a refusal must be a ValueError or OSError with a one-line message.

    Any other exception propagates (and fails the test).
    """
    try:
        load(path)
    except (ValueError, OSError) as exc:
        message = str(exc)
        assert message.strip(), f"{type(exc).__name__} with an empty message"
        assert "\n" not in message and "\r" not in message, message
        assert "Traceback" not in message, message
        return "refused"
    return "loaded"


def _check(kind: str, mutated: bytes, folder: Path) -> str:
    name, _, load = KINDS[kind]
    path = folder / name
    path.write_bytes(mutated)
    return _loads_or_refuses(load, path)


FUZZ = settings(max_examples=100, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_the_original_files_load(kind, tmp_path):
    assert _check(kind, _original(kind), tmp_path) == "loaded"


@pytest.mark.parametrize("kind", sorted(KINDS))
@FUZZ
@given(data=st.data())
def test_a_mutated_file_loads_or_is_refused_with_one_line(kind, tmp_path, data):
    text = _original(kind)
    mutated = data.draw(_mutations(text, Path(KINDS[kind][0]).suffix), label="file")
    _check(kind, mutated, tmp_path)


# ---------------------------------------------------------------------- the command line

def _cli_files(folder: Path) -> dict[str, Path]:
    return {kind: Path(write(folder / name)) for kind, (name, write, _) in KINDS.items()
            if kind != "calibration-json"}


#: (kind, how the file is damaged) run through the command line.
CLI_CASES = [
    ("controller", lambda t: t.replace(b"rmin_mm = 30.0", b"rmin_mm = 31.0")),
    ("controller", lambda t: t[: len(t) // 2]),
    ("robot", lambda t: t.replace(b"integrator = \"euler\"", b"integrator = 3")),
    ("calibration", lambda t: t.replace(b"format_version = 1", b"format_version = 2")),
    ("calibration", lambda t: b"\xff" + t),
    ("bench", lambda t: t.replace(b"amplitude_vpp = 2.0", b"amplitude_vpp = 20.0")),
    ("bench", lambda t: t + b"\n[generator]\n"),
    ("bench", lambda t: re.sub(rb"h_lo = \d+", b'h_lo = "red"', t, count=1)),
]


def _argv(kind: str, files: dict[str, Path], folder: Path) -> list[str]:
    if kind == "robot":
        return ["twin", "--scenario", "wind", "--robot", str(files["robot"])]
    return ["deploy", "--bench", str(files["bench"]), "--controller", str(files["controller"]),
            "--calibration", str(files["calibration"]), "--camera", str(folder / "frames"),
            "--generator", "sim", "--goal", "100,0", "--log", str(folder / "run.csv"),
            "--json"]


@pytest.mark.parametrize(("kind", "damage"), CLI_CASES,
                         ids=[f"{k}-{i}" for i, (k, _) in enumerate(CLI_CASES)])
def test_a_damaged_file_is_one_line_on_stderr(kind, damage, tmp_path, capsys):
    files = _cli_files(tmp_path)
    text = files[kind].read_bytes()
    assert damage(text) != text
    files[kind].write_bytes(damage(text))
    code = main(_argv(kind, files, tmp_path))
    out = capsys.readouterr()
    # A file the loader refuses is a failure of the run (exit 1, as for a missing file);
    # nothing ran, nothing printed but the error line.
    assert code == 1, out.err
    assert out.out == ""
    assert out.err.count("\n") == 1 and "Traceback" not in out.err, out.err
    assert out.err.startswith(f"softdubins {_argv(kind, files, tmp_path)[0]}: error: "), out.err
    assert not (tmp_path / "run.csv").exists()


# ---------------------------------------------------------------------- fixed cases

def _damaged(kind: str, old: bytes, new: bytes) -> bytes:
    text = _original(kind)
    assert old in text
    return text.replace(old, new, 1)


#: Files the fuzz test found refused with the wrong exception or message, since fixed:
#: (kind, damaged file, what the one-line refusal must say).
REGRESSIONS = [
    # schedule.kind of an unhashable type was a TypeError (hybrid/schedules.py)
    ("controller", _damaged("controller", b'kind = "power"', b"kind = []"),
     r"^schedule\.kind must be one of \['knots', 'power'\], got \[\]$"),
    ("controller", _damaged("controller", b'kind = "power"', b"kind = { a = 1 }"),
     r"^schedule\.kind must be one of"),
    # a file that is not UTF-8 was refused without naming it (hybrid/checks.py)
    ("controller", b"\xff" + _original("controller"), r"c\.toml: not valid TOML: 'utf-8' codec"),
    ("robot", _damaged("robot", b"euler", b"eul\xe9r"), r"r\.toml: not valid TOML: 'utf-8'"),
    ("bench", _original("bench")[:-3] + b"\xc3\n", r"b\.toml: not valid TOML: 'utf-8' codec"),
]


@pytest.mark.parametrize(("kind", "text", "message"), REGRESSIONS,
                         ids=[f"{k}-{i}" for i, (k, _, _) in enumerate(REGRESSIONS)])
def test_fixed_cases_are_refused_with_one_clear_line(kind, text, message, tmp_path):
    name, _, load = KINDS[kind]
    (tmp_path / name).write_bytes(text)
    with pytest.raises(ValueError) as info:
        load(tmp_path / name)
    assert re.search(message, str(info.value)), str(info.value)
    assert _check(kind, text, tmp_path) == "refused"


#: Faults the fuzz test found in the calibration loader, one file each: each used to
#: raise TypeError or OverflowError; now each is refused with one line.
CALIBRATION_FAULTS = [
    ("calibration", b"    [\n        0.5,\n        0.0,\n        -0.0,\n    ],",
     b"    [\n        0.5,\n        0.0,\n    ],"),  # a homography row of two values
    ("calibration", b"        0.5,\n        0.0,\n        -0.0,",
     b'        "a",\n        0.0,\n        -0.0,'),  # a homography entry "a"
    ("calibration", b"        0.5,\n        0.0,\n        -0.0,",
     b'        "0.5",\n        0.0,\n        -0.0,'),  # a number as a string
    ("calibration", b"dist_coeffs = [\n    -0.1,", b'dist_coeffs = [\n    "a",'),
    ("calibration", b"camera_matrix = [\n    [\n        300.0,",
     b"camera_matrix = [\n    [\n        [],"),
    ("calibration", b"        0.5,\n        0.0,\n        -0.0,",
     b"        1e308,\n        0.0,\n        -0.0,"),  # the determinant check overflowed
    ("calibration", b"format_version = 1", b"format_version = true"),
    ("calibration-json", None, b"[]"),  # valid JSON, not an object
    ("calibration-json", None, b"null"),
]


@pytest.mark.parametrize(("kind", "old", "new"), CALIBRATION_FAULTS,
                         ids=[f"{k}-{i}" for i, (k, _, _) in enumerate(CALIBRATION_FAULTS)])
def test_calibration_faults_found_by_fuzzing_are_refused(kind, old, new, tmp_path):
    text = new if old is None else _damaged(kind, old, new)
    assert _check(kind, text, tmp_path) == "refused"
