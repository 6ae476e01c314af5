"""Tests of hardware.sweep and the sweep command: frequency sweeps on the digital twin
(and one dry run on the bench's code path), their logs and their index.

The twin runs in this process on the simulated DG822 with small images and short
dwells; the command-line tests run the emulator and the guardians, as on the bench.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_checks import assert_one_line_error, run_cli

from hardware.bench import Bench
from hardware.camera import SyntheticSource
from hardware.executor_config import ExecutorConfig
from hardware.generator import DG822, GeneratorConfig
from hardware.identify import measure_response
from hardware.identify_data import load_logs
from hardware.render import RobotRenderer
from hardware.runlog import read_log
from hardware.sweep import TwinRig, run_sweep, twin_calibration
from hardware.sweep_executor import SweepExecutor
from hardware.sweep_index import (
    INDEX_NAME,
    SWEEP_SCHEMA,
    SweepIndex,
    calibration_record,
    prepare_out_dir,
)
from hardware.sweep_plan import MAX_FREQUENCIES, SweepSettings, parse_frequencies
from hardware.twin import InstrumentProbe
from hybrid.robot import Motion, Robot
from hybrid.robot_file import save_robot

SMALL = (320, 240)
#: Moves at 20 Hz (forward, 15 mm/s), 40 Hz (a right arc) and 50 Hz (backward); stands
#: still at any other frequency.
ROBOT = Robot(motions={"S+": Motion(20.0, 0.5, 0.0), "R": Motion(40.0, 0.3, -0.3),
                       "S-": Motion(50.0, -0.4, 0.0)},
              rmin_mm=30.0, integrator="exact", name="bench-like")
#: Fast enough (90 mm/s) to reach the edge of the twin's 480 mm wide view within seconds.
FAST = Robot(motions={"S+": Motion(20.0, 3.0, 0.0), "S-": Motion(30.0, -3.0, 0.0)},
             rmin_mm=30.0, name="fast")
#: Slow (3 mm/s forward at 20 Hz) under process noise: 3 s of driving measure its speed to
#: about ±20 %.
SLOW = Robot(motions={"S+": Motion(20.0, 0.1, 0.0)}, rmin_mm=30.0, noise="gauss",
             amplitude=0.005, integrator="exact", name="slow")


def _sweep(tmp_path: Path, frequencies: tuple[float, ...], *, robot: Robot = ROBOT,
           dwell_s: float = 1.0, arm: bool = True, bench: Bench | None = None,
           on_frame=None, seed: int = 3, image_size: tuple[int, int] = SMALL,
           **settings) -> tuple[SweepIndex, TwinRig]:
    """A twin sweep in this process (simulated DG822, small images by default) in
    ``tmp_path / "sweep"``; one run per frequency unless ``max_runs`` is given."""
    settings.setdefault("max_runs", 1)
    sweep = SweepSettings(frequencies, dwell_s=dwell_s, **settings)
    out = prepare_out_dir(tmp_path / "sweep")
    rig = TwinRig(sweep, bench or Bench(), arm=arm, robot=robot, on_frame=on_frame,
                  seed=seed, calibration=twin_calibration(robot, image_size))
    assert rig.calibration is not None
    index = SweepIndex(out, sweep, armed=arm, twin=True, robot=robot.record(),
                       calibration=calibration_record(rig.calibration, None),
                       sample_time_s=rig.sample_time_s, seed=seed)
    return run_sweep(index, rig), rig


def _check_index(index: SweepIndex) -> dict:
    """The index on disk is the returned one; every log is whole, hashed and all at its
    frequency; returns the index."""
    data = json.loads(index.path.read_text())
    assert data == index.to_dict()
    assert data["schema"] == SWEEP_SCHEMA and data["out"] == str(index.out_dir)
    for run in data["runs"]:
        path = index.out_dir / run["log"]
        assert hashlib.sha256(path.read_bytes()).hexdigest() == run["log_sha256"]
        log = read_log(path)
        assert log.frames == run["frames"] > 0
        assert np.all(log["frequency_hz"] == run["frequency_hz"])
        assert float(log.end["frequency_hz"]) == run["frequency_hz"]
        assert log.output_confirmed_off and run["output_off"]
        assert run["reason"] in log.end["command"]
    assert data["frames"] == sum(r["frames"] for r in data["runs"])
    return data


# ------------------------------------------------------------------ frequency lists

def test_frequency_ranges_include_their_stop_and_lists_keep_their_order():
    assert parse_frequencies("5:95:5") == tuple(float(f) for f in range(5, 96, 5))
    assert parse_frequencies("0.1:0.3:0.1") == (0.1, 0.2, 0.3)
    assert parse_frequencies("30, 10,20") == (30.0, 10.0, 20.0)
    assert parse_frequencies("7") == (7.0,)
    assert len(parse_frequencies(f"1:{MAX_FREQUENCIES}:1")) == MAX_FREQUENCIES


@pytest.mark.parametrize(("text", "words"), [
    ("0:10:5", "> 0 Hz, got 0"), ("-5", "> 0 Hz"), ("10,nan", "not a finite number"),
    ("10,inf", "not a finite number"), ("10,abc", "'abc' is not a number"),
    ("10,20,10", "10 Hz is listed twice"), ("10:5:1", "lies below the start"),
    ("10:20:0", "step must be > 0"), ("1:1e9:1e-9", f"more than {MAX_FREQUENCIES}"),
    ("1:2:3:4", "START:STOP:STEP"), ("", "needs START:STOP:STEP"),
])
def test_bad_frequency_lists_are_refused_naming_the_value(text, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(")):
        parse_frequencies(text)


# ------------------------------------------------------------------ the twin

def test_twin_sweep_drives_each_frequency_and_indexes_its_log(tmp_path):
    with InstrumentProbe() as probe:
        index, _rig = _sweep(tmp_path, (20.0, 30.0, 40.0))
        assert probe.state()[0] is False  # the simulated output is OFF after the sweep
    data = _check_index(index)
    assert data["complete"] and data["output_off"] and data["armed"] and data["twin"]
    assert data["frequencies_hz"] == [20.0, 30.0, 40.0]
    assert [r["log"] for r in data["runs"]] == ["sweep-020.000Hz.csv", "sweep-030.000Hz.csv",
                                                "sweep-040.000Hz.csv"]
    assert [r["reason"] for r in data["runs"]] == ["done"] * 3
    assert data["robot"] == ROBOT.record() and data["calibration"]["path"] is None
    assert data["sample_time_s"] == pytest.approx(1 / 15, rel=1e-5)
    assert sorted(p.name for p in index.out_dir.iterdir()) == sorted(
        [INDEX_NAME] + [r["log"] for r in data["runs"]])
    for run in data["runs"]:
        log = read_log(index.out_dir / run["log"])
        t, on, mode = log["t"], log["output_on"], log["mode"]
        # OFF for 0.5 s, ON for the dwell, OFF for 0.5 s, then the run ends
        assert list(dict.fromkeys(mode)) == ["LEAD", "DRIVE", "TAIL"]
        assert np.all(on[mode == "LEAD"] == 0) and np.all(on[mode == "DRIVE"] == 1)
        assert np.all(on[mode == "TAIL"] == 0)
        assert t[mode == "LEAD"].max() < 0.5 <= t[mode == "DRIVE"].min()
        assert t[mode == "DRIVE"].max() < 1.5 <= t[mode == "TAIL"].min()
        assert t[-1] - t[mode == "TAIL"].min() >= 0.5 - 1e-5
        assert (mode == "LEAD").sum() >= 5 and (mode == "TAIL").sum() >= 5
        first_on = int(np.argmax(on))
        assert log["command"][first_on] == "OUTPUT ON"
        assert "OUTPUT OFF" in log["command"][on.size - (mode == "TAIL").sum()]


def test_the_twin_puts_the_robot_back_at_the_centre_before_each_frequency(tmp_path):
    index, rig = _sweep(tmp_path, (20.0, 40.0, 50.0))
    centre = rig.centre_mm
    headings = []
    for run in index.to_dict()["runs"]:
        log = read_log(index.out_dir / run["log"])
        x, y, theta = run["start_mm"]
        assert (x, y) == pytest.approx(centre)
        assert log["raw_x_mm"][0] == pytest.approx(x, abs=0.5)
        assert log["raw_y_mm"][0] == pytest.approx(y, abs=0.5)
        assert math.cos(log["raw_theta"][0] - theta) > math.cos(0.05)
        headings.append(theta)
        moved = np.hypot(log["raw_x_mm"] - x, log["raw_y_mm"] - y)
        first_on = int(np.argmax(log["output_on"]))
        # the pose at frame k reflects the drive set after frame k-1: still up to and
        # including the frame that switched the output on, moving from the next one
        assert moved[:first_on + 1].max() < 0.3 < moved[first_on + 1]
        assert moved.max() > 5.0  # it was driven, far from where the previous run ended
    assert len({round(h, 6) for h in headings}) == 3  # a new random heading each time


def test_a_frequency_without_motion_leaves_the_robot_where_it_was_put(tmp_path):
    index, _ = _sweep(tmp_path, (30.0,))
    (run,) = index.to_dict()["runs"]
    log = read_log(index.out_dir / run["log"])
    assert log["output_on"].sum() > 10 and run["reason"] == "done"
    x, y, _ = run["start_mm"]
    assert np.hypot(log["raw_x_mm"] - x, log["raw_y_mm"] - y).max() < 0.5


def test_a_frequency_stops_early_at_the_edge_of_the_view(tmp_path):
    index, rig = _sweep(tmp_path, (20.0, 30.0), robot=FAST, dwell_s=30.0, edge_margin_px=40)
    data = _check_index(index)
    edge, again = data["runs"]  # the sweep goes on after a frequency stopped early
    for run in (edge, again):
        assert run["reason"] == "view_edge" and run["stopped_early"] and run["output_off"]
        assert "px of the border of the 320x240 px view" in run["detail"]
        assert run["time_s"] < 10.0  # long before the 30 s dwell
    assert data["complete"]
    log = read_log(index.out_dir / edge["log"])
    (at,) = np.flatnonzero(np.char.find(log["command"].astype(str), "view edge") >= 0)
    assert log["command"][at].startswith("OUTPUT OFF; view edge: the ")
    assert np.all(log["output_on"][at:] == 0) and np.all(log["mode"][at:] == "TAIL")
    assert log["t"][-1] - log["t"][at] >= 0.5 - 1e-5  # OFF frames after the stop
    # the robot stayed in the view: the tracker saw it to the end
    assert np.all(log["quality"] == 1)
    assert rig.calibration is not None


def test_an_imprecise_frequency_is_driven_again_up_to_max_runs(tmp_path):
    index, _ = _sweep(tmp_path, (20.0, 30.0), robot=SLOW, dwell_s=3.0, max_runs=3,
                      precision=0.04)
    data = _check_index(index)
    runs = data["runs"]
    assert [(r["frequency_hz"], r["run"]) for r in runs] == [(20.0, 1), (20.0, 2), (20.0, 3),
                                                             (30.0, 1)]
    assert [r["log"] for r in runs[:3]] == ["sweep-020.000Hz.csv", "sweep-020.000Hz-run2.csv",
                                            "sweep-020.000Hz-run3.csv"]
    widths = [r["half_width"] for r in runs[:3]]
    assert all(w > 0.04 for w in widths) and widths[2] < widths[0]
    assert runs[3]["half_width"] is None  # 30 Hz does not move it: one run
    assert data["complete"] and len({tuple(r["start_mm"]) for r in runs}) == 4
    # each run's width is that of all the frequency's runs so far, pooled
    for k in (1, 3):
        logs = load_logs(index.out_dir / r["log"] for r in runs[:k])
        width = measure_response(logs)[20.0].relative_half_width()
        assert width == pytest.approx(widths[k - 1])


def test_a_precise_frequency_is_driven_once(tmp_path):
    index, _ = _sweep(tmp_path, (20.0,), robot=SLOW, dwell_s=3.0, max_runs=3, precision=0.9)
    (run,) = index.runs
    assert run.run == 1 and run.half_width is not None and run.half_width <= 0.9
    off, _ = _sweep(tmp_path / "off", (20.0,), robot=SLOW, dwell_s=3.0, max_runs=3,
                    precision=0.0)
    assert [r.run for r in off.runs] == [1] and off.runs[0].half_width is None


def test_a_dry_run_never_switches_the_output_on(tmp_path):
    seen = []
    with InstrumentProbe() as probe:
        index, _ = _sweep(tmp_path, (20.0, 40.0), arm=False,
                          on_frame=lambda row: seen.append(probe.state()[0]))
    data = _check_index(index)
    assert not data["armed"] and data["complete"] and len(seen) == data["frames"]
    assert not any(seen)  # read at the instrument on every frame
    for run in data["runs"]:
        log = read_log(index.out_dir / run["log"])
        assert np.all(log["output_on"] == 0)
        assert "(dry run)" in set(log["command"]) and "OUTPUT ON" not in set(log["command"])
        x, y, _ = run["start_mm"]
        assert np.hypot(log["raw_x_mm"] - x, log["raw_y_mm"] - y).max() < 0.5


def test_sigint_mid_sweep_keeps_the_index_and_the_logs_and_the_output_off(tmp_path):
    frames = []

    def interrupt(row):
        frames.append(row["frequency_hz"])
        if frames.count(30.0) == 12:  # in the middle of the second frequency's dwell
            os.kill(os.getpid(), signal.SIGINT)

    with InstrumentProbe() as probe:
        index, _ = _sweep(tmp_path, (20.0, 30.0, 40.0), on_frame=interrupt)
        assert probe.state()[0] is False
    data = _check_index(index)
    assert [r["reason"] for r in data["runs"]] == ["done", "SIGINT"]
    assert data["output_off"] and not data["complete"]
    assert not (index.out_dir / "sweep-040.000Hz.csv").exists()  # no run after the signal
    assert data["runs"][1]["frames"] == 12


def test_the_index_is_written_before_the_first_run_and_after_each(tmp_path):
    seen = []

    def look(row):
        if row["frame_id"] == 0:
            seen.append(len(json.loads((tmp_path / "sweep" / INDEX_NAME).read_text())["runs"]))

    _sweep(tmp_path, (20.0, 40.0), on_frame=look)
    assert seen == [0, 1]


def test_a_pose_faster_than_max_speed_ends_the_run(tmp_path):
    # 90 mm/s against a bound of 5 mm/s (x 3) plus a 1 mm margin per frame
    bench = Bench(executor={"jump_margin_mm": 1.0})
    index, _ = _sweep(tmp_path, (20.0, 30.0), robot=FAST, bench=bench, max_speed_mm_s=5.0)
    data = _check_index(index)
    (run,) = data["runs"]  # the sweep stops after a run that did not end cleanly
    assert run["reason"] == "pose_jump" and run["output_off"] and not data["complete"]


def test_the_generator_must_allow_exactly_the_runs_frequency(tmp_path):
    settings = SweepSettings((20.0, 40.0), dwell_s=1.0)
    cal = twin_calibration(ROBOT, SMALL)
    camera = SyntheticSource(RobotRenderer(cal), [[0.0, 0.0, 0.0]] * 30)
    config = ExecutorConfig(goals_mm=((0.0, 0.0),), arm=True)
    both = DG822(GeneratorConfig((20.0, 40.0)))  # the sweep's frequencies, not the run's
    res = SweepExecutor(20.0, settings, camera, both, cal, config,
                        log_path=tmp_path / "x.csv").run()
    assert res.reason == "check_failed" and "not exactly this sweep run's 20 Hz" in res.detail
    assert res.frames == 0 and res.output_off
    with pytest.raises(ValueError, match="not one of the sweep's"):
        SweepExecutor(30.0, settings, camera, DG822(GeneratorConfig((30.0,))), cal, config)


def test_out_dir_must_be_new_or_empty_unless_forced(tmp_path):
    assert prepare_out_dir(tmp_path / "new").is_dir()
    (tmp_path / "new" / INDEX_NAME).write_text("{}")
    with pytest.raises(ValueError, match="holds an earlier sweep"):
        prepare_out_dir(tmp_path / "new")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("keep")
    with pytest.raises(ValueError, match="is not empty"):
        prepare_out_dir(tmp_path / "other")
    assert prepare_out_dir(tmp_path / "other", force=True).is_dir()
    assert (tmp_path / "other" / "notes.txt").read_text() == "keep"


# ------------------------------------------------------------------ the command

def _one_line_error(err: str) -> str:
    assert_one_line_error(err, "sweep")
    return err


@pytest.mark.parametrize(("spec", "words"), [
    ("0:10:5", "> 0 Hz"), ("10,nan", "not a finite number"), ("10,20,10", "listed twice"),
    ("1:300:1", f"more than {MAX_FREQUENCIES}"), ("ten", "not a number"),
    ("10:5:1", "below the start"), ("30e6", "2.5e+07"), ("10.0000001", "µHz"),
])
def test_bad_frequency_lists_are_one_line_usage_errors(tmp_path, capsys, spec, words):
    code, out, err = run_cli(["sweep", "--twin", str(tmp_path / "robot.toml"), "--frequencies",
                           spec, "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and out == ""
    assert f"--frequencies {spec}: " in _one_line_error(err) and words in err
    assert not (tmp_path / "out").exists()  # refused before anything was made


@pytest.mark.parametrize(("extra", "words"), [
    (["--dwell", "0"], "--dwell must be > 0"), (["--dwell", "nan"], "--dwell"),
    (["--dwell", "400"], "longer than the bench's max_run_time_s 300 s"),
    (["--edge-margin", "-1"], "--edge-margin"), (["--max-speed", "inf"], "--max-speed"),
    (["--pause", "-2"], "--pause"), (["--camera", "0"], "--camera is for the bench"),
    (["--precision", "-0.1"], "--precision must be >= 0"), (["--precision", "2"], "<= 1"),
    (["--max-runs", "0"], "--max-runs must be 1 to 20, got 0"),
])
def test_bad_twin_options_are_one_line_usage_errors(tmp_path, capsys, extra, words):
    code, _, err = run_cli(["sweep", "--twin", str(tmp_path / "robot.toml"), "--frequencies",
                         "10,20", "--out", str(tmp_path / "out"), *extra], capsys)
    assert code == 2 and words in _one_line_error(err)


def test_the_bench_needs_a_camera_and_its_files(tmp_path, capsys):
    argv = ["sweep", "--frequencies", "10,20", "--out", str(tmp_path / "out"), "--pause", "0"]
    code, _, err = run_cli(argv, capsys)
    assert code == 2 and "--camera is needed" in _one_line_error(err)
    code, _, err = run_cli([*argv, "--camera", "0", "--bench", str(tmp_path / "none.toml")],
                        capsys)
    assert code == 2 and "bench file" in _one_line_error(err)


def test_twin_sweep_command_json_and_an_existing_folder(tmp_path, capsys):
    robot = save_robot(ROBOT, tmp_path / "robot.toml")
    out = tmp_path / "out"
    argv = ["sweep", "--twin", str(robot), "--frequencies", "20", "--dwell", "0.5",
            "--out", str(out), "--arm", "--json"]
    code, stdout, _ = run_cli(argv, capsys)
    reply = json.loads(stdout)
    assert code == 0, reply
    assert reply["interrupted"] is None
    assert {k: v for k, v in reply.items() if k != "interrupted"} == json.loads(
        (out / INDEX_NAME).read_text())
    assert reply["complete"] and reply["output_off"] and reply["armed"]
    assert reply["robot"]["path"] == str(robot) and reply["seed"] == 0
    for run in reply["runs"]:  # the emulated DG822, each run watched by a guardian
        assert run["guardian"]["output_off"] and (out / run["guardian"]["record"]).is_file()
    before = (out / INDEX_NAME).read_text()
    code, _, err = run_cli(argv, capsys)
    assert code == 2 and "holds an earlier sweep" in _one_line_error(err)
    assert "--force" in err and (out / INDEX_NAME).read_text() == before
    code, _, _ = run_cli([*argv, "--force", "--frequencies", "40"], capsys)
    assert code == 0
    assert json.loads((out / INDEX_NAME).read_text())["frequencies_hz"] == [40.0]


def test_bench_dry_run_sweep_on_the_simulated_generator(tmp_path, capsys):
    import cv2

    from hardware.bench import save_bench
    from hardware.calibration import save_calibration, scale_calibration

    cal = scale_calibration(0.5, SMALL)
    save_calibration(cal, tmp_path / "cal.toml")
    frames = tmp_path / "frames"
    frames.mkdir()
    renderer = RobotRenderer(cal)
    for k in range(20):
        cv2.imwrite(str(frames / f"f{k:02d}.png"), renderer.render([80.0, 60.0, 0.2], k))
    bench = save_bench(Bench(), tmp_path / "bench.toml")
    code, stdout, _ = run_cli(["sweep", "--bench", str(bench), "--camera", str(frames),
                            "--calibration", str(tmp_path / "cal.toml"), "--frequencies",
                            "10,20", "--pause", "0", "--out", str(tmp_path / "out"),
                            "--json"], capsys)
    reply = json.loads(stdout)
    # the folder holds 20 frames, less than one run: the camera stops, so does the sweep
    assert code == 1 and not reply["twin"] and not reply["armed"] and reply["robot"] is None
    (run,) = reply["runs"]
    assert run["reason"] == "camera_stopped" and run["frames"] == 20 and run["output_off"]
    assert reply["calibration"]["path"] == str(tmp_path / "cal.toml")
    assert reply["bench"]["path"] == str(bench)
    log = read_log(tmp_path / "out" / run["log"])
    assert np.all(log["output_on"] == 0) and np.all(log["frequency_hz"] == 10.0)


def test_sigint_to_a_sweep_process(tmp_path):
    robot = save_robot(ROBOT, tmp_path / "robot.toml")
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "hybrid", "sweep", "--twin", str(robot),
                             "--frequencies", "20,40", "--dwell", "60", "--out", str(out),
                             "--arm", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    log = out / "sweep-020.000Hz.csv"
    deadline = time.monotonic() + 60
    while not (log.exists() and log.read_text().count("\n") > 30):
        if time.monotonic() > deadline or proc.poll() is not None:
            proc.kill()
            raise AssertionError(f"the sweep did not start logging: {proc.communicate()}")
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    reply = json.loads(stdout)
    assert [r["reason"] for r in reply["runs"]] == ["SIGINT"]
    assert reply["output_off"] and not reply["complete"]
    on_disk = json.loads((out / INDEX_NAME).read_text())
    assert on_disk["runs"] == reply["runs"]
    assert read_log(log).output_confirmed_off
    assert hashlib.sha256(log.read_bytes()).hexdigest() == reply["runs"][0]["log_sha256"]
    assert not (out / "sweep-040.000Hz.csv").exists()


@pytest.mark.parametrize(("typed", "goes_on"), [("\n", True), ("q\n", False), ("", False)])
def test_the_operator_is_asked_before_each_run(monkeypatch, capsys, typed, goes_on):
    from hardware import sweep_cli

    read, write = os.pipe()
    os.write(write, typed.encode())
    os.close(write)
    with os.fdopen(read) as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        assert sweep_cli._ask_operator(15.0, 2) is goes_on
    prompt = capsys.readouterr().err
    assert "put the robot back" in prompt and "drive 15 Hz again (run 2)" in prompt
