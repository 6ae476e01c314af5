"""Tests of hybrid.robot: the robot model, its file, and the plant step."""

from __future__ import annotations

import math
import pickle
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid.controller import paper_controller
from hybrid.modes import propagate
from hybrid.plant import step_poses
from hybrid.robot import (
    Disturbance,
    Kick,
    Motion,
    Robot,
    load_robot,
    nominal_robot,
    robot_from_dict,
    save_robot,
)


def _robot(**changes):
    return nominal_robot(paper_controller(), **changes)


def test_nominal_robot_moves_as_the_controller_believes():
    ctrl = paper_controller()
    robot = nominal_robot(ctrl)
    assert robot.rmin_mm == ctrl.rmin_mm and robot.source is None
    for name, mode in ctrl.modes.items():
        m = robot.motion_at(mode.frequency_hz)
        assert m is not None and (m.u1, m.u2) == (mode.u1, mode.u2) and robot.motions[name] == m
    u1, u2 = robot.velocities_for([m.frequency_hz for m in ctrl.modes.values()], ctrl.rmin_mm)
    assert u1.tolist() == [*(m.u1 for m in ctrl.modes.values()), 0.0, 0.0]
    assert u2.tolist() == [*(m.u2 for m in ctrl.modes.values()), 0.0, 0.0]


def test_unknown_frequency_does_not_move_and_is_refused_for_a_controller():
    robot = _robot()
    assert robot.motion_at(31.0) is None
    with pytest.raises(ValueError, match="no motion at 31 Hz"):
        robot.velocities_for([31.0], 30.0)


def test_scaled_robot_changes_speeds_and_radii_only():
    robot = _robot()
    slow = robot.scaled(speed=0.8)
    wide = robot.scaled(rmin=1.2)
    r, r_wide = robot.motions["R"], wide.motions["R"]
    assert slow.motions["S+"].u1 == pytest.approx(0.8 * robot.motions["S+"].u1)
    assert r_wide.u1 / abs(r_wide.u2) == pytest.approx(1.2 * r.u1 / abs(r.u2))
    assert wide.motions["S-"] == robot.motions["S-"]
    assert slow.content_hash != robot.content_hash != wide.content_hash


def test_file_round_trip_keeps_everything_and_the_hash(tmp_path):
    robot = _robot(noise="uniform", amplitude=0.02, integrator="exact", latency_frames=2,
                   disturbance=Disturbance((Kick(3.0, dy=1.0), Kick(5.0, dtheta=-1.0)),
                                           (0.01, -0.02)), name="bench-7")
    path = save_robot(robot, tmp_path / "r.toml")
    back = load_robot(path)
    assert back.to_dict() == robot.to_dict()
    assert back.content_hash == robot.content_hash and back.source == str(path)
    assert back.record() == {"path": str(path), "content_hash": robot.content_hash,
                             "name": "bench-7"}


def test_robots_pickle_for_worker_processes():
    robot = _robot(noise="gauss", amplitude=0.01)
    assert pickle.loads(pickle.dumps(robot)).content_hash == robot.content_hash


def _edited(tmp_path, edit):
    data = _robot().to_dict()
    edit(data)
    return data


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.update(speed=1.0), "speed is not a known field"),
    (lambda d: d.pop("rmin_mm"), "rmin_mm is missing"),
    (lambda d: d.update(rmin_mm=-3.0), "rmin_mm"),
    (lambda d: d.update(integrator="rk4"), "integrator"),
    (lambda d: d.update(latency_frames=1.5), "latency_frames"),
    (lambda d: d.update(latency_frames=True), "latency_frames"),
    (lambda d: d["noise"].update(kind="pink"), "noise"),
    (lambda d: d["noise"].update(amplitude=math.nan), "amplitude"),
    (lambda d: d["motions"]["R"].update(u2="fast"), r"motions\.R\.u2"),
    (lambda d: d["motions"]["R"].update(hz=3.0), r"motions\.R\.hz is not a known field"),
    (lambda d: d["motions"]["R"].update(frequency_hz=30.0), "frequencies must be distinct"),
    (lambda d: d["disturbance"].update(drift=[1.0]), "drift"),
    (lambda d: d["disturbance"].update(kicks=[{"dx": 1.0}]), r"kicks\[0\]\.time is missing"),
    (lambda d: d.update(schema_version=2), "schema_version"),
])
def test_bad_fields_are_named(tmp_path, edit, field):
    data = _edited(tmp_path, edit)
    with pytest.raises(ValueError, match=field):
        robot_from_dict(data, verify_hash=False)


def test_a_tampered_file_is_refused(tmp_path):
    path = save_robot(_robot(), tmp_path / "r.toml")
    text = path.read_text().replace("u1 = 0.37", "u1 = 0.38", 1)
    path.write_text(text)
    assert tomllib.loads(text)  # still valid TOML
    with pytest.raises(ValueError, match="does not match"):
        load_robot(path)


def test_bad_constructor_arguments_are_named():
    with pytest.raises(ValueError, match="motions must not be empty"):
        Robot({}, 30.0)
    with pytest.raises(ValueError, match="speed scale"):
        _robot().scaled(speed=0.0)
    with pytest.raises(ValueError, match="frequency_hz"):
        Motion(0.0, 0.3, 0.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-1, 1), st.floats(-1, 1), st.floats(-np.pi, np.pi))
def test_euler_step_is_eq_20_and_exact_step_is_the_arc(u1, u2, x, theta):
    pose = np.array([[x, 0.5, theta]])
    dt = 1 / 15
    euler = step_poses(pose, np.array([u1]), np.array([u2]), dt, "euler")
    assert euler[0] == pytest.approx([x + u1 * math.cos(theta) * dt,
                                      0.5 + u1 * math.sin(theta) * dt, theta + u2 * dt])
    exact = step_poses(pose, np.array([u1]), np.array([u2]), dt, "exact")
    assert np.array_equal(exact, propagate(pose, u1, u2, dt))
    assert np.abs(exact - euler).max() <= abs(u1 * u2) * dt * dt + 1e-15

