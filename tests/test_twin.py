"""Tests of hardware.twin and the twin/deploy commands, including signals and kill -9
on a separate process."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hardware.runlog import LOG_COLUMNS, read_log
from hardware.twin import InstrumentProbe, run_scenario
from hardware.twin_scenarios import SCENARIOS
from hybrid.cli import main
from hybrid.controller import paper_controller
from hybrid.controller_file import save_controller

CTRL = paper_controller(layout="rsminus")
SYNTHESIS = paper_controller(layout="synthesis")


def test_the_synthesis_layout_docks_at_a_pose_and_a_threshold_law_is_refused(tmp_path, capsys):
    from hybrid.geometry import wrap_pi

    result = run_scenario(SYNTHESIS, "dock", out_dir=tmp_path)
    summary = result.to_dict()
    assert summary["reached"], summary["reasons"]
    assert not summary["output_on_after"]
    for run in result.runs:  # the logged (tracked) heading at the end is the goal's
        log = read_log(run.result.log_path)
        theta = log["theta"][np.isfinite(log["theta"])][-1]
        assert abs(float(wrap_pi(theta - SCENARIOS["dock"].goal_headings[-1]))) <= math.radians(5.5)
    assert main(["twin", "--scenario", "dock"]) == 2  # rsminus: no headings
    assert "cannot steer to" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_paper_scenarios_reach_their_goals(tmp_path, name):
    ctrl = CTRL if SCENARIOS[name].goal_headings is None else SYNTHESIS
    result = run_scenario(ctrl, name, out_dir=tmp_path)
    summary = result.to_dict()
    assert summary["reached"], summary["reasons"]
    assert not summary["output_on_after"]
    assert summary["max_tracking_error_mm"] < 0.5
    for run in result.runs:  # the truth is within the goal radius (+ tracking error)
        assert run.final_error_mm < CTRL.goal_radius * CTRL.rmin_mm + 1.0
    assert len(list(tmp_path.glob(f"{name}_*.csv"))) == len(SCENARIOS[name].starts)


def test_twin_command_json_and_plot(tmp_path, capsys):
    path = save_controller(CTRL, tmp_path / "c.toml")
    code = main(["twin", "--scenario", "wind", "--controller", str(path), "--out",
                 str(tmp_path / "out"), "--json"])
    reply = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in ("scenario", "reached", "time", "frames", "max_tracking_error_mm"):
        assert key in reply
    assert reply["reached"] and reply["output_off"] and reply["scenario"] == "wind"
    assert Path(reply["plot"]).stat().st_size > 1000
    log = read_log(tmp_path / "out" / "wind_0.csv")
    assert log.frames == reply["frames"] and log.output_confirmed_off
    assert reply["robot"]["path"] is None and reply["robot"]["name"] == "paper-rsminus-twin"


def test_twin_moves_the_robot_of_a_robot_file(tmp_path, capsys):
    # A robot file that turns its right arcs 20 % wider: the same controller (same
    # hash) reaches, and the JSON names the robot it ran on.
    robot = tmp_path / "wide.toml"
    assert main(["robot", "--out", str(robot), "--rmin-scale", "1.2", "--noise", "none"]) == 0
    capsys.readouterr()
    path = save_controller(CTRL, tmp_path / "c.toml")
    code = main(["twin", "--scenario", "wind", "--controller", str(path), "--robot",
                 str(robot), "--json"])
    reply = json.loads(capsys.readouterr().out)
    assert code == 0 and reply["reached"] and reply["output_off"]
    assert reply["robot"]["path"] == str(robot)


def test_deploy_dry_run_on_the_simulated_generator(tmp_path, capsys, rendered_camera):
    import numpy as np

    from hardware.bench import Bench, save_bench

    ctrl = save_controller(CTRL, tmp_path / "c.toml")
    deploy = ["deploy", "--bench", str(save_bench(Bench(), tmp_path / "bench.toml")),
              *rendered_camera, "--generator", "sim"]
    code = main([*deploy, "--controller", str(ctrl), "--goal", "150,60", "--log",
                 str(tmp_path / "d.csv"), "--json"])
    reply = json.loads(capsys.readouterr().out)
    assert code == 1 and reply["reason"] == "camera_stopped" and not reply["armed"]
    df = pd.read_csv(tmp_path / "d.csv").iloc[:-1]  # the last row is the end of the run
    assert len(df) == 6 and (df["output_on"] == 0).all()
    assert np.allclose(df["raw_x_mm"], 60.0 + np.arange(6), atol=0.3)
    bad = tmp_path / "bad.toml"
    bad.write_text(Path(ctrl).read_text().replace("rmin_mm = 30.0", "rmin_mm = 31.0"))
    assert main([*deploy, "--controller", str(bad), "--goal", "1,1"]) == 1


def _start_twin(tmp_path) -> tuple[subprocess.Popen[str], Path]:
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "hardware", "twin", "--scenario",
                             "quadrants", "--out", str(out), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    log = out / "quadrants_0.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if log.exists() and log.read_text().count("\n") > 40:
            return proc, log
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("the twin did not start logging")


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_to_a_running_twin_process(tmp_path, sig, code):
    proc, log = _start_twin(tmp_path)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    reply = json.loads(stdout)
    # On a loaded machine the first start may finish before the signal lands: the signal
    # ends the run in progress, and no later run starts.
    *before, last = reply["reasons"]
    assert last == signal.Signals(sig).name and all(r == "done" for r in before)
    assert reply["output_off"] and not reply["reached"]
    logs = [pd.read_csv(log.with_name(f"quadrants_{k}.csv")) for k in range(len(before) + 1)]
    assert all(list(df.columns) == list(LOG_COLUMNS) for df in logs)
    assert sum(len(df) - 1 for df in logs) == reply["frames"]  # less each run's end row
    assert all(df["mode"].iloc[-1] == "END" and df["output_on"].iloc[-1] == 0 for df in logs)


def test_kill_9_leaves_a_readable_log(tmp_path):
    proc, log = _start_twin(tmp_path)
    seen = log.read_text().count("\n")
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    df = pd.read_csv(log)
    assert list(df.columns) == list(LOG_COLUMNS)
    assert len(df) >= seen - 1
    assert df["frame_id"].tolist() == list(range(len(df)))  # whole rows only, none torn
    assert df["t"].notna().all() and df["mode"].notna().all()


def test_a_second_sigterm_while_finishing_does_not_lose_the_result(tmp_path):
    # The first SIGTERM ends the run; a second one 70 ms later, while the output is being
    # switched off and the result written, must not kill the process before it prints.
    proc, _log = _start_twin(tmp_path)
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.07)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    reply = json.loads(stdout)
    assert reply["reasons"][-1] == "SIGTERM" and reply["output_off"]


def test_the_twin_robot_moves_by_its_response_at_whatever_frequency_is_driven(tmp_path):
    from hardware.twin import run_twin
    from hardware.twin_scenarios import TwinScenario
    from hybrid.robot import Motion, ResponseRow, Robot
    from hybrid.robot_modes import on_robot

    # The true robot walks at any frequency of its bands; the controller drives 12, 36
    # and 58 Hz, none of them a row of the table: it reaches by the interpolated motion.
    rows = tuple(ResponseRow(*r) for r in ((5, 0, 0), (10, -9.0, 0), (20, -9.0, 0),
                                            (25, 0, 0), (30, 11.0, 0), (45, 11.0, 0),
                                            (50, 10.0, -0.4), (65, 10.0, -0.4), (70, 0, 0)))
    true = Robot({}, 25.0, response=rows, integrator="exact")
    believed = Robot({"S+": Motion(36.0, 0.44, 0.0), "S-": Motion(12.0, -0.36, 0.0),
                      "R": Motion(58.0, 0.4, -0.4)}, 25.0)
    ctrl = on_robot(CTRL, believed)
    scenario = TwinScenario("short", starts=((0.0, 0.0, 0.3),), goals=((3.0, 1.0),),
                            max_run_time_s=40.0)
    run = run_twin(ctrl, scenario, robot=true, image_size=(480, 360))
    assert run.result.reached and run.result.output_off and not run.output_on_after
    assert run.final_error_mm < 0.5 * ctrl.rmin_mm  # the true robot is at the goal
    still = run_twin(ctrl, scenario, robot=true.replace(response=rows[:1]),
                     image_size=(480, 360))  # only 5 Hz known: the robot never moves
    assert not still.result.reached and still.result.reason == "motion_implausible"


def _interrupt(res, method: str, after: bool) -> None:
    """Make ``res.method`` raise KeyboardInterrupt once, before or after its real work."""
    real = getattr(res, method)

    def once(*args, **kwargs):
        setattr(res, method, real)
        if after:
            real(*args, **kwargs)
        raise KeyboardInterrupt

    setattr(res, method, once)


@pytest.mark.parametrize(("method", "after"),
                         [("write", False), ("write", True), ("read", True)],
                         ids=["before-write", "between-write-and-read", "after-read"])
def test_probe_reads_true_state_after_an_interrupted_query(method, after):
    """A signal can land at any point of the probe's query; the next reading is still
    the instrument's own, neither a stale reply nor a timeout."""
    with InstrumentProbe() as probe:
        truth = probe.state()
        _interrupt(probe._res, method, after)
        with pytest.raises(KeyboardInterrupt):
            probe.state()
        assert probe.state() == truth
        assert probe.state() == truth
