"""Tuning on a robot file: the controller's modes are the robot's, and it records the
file; twin and deploy refuse a controller tuned for another robot file."""

from __future__ import annotations

import json
import re

import pytest

from analysis.evidence import export_controller, tuned_controller
from analysis.stability import PAPER_SCENARIO, NoiseCondition
from analysis.tuning import tune
from analysis.tuning_space import SearchSpace, paper_base
from hybrid.checks import read_record, write_record
from hybrid.cli import main
from hybrid.controller import RobotRecord, paper_controller
from hybrid.controller_file import controller_from_dict, load_controller, save_controller
from hybrid.robot import Motion, Robot
from hybrid.robot_file import load_robot, save_robot
from hybrid.robot_modes import modes_from_robot, on_robot
from hybrid.schedules import PAPER_SCHEDULE

#: A robot unlike the paper's: other frequencies (and order), speeds and R_min.
MOTIONS = {"S-": Motion(14.0, -0.52, 0.0), "S+": Motion(38.0, 0.45, 0.0),
           "R": Motion(62.0, 0.42, -0.48)}
ROBOT = Robot(MOTIONS, rmin_mm=24.0, noise="gauss", amplitude=0.01, name="bench-2")
#: The same motions, another robot file (its noise differs, so does its hash).
OTHER = ROBOT.replace(amplitude=0.02, name="bench-3")


def _assert_modes_are_the_robots(ctrl, robot=ROBOT):
    assert ctrl.rmin_mm == robot.rmin_mm
    for name, spec in ctrl.modes.items():
        motion = robot.motions[name]
        assert (spec.frequency_hz, spec.u1, spec.u2) == (motion.frequency_hz, motion.u1,
                                                         motion.u2)
    assert ctrl.robot == RobotRecord(robot.content_hash, robot.name)


def _one_line_error(err, command):
    assert err.count("\n") == 1 and err.startswith(f"softdubins {command}: error: "), err
    assert "Traceback" not in err


# ------------------------------------------------------------------ the modes


def test_modes_come_from_the_robot_and_the_paper_base_is_on_them():
    modes = modes_from_robot(ROBOT)
    assert list(modes) == ["S+", "S-", "R"]
    assert {n: m.frequency_hz for n, m in modes.items()} == {"S+": 38.0, "S-": 14.0, "R": 62.0}
    for layout in ("paper", "rsminus", "forward"):
        base = paper_base(layout, ROBOT)
        _assert_modes_are_the_robots(base)
        assert set(base.modes) == set(paper_controller(layout=layout).modes)
        assert base.schedule == PAPER_SCHEDULE and base.layout.name == layout
    assert paper_base("paper").content_hash == paper_controller().content_hash
    assert paper_base("paper").robot is None


def test_decode_on_a_robot_keeps_the_parameters_and_takes_the_robots_modes():
    space = SearchSpace()
    x = [0.3, 0.25, 0.5, 0.7, 0.1, 1]
    plain, on = space.decode(x), space.decode(x, robot=ROBOT, name="c")
    _assert_modes_are_the_robots(on)
    assert (on.schedule, on.hysteresis, on.layout.name, on.name) == (
        plain.schedule, plain.hysteresis, plain.layout.name, "c")
    assert plain.robot is None and plain.rmin_mm == 30.0


@pytest.mark.parametrize(("motions", "mode", "words"), [
    ({k: v for k, v in MOTIONS.items() if k != "S-"}, "S-", "no motion named 'S-'"),
    ({**MOTIONS, "R": Motion(62.0, 0.42, 0.48)}, "R", "turn clockwise moving forward"),
    ({**MOTIONS, "R": Motion(62.0, -0.42, -0.48)}, "R", "turn clockwise moving forward"),
    ({**MOTIONS, "S+": Motion(38.0, -0.45, 0.0)}, "S+", "move forward"),
    ({**MOTIONS, "S-": Motion(14.0, 0.52, 0.0)}, "S-", "move backward"),
], ids=["missing", "anticlockwise", "backward-arc", "forward-backward", "backward-forward"])
def test_a_robot_file_without_a_usable_mode_is_refused_naming_it(tmp_path, capsys, motions,
                                                                  mode, words):
    path = save_robot(ROBOT.replace(motions=motions), tmp_path / "bad.toml")
    robot = load_robot(path)
    with pytest.raises(ValueError, match=re.escape(f"robot file '{path}' has no usable mode "
                                                   f"{mode}: ") + f".*{words}"):
        modes_from_robot(robot)
    with pytest.raises(ValueError, match=re.escape(f"no usable mode {mode}:")):
        tune(budget=5, population=5, robot=robot)
    code = main(["tune", "--robot", str(path), "--budget", "5", "--population", "5",
                 "--quiet", "--out", str(tmp_path / "t.toml")])
    err = capsys.readouterr().err
    assert code == 2 and f"--robot: robot file '{path}' has no usable mode {mode}" in err
    _one_line_error(err, "tune")
    assert not (tmp_path / "t.toml").exists()


