"""Tests of hybrid.checks: argument checks, record files and their content hash."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid.checks import (
    check_choice,
    check_int,
    check_number,
    check_vector,
    none_if_nan,
    read_record,
    verify_hash,
    write_record,
)
from hybrid.controller import paper_controller
from hybrid.controller_file import controller_from_dict
from hybrid.robot import Disturbance, Kick, nominal_robot
from hybrid.robot_file import robot_from_dict


@pytest.mark.parametrize(("check", "bad"), [
    (lambda v: check_number("x", v), True), (lambda v: check_number("x", v), math.nan),
    (lambda v: check_number("x", v), "3"), (lambda v: check_number("x", v, (0, 1)), 2.0),
    (lambda v: check_number("x", v, (0, 1), low_open=True), 0.0),
    (lambda v: check_number("x", v, (0, 1), high_open=True), 1.0),
    (lambda v: check_int("x", v, 1), 0), (lambda v: check_int("x", v), 1.0),
    (lambda v: check_int("x", v), False), (lambda v: check_choice("x", v, ("a",)), "b"),
    (lambda v: check_vector("x", v, 2, "(a, b)"), [1.0, np.inf]),
    (lambda v: check_vector("x", v, 2, "(a, b)"), [1.0, 2.0, 3.0]),
])
def test_bad_values_are_refused_naming_the_argument(check, bad):
    with pytest.raises(ValueError, match=r"^x "):
        check(bad)


def test_record_round_trip_and_hash_check(tmp_path):
    path = write_record({"a": 1, "b": {"c": [1.0, 2.0]}}, tmp_path / "sub" / "r.toml")
    assert read_record(path) == {"a": 1, "b": {"c": [1.0, 2.0]}}
    (tmp_path / "bad.toml").write_text("a = ")
    with pytest.raises(ValueError, match="not valid TOML"):
        read_record(tmp_path / "bad.toml")
    with pytest.raises(ValueError, match="does not match"):
        verify_hash("sha256:0", "sha256:1")
    assert none_if_nan(math.nan) is None and none_if_nan(1.5) == 1.5


def _leaves(data, path=()):
    """Every leaf of nested TOML data, as a key path."""
    if isinstance(data, dict):
        for key, value in data.items():
            yield from _leaves(value, (*path, key))
    elif isinstance(data, list) and data and isinstance(data[0], dict | list):
        for i, value in enumerate(data):
            yield from _leaves(value, (*path, i))
    else:
        yield path


def _tampered(value):
    if isinstance(value, bool):
        return not value
    if isinstance(value, int | float):
        return value * 1.01 + 0.001
    if isinstance(value, str):
        return value + "x"
    if isinstance(value, list):
        return [*value[:-1], _tampered(value[-1])] if value else [1.0]
    raise AssertionError(f"unexpected leaf {value!r}")


def _edit(data, path, value):
    import copy

    out = copy.deepcopy(data)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


@pytest.mark.parametrize("kind", ["controller", "robot"])
def test_every_field_of_the_files_is_covered_by_the_hash(tmp_path, kind):
    # Change each leaf of the file in turn (the hash kept): every edited file is refused.
    ctrl = paper_controller(evidence=({"metric": "reach_rate", "value": 0.5, "ci": [0.4, 0.6],
                                       "runs": 10, "source": "s", "conditions": {"a": 1.0}},))
    robot = nominal_robot(paper_controller(),
                          disturbance=Disturbance((Kick(1.0, dx=0.5),), (0.01, 0.0)))
    data = (ctrl if kind == "controller" else robot).to_dict()
    load = controller_from_dict if kind == "controller" else robot_from_dict
    leaves = [p for p in _leaves(data) if p != ("content_hash",)]
    assert len(leaves) > 15
    for path in leaves:
        node = data
        for key in path:
            node = node[key]
        with pytest.raises(ValueError):
            load(_edit(data, path, _tampered(node)))


@pytest.mark.parametrize("version", [0, 2, True, "1"])
def test_a_file_of_another_schema_version_is_refused(version):
    from hardware.bench import Bench, bench_from_dict

    records = [(paper_controller().to_dict(), controller_from_dict),
               (nominal_robot(paper_controller()).to_dict(), robot_from_dict),
               (Bench().to_dict(), bench_from_dict)]
    for data, load in records:
        assert load(data).to_dict() == data  # version 1 loads
        with pytest.raises(ValueError, match=r"^schema_version must be 1, got "):
            load({**data, "schema_version": version})
