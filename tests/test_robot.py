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
from hybrid.robot import Disturbance, Kick, Motion, ResponseRow, Robot, nominal_robot
from hybrid.robot_file import load_robot, robot_from_dict, save_robot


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
    with pytest.raises(ValueError, match=r"motions must not be empty \(or give a response"):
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



# ------------------------------------------------------------- response table

def _responsive(**changes):
    rows = (ResponseRow(10.0, -8.0, 0.0, "S-"), ResponseRow(20.0, 0.0, 0.0, "none"),
            ResponseRow(40.0, 12.0, -0.5, "R"))
    return Robot(**{"motions": {}, "rmin_mm": 24.0, "response": rows, **changes})


@pytest.mark.parametrize("hz, speed, yaw", [
    (10.0, -8.0, 0.0), (15.0, -4.0, 0.0), (20.0, 0.0, 0.0), (25.0, 3.0, -0.125),
    (37.5, 10.5, -0.4375), (40.0, 12.0, -0.5)])
def test_the_response_is_linear_between_rows(hz, speed, yaw):
    motion = _responsive().motion_at(hz)
    assert motion is not None and motion.frequency_hz == hz
    assert motion.u1 * 24.0 == pytest.approx(speed) and motion.u2 == pytest.approx(yaw)


@given(st.floats(10.0, 40.0))
def test_the_interpolated_response_lies_between_its_neighbouring_rows(hz):
    robot = _responsive()
    rows = robot.response
    i = max(k for k, r in enumerate(rows) if r.frequency_hz <= hz)
    j = min(i + 1, len(rows) - 1)
    motion = robot.motion_at(hz)
    assert motion is not None
    for got, a, b in ((motion.u1 * 24.0, rows[i].speed_mm_s, rows[j].speed_mm_s),
                      (motion.u2, rows[i].yaw_rate_rad_s, rows[j].yaw_rate_rad_s)):
        assert min(a, b) - 1e-12 <= got <= max(a, b) + 1e-12


def test_outside_the_table_the_robot_stands_still_and_own_motions_come_first():
    robot = _responsive(motions={"S+": Motion(30.0, 0.5, 0.0)})
    assert robot.motion_at(9.99) is None and robot.motion_at(40.5) is None
    assert robot.motion_at(30.0) == Motion(30.0, 0.5, 0.0)  # not the table's 6 mm/s arc
    u1, u2 = robot.velocities_for([5.0, 30.0, 40.0], 48.0)  # another length unit
    assert u1.tolist() == pytest.approx([0.0, 0.25, 0.25, 0.0, 0.0])  # 12 mm/s each
    assert u2.tolist() == pytest.approx([0.0, 0.0, -0.5, 0.0, 0.0])


def test_a_response_table_round_trips_and_a_file_without_one_has_no_such_key(tmp_path):
    robot = _responsive(evidence={"logs": [{"file": "a.csv", "frames": 12}]}, noise="gauss",
                        amplitude=0.01)
    back = load_robot(save_robot(robot, tmp_path / "r.toml"))
    assert back.response == robot.response and back.content_hash == robot.content_hash
    assert back.evidence["logs"][0]["frames"] == 12
    assert pickle.loads(pickle.dumps(back)).content_hash == robot.content_hash
    assert robot.scaled(speed=2.0).motion_at(40.0).u2 == pytest.approx(-1.0)
    plain = _robot().content()  # the hash of older files does not change
    assert "response" not in plain and "evidence" not in plain


@pytest.mark.parametrize("rows, field", [
    ([{"frequency_hz": 20.0, "speed_mm_s": 1.0, "yaw_rate_rad_s": 0.0},
      {"frequency_hz": 10.0, "speed_mm_s": 1.0, "yaw_rate_rad_s": 0.0}],
     r"response\[1\]\.frequency_hz must be above"),
    ([{"frequency_hz": 20.0, "speed_mm_s": math.nan, "yaw_rate_rad_s": 0.0}],
     r"response\[0\]\.speed_mm_s must be finite"),
    ([{"frequency_hz": 20.0, "speed_mm_s": 1.0}], r"response\[0\]\.yaw_rate_rad_s is missing"),
    ([{"frequency_hz": 20.0, "speed_mm_s": 1.0, "yaw_rate_rad_s": 0.0, "class": "L"}],
     r"response\[0\]\.class must be one of"),
    ({"frequency_hz": 20.0}, r"response must be an array of tables"),
])
def test_bad_response_rows_are_named(rows, field):
    data = _responsive().to_dict()
    data["response"] = rows
    with pytest.raises(ValueError, match=field):
        robot_from_dict(data, verify_hash=False)