# --------------------------------------------------------- the controller file


def test_the_robot_record_is_in_the_file_and_its_hash(tmp_path):
    ctrl = on_robot(paper_controller(layout="rsminus"), ROBOT)
    bare = ctrl.replace(robot=None)
    assert ctrl.content_hash != bare.content_hash
    assert "robot" not in bare.content()  # a controller for no robot keeps its old hash
    assert ctrl.content_hash != ctrl.replace(robot=RobotRecord(OTHER.content_hash,
                                                               ROBOT.name)).content_hash
    path = save_controller(ctrl, tmp_path / "c.toml")
    data = read_record(path)
    assert data["robot"] == {"content_hash": ROBOT.content_hash, "name": "bench-2"}
    back = load_controller(path)
    assert back.robot == ctrl.robot and back.content_hash == ctrl.content_hash
    # a file without the table (as every older file) loads, for no robot
    del data["robot"]
    data["content_hash"] = bare.content_hash
    assert load_controller(write_record(data, tmp_path / "old.toml")).robot is None


@pytest.mark.parametrize(("robot", "message"), [
    ({"content_hash": "sha256:abc", "name": "x"}, "robot.content_hash must be 'sha256:'"),
    ({"content_hash": ROBOT.content_hash}, "robot.name is missing"),
    ({"content_hash": ROBOT.content_hash, "name": ""}, "robot.name must be a non-empty"),
    ({"content_hash": ROBOT.content_hash, "name": "x", "path": "r.toml"},
     "robot.path is not a known field"),
    ("bench-2", "robot must be a table"),
])
def test_a_bad_robot_table_is_refused_naming_the_field(robot, message):
    data = on_robot(paper_controller(), ROBOT).to_dict()
    with pytest.raises(ValueError, match=message):
        controller_from_dict({**data, "robot": robot}, verify_hash=False)


# ------------------------------------------------------------------- tuning


@pytest.fixture(scope="module")
def robot_tuning():
    return tune(budget=5, population=5, runs=6, seed=2, robot=ROBOT, scenarios=PAPER_SCENARIO,
                conditions=(NoiseCondition("gauss", 0.02),))


def test_tuning_on_a_robot_gives_a_controller_on_its_modes(tmp_path, robot_tuning):
    best, paper = robot_tuning.best.controller, robot_tuning.paper.controller
    _assert_modes_are_the_robots(best)
    _assert_modes_are_the_robots(paper)
    assert paper.schedule == PAPER_SCHEDULE and paper.layout.name == "paper"
    ctrl = tuned_controller(robot_tuning)
    path, digest = export_controller(ctrl, tmp_path / "tuned.toml")
    loaded = load_controller(path)
    _assert_modes_are_the_robots(loaded)
    assert loaded.content_hash == digest
    assert read_record(path)["robot"]["content_hash"] == ROBOT.content_hash


@pytest.mark.slow
def test_tune_command_on_a_robot_file(tmp_path, capsys):
    robot_path = save_robot(ROBOT, tmp_path / "robot.toml")
    out = tmp_path / "tuned.toml"
    code = main(["tune", "--robot", str(robot_path), "--budget", "5", "--population", "5",
                 "--runs", "5", "--held-out-runs", "5", "--robustness-runs", "0",
                 "--workers", "1", "--quiet", "--out", str(out), "--json"])
    reply = json.loads(capsys.readouterr().out)
    assert code == 0
    _assert_modes_are_the_robots(load_controller(out), load_robot(robot_path))
    assert reply["robot"]["content_hash"] == ROBOT.content_hash
    assert reply["rmin_mm"] == 24.0 and reply["modes"]["R"]["frequency_hz"] == 62.0
    assert str(robot_path) in reply["paper_rows"] and "S- 14 Hz" in reply["paper_rows"]
    assert {"paper", "paper-rsminus", "tuned"} <= set(reply["table"][0])


# ------------------------------------------------------------- twin and deploy


@pytest.fixture
def robot_files(tmp_path):
    """The robot file, another robot file and a controller tuned for the first."""
    robot = save_robot(ROBOT, tmp_path / "robot.toml")
    other = save_robot(OTHER, tmp_path / "other.toml")
    ctrl = on_robot(paper_controller(layout="rsminus"), load_robot(robot))
    return {"robot": str(robot), "other": str(other),
            "controller": str(save_controller(ctrl, tmp_path / "c.toml")),
            "plain": str(save_controller(paper_controller(layout="rsminus"),
                                         tmp_path / "plain.toml"))}


@pytest.fixture
def no_twin_run(monkeypatch):
    """A twin scenario that stops as soon as it starts (the checks before it have passed)."""
    import hardware.twin

    def started(*args, **kwargs):
        raise RuntimeError("the scenario started")

    monkeypatch.setattr(hardware.twin, "run_scenario", started)


def test_twin_refuses_a_controller_tuned_for_another_robot_file(robot_files, no_twin_run,
                                                                capsys):
    twin = ["twin", "--scenario", "quadrants", "--controller", robot_files["controller"]]
    code = main([*twin, "--robot", robot_files["other"]])
    err = capsys.readouterr().err
    assert code == 2
    for text in (robot_files["other"], OTHER.content_hash, "'bench-3'", ROBOT.content_hash,
                 "'bench-2'", robot_files["controller"], "--any-robot"):
        assert text in err
    _one_line_error(err, "twin")
    for argv in ([*twin, "--robot", robot_files["other"], "--any-robot"],
                 [*twin, "--robot", robot_files["robot"]], twin,
                 ["twin", "--scenario", "quadrants", "--controller", robot_files["plain"],
                  "--robot", robot_files["other"]]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 1 and "the scenario started" in err, argv


@pytest.fixture
def bench_run(tmp_path, robot_files, rendered_camera):
    """deploy's arguments for a dry run of six rendered frames on the simulated DG822."""
    from hardware.bench import Bench, save_bench

    return ["deploy", "--bench", str(save_bench(Bench(), tmp_path / "b.toml")), *rendered_camera,
            "--goal", "150,60", "--log", str(tmp_path / "run.csv"), "--json"]


def test_deploy_needs_the_robot_file_the_controller_was_tuned_for(robot_files, bench_run,
                                                                  capsys):
    deploy = [*bench_run, "--controller", robot_files["controller"]]
    code = main(deploy)
    err = capsys.readouterr().err
    assert code == 2 and "'bench-2'" in err and ROBOT.content_hash in err and "--robot" in err
    _one_line_error(err, "deploy")
    code = main([*deploy, "--robot", robot_files["other"]])
    err = capsys.readouterr().err
    assert code == 2 and OTHER.content_hash in err and ROBOT.content_hash in err
    _one_line_error(err, "deploy")
    for extra, given in ((["--robot", robot_files["robot"]], ROBOT),
                         (["--robot", robot_files["other"], "--any-robot"], OTHER),
                         (["--any-robot"], None)):
        code = main([*deploy, *extra])
        reply = json.loads(capsys.readouterr().out)
        assert code == 1 and reply["reason"] == "camera_stopped" and reply["output_off"]
        assert reply["robot"]["tuned_for"] == {"content_hash": ROBOT.content_hash,
                                               "name": "bench-2"}
        assert reply["robot"]["given"] == (None if given is None else {
            "path": robot_files["robot" if given is ROBOT else "other"],
            "content_hash": given.content_hash, "name": given.name})
    # a controller tuned for no robot file runs as before, with or without --robot
    code = main([*bench_run, "--controller", robot_files["plain"]])
    reply = json.loads(capsys.readouterr().out)
    assert code == 1 and reply["reason"] == "camera_stopped"
    assert reply["robot"] == {"given": None, "tuned_for": None, "any_robot": False}
