"""Tests of hardware.executor on the digital twin: checks, arming, faults, the log.

Every run must end with the simulated DG822 output OFF (read back through a second
VISA session) and a complete, pandas-readable log.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import time

import numpy as np
import pandas as pd
import pytest

from hardware.executor import Executor, load_checked_controller
from hardware.executor_config import ExecutorConfig
from hardware.generator import DG822, GeneratorConfig
from hardware.runlog import LOG_COLUMNS, read_log
from hardware.twin import InstrumentProbe, run_twin, twin_calibration
from hardware.twin_scenarios import Faults, TwinScenario
from hybrid.controller import paper_controller
from hybrid.controller_file import save_controller

CTRL = paper_controller(layout="rsminus")
SHORT = TwinScenario("short", starts=((0.0, 0.0, 0.3),), goals=((2.5, 0.0),),
                     max_run_time_s=30.0)
SMALL = (480, 360)


def _run(tmp_path, **kwargs):
    path = tmp_path / "run.csv"
    outputs = []

    def watch(row):
        outputs.append(row["output_on"])

    run = run_twin(CTRL, kwargs.pop("scenario", SHORT), log_path=path, image_size=SMALL,
                   on_frame=watch, **kwargs)
    df = pd.read_csv(path)
    assert list(df.columns) == list(LOG_COLUMNS)
    end = df.iloc[-1]  # the end of the run is a row of its own
    assert end["mode"] == "END" and run.result.reason in end["command"]
    assert end["output_on"] == 0 and "OUTPUT OFF confirmed" in end["command"]
    df = df.iloc[:-1]
    assert len(df) == run.result.frames == read_log(path).frames
    assert not run.output_on_after, "the simulated output was left ON"
    return run, df, outputs


def test_armed_run_reaches_the_goal_and_logs_every_frame(tmp_path):
    run, df, outputs = _run(tmp_path)
    res = run.result
    assert res.reason == "done" and res.reached and res.armed and res.output_off
    # reached in truth, not only in the tracker's opinion
    assert run.final_error_mm <= CTRL.goal_radius * CTRL.rmin_mm + 3.0
    assert run.max_tracking_error_mm < 0.5
    assert df["frame_id"].is_monotonic_increasing and df["t"].is_monotonic_increasing
    assert set(df["mode"]) <= {*CTRL.mode_names, "DONE", "SAFE"}
    assert df["mode"].iloc[-1] == "DONE" and df["output_on"].iloc[-1] == 0
    assert any(outputs)
    # frequency commands only when the mode changes, and only mode frequencies
    sent = df["command"].fillna("").str.contains("FREQ")
    changed = df["mode"].ne(df["mode"].shift())
    assert not (sent & ~changed).any()
    assert set(df["frequency_hz"].dropna()) <= {m.frequency_hz for m in CTRL.modes.values()}


def test_dry_run_never_enables_the_output(tmp_path):
    run, df, outputs = _run(tmp_path, arm=False, scenario=TwinScenario(
        "dry", SHORT.starts, SHORT.goals, max_run_time_s=1.0))
    assert run.result.reason == "max_time" and not run.result.armed
    assert not any(outputs) and (df["output_on"] == 0).all()
    assert df["command"].fillna("").str.contains("dry run").any()


def test_tampered_or_unexpected_controller_is_refused(tmp_path):
    path = save_controller(CTRL, tmp_path / "c.toml")
    assert load_checked_controller(path, CTRL.content_hash).content_hash == CTRL.content_hash
    with pytest.raises(ValueError, match="expected"):
        load_checked_controller(path, "sha256:" + "0" * 64)
    text = path.read_text().replace("goal_radius = 0.25", "goal_radius = 0.5")
    assert text != path.read_text()
    path.write_text(text)
    with pytest.raises(ValueError, match="content_hash"):
        load_checked_controller(path)


def test_checks_fail_before_anything_is_driven(tmp_path):
    cal = twin_calibration(SHORT, CTRL.rmin_mm, SMALL)
    from hardware.camera import SyntheticSource
    from hardware.render import RobotRenderer

    camera = SyntheticSource(RobotRenderer(cal), [[0.0, 0.0, 0.0]] * 5)
    wrong = DG822(GeneratorConfig((1.0, 2.0, 3.0)))  # not the controller's frequencies
    config = ExecutorConfig(goals_mm=((75.0, 0.0),), arm=True)
    res = Executor(CTRL, camera, wrong, cal, config, log_path=tmp_path / "x.csv").run()
    assert res.reason == "check_failed" and "frequencies" in res.detail and res.frames == 0
    with InstrumentProbe() as probe:
        assert probe.state()[0] is False
    hidden = SyntheticSource(RobotRenderer(cal), [[0.0, 0.0, 0.0]] * 5,
                             occlusion_at=lambda t, k: "both")
    freqs = tuple(CTRL.modes[m].frequency_hz for m in CTRL.mode_names)
    res = Executor(CTRL, hidden, DG822(GeneratorConfig(freqs)), cal, config).run()
    assert res.reason == "check_failed" and "first frame" in res.detail
    with pytest.raises(ValueError):
        ExecutorConfig(goals_mm=((math.nan, 0.0),))
    not_a_dg822 = DG822(GeneratorConfig(freqs), "USB0::0x1AB1::0x0643::NOPE::INSTR")
    res = Executor(CTRL, SyntheticSource(RobotRenderer(cal), [[0.0, 0.0, 0.0]]), not_a_dg822,
                   cal, config).run()
    assert res.reason == "check_failed" and "generator" in res.detail


@pytest.mark.parametrize(("faults", "reason"), [
    (Faults(camera_stop_frame=25), "camera_stopped"),
    (Faults(camera_error_frame=25), "camera_error"),
    (Faults(occlude=(20, 200, "front")), "tracking_lost"),
    (Faults(instrument_timeout_on=2), "instrument_error"),
    (Faults(instrument_error_on=2), "instrument_error"),
])
def test_faults_end_the_run_with_the_output_off(tmp_path, faults, reason):
    run, df, outputs = _run(tmp_path, faults=faults, lost_timeout_s=0.5)
    assert run.result.reason == reason and not run.result.reached
    assert run.result.output_off
    assert any(outputs)  # it was driving when the fault came
    assert df["frame_id"].notna().all()


def test_short_occlusion_is_safe_then_resumes(tmp_path):
    run, df, _ = _run(tmp_path, faults=Faults(occlude=(10, 14, "back")), lost_timeout_s=1.0)
    hidden = df[(df["frame_id"] >= 11) & (df["frame_id"] <= 14)]
    assert (hidden["mode"] == "SAFE").all() and (hidden["output_on"] == 0).all()
    assert run.result.reason == "done" and run.result.reached


def test_a_frozen_camera_ends_the_run_with_the_output_off(tmp_path):
    # The same image keeps coming with advancing timestamps while the robot drives on.
    run, df, outputs = _run(tmp_path, faults=Faults(camera_freeze_frame=10))
    res = run.result
    assert res.reason == "camera_frozen" and not res.reached and res.output_off
    assert not run.output_on_after and any(outputs)
    frozen_for = df["t"].iloc[-1] - df["t"].iloc[9]
    assert frozen_for <= ExecutorConfig(goals_mm=((0.0, 0.0),)).frozen_timeout_s + 0.1


@pytest.mark.parametrize("crop", [60, 1])
def test_frames_of_another_size_than_the_calibration_are_refused(tmp_path, crop):
    run, df, outputs = _run(tmp_path, faults=Faults(crop_left_px=crop))
    res = run.result
    assert res.reason == "frame_geometry" and "calibration is for" in res.detail
    assert not res.reached and res.output_off and not run.output_on_after
    assert not any(outputs)   # refused before anything was driven
    # the offending frame is logged as a row and kept as an image beside the log
    assert len(df) == 1 and df["command"].iloc[0].startswith("REFUSED frame_geometry")
    assert (tmp_path / "run-frame0.png").is_file() and "run-frame0.png" in res.detail


#: A start from which the robot must turn right (R) to reach its goal.
TURN = TwinScenario("turn", starts=((0.0, 0.0, 1.5),), goals=((3.0, 0.0),),
                    max_run_time_s=30.0)


def test_a_mirrored_image_ends_the_run_instead_of_reaching_a_wrong_goal(tmp_path):
    # Mirrored frames keep their size: only the motion tells. R turns clockwise, the
    # mirrored view shows a counter-clockwise turn.
    run, df, outputs = _run(tmp_path, scenario=TURN, faults=Faults(mirror=True))
    res = run.result
    assert res.reason == "motion_implausible" and "turned" in res.detail, res
    assert not res.reached and res.output_off and not run.output_on_after and any(outputs)
    assert "REFUSED motion_implausible" in df["command"].iloc[-1]
    assert df["output_on"].iloc[-1] == 0


def test_a_robot_that_does_not_move_ends_the_run(tmp_path):
    run, df, _outputs = _run(tmp_path, scenario=TURN, faults=Faults(stuck_frame=5))
    res = run.result
    assert res.reason == "motion_implausible" and not res.reached, res
    assert res.output_off and not run.output_on_after
    cfg = ExecutorConfig(goals_mm=((0.0, 0.0),))
    stuck_for = df["t"].iloc[-1] - df["t"].iloc[5]
    assert stuck_for <= cfg.motion_window_s + cfg.motion_timeout_s + 0.5


def test_a_pose_that_jumps_ends_the_run(tmp_path):
    # A bumped camera: from frame 12 the image content moves 40 px (about 20 mm here).
    run, df, _outputs = _run(tmp_path, faults=Faults(camera_shift=(12, 40, 0)))
    res = run.result
    assert res.reason == "pose_jump" and not res.reached and res.output_off, res
    assert not run.output_on_after and df["frame_id"].iloc[-1] == 12
    assert np.isnan(df["x_mm"].iloc[-1]) and df["output_on"].iloc[-1] == 0  # not driven on it


def test_a_failed_off_is_reported_honestly_and_exits_non_zero(tmp_path):
    # The connection is lost with the output ON: the run must not claim it is off, and
    # the command must not exit 0, even though the robot reached its goal.
    from hardware.deploy_cli import run_exit

    path = tmp_path / "off.csv"
    run = run_twin(CTRL, SHORT, log_path=path, image_size=SMALL, faults=Faults(off_fails=100))
    res = run.result
    assert run.output_on_after and not res.output_off    # the instrument is still ON
    log = read_log(path)  # the log says so too, and records the goal it pursued
    assert log.end is not None and log.end["output_on"] == "1" and not log.output_confirmed_off
    assert log.goals_mm.tolist() == [[g * CTRL.rmin_mm for g in SHORT.goals[0]]]
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.reason = "done"  # type: ignore[misc]  # a result cannot be edited after the run
    out = run_exit(res.to_dict(), "", [res.reason], res.reached, res.output_off)
    assert out.exit_code == 1 and "NOT confirmed OFF" in out.error
    assert run_exit({}, "", ["done"], True, True).exit_code == 0
    assert run_exit({}, "", ["SIGTERM"], False, True).exit_code == 143
    assert run_exit({}, "", ["SIGTERM"], False, False).exit_code == 1


@pytest.mark.parametrize("failures", [1, 2])
def test_shutdown_reconnects_until_off_is_confirmed(tmp_path, failures):
    # The first OFF commands time out (a connection glitch): shutdown reopens the port and
    # sends OFF again, and the instrument, read by another session, is OFF.
    run = run_twin(CTRL, SHORT, log_path=tmp_path / "g.csv", image_size=SMALL,
                   faults=Faults(off_fails=failures))
    assert run.result.output_off and not run.output_on_after


def test_hung_camera_trips_the_watchdog(tmp_path):
    start = time.monotonic()
    run, df, _ = _run(tmp_path, faults=Faults(camera_hang_frame=20, hang_s=20.0),
                      frame_timeout_s=0.3)
    assert run.result.reason == "camera_timeout" and run.result.output_off
    assert len(df) == 20
    # the watchdog interrupts the hung read: the run does not wait out the 20 s hang
    assert time.monotonic() - start < 10.0


def test_a_slow_frame_within_the_frame_timeout_does_not_trip_the_watchdog(tmp_path):
    # one read takes 0.25 s, well inside the 1 s limit: the run goes on to its goal
    run, df, _ = _run(tmp_path, faults=Faults(camera_hang_frame=10, hang_s=0.25),
                      frame_timeout_s=1.0)
    assert run.result.reason == "done" and run.result.reached and run.result.output_off
    assert len(df) > 10


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_run_turns_the_output_off(tmp_path, sig):
    path = tmp_path / "sig.csv"
    sent = []

    def kick(row):
        if row["frame_id"] == 15 and not sent:
            sent.append(True)
            os.kill(os.getpid(), sig)

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    run = run_twin(CTRL, SHORT, log_path=path, image_size=SMALL, on_frame=kick)
    assert run.result.reason == signal.Signals(sig).name
    assert not run.output_on_after and run.result.output_off
    log = read_log(path)
    assert log.frames == 16 and log.output_confirmed_off
    # the handlers the process had before the run are back (whatever they were)
    assert {s: signal.getsignal(s) for s in before} == before


def test_a_process_started_with_sigint_ignored_keeps_it_ignored(tmp_path):
    # A background shell starts Python with SIGINT ignored: the run must restore that,
    # not install the default handler.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        run = run_twin(CTRL, SHORT, log_path=tmp_path / "bg.csv", image_size=SMALL)
        assert run.result.reason == "done" and run.result.output_off
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


def test_an_unexpected_exception_ends_the_run_with_a_result_and_the_output_off(tmp_path):
    def boom(row):
        if row["frame_id"] == 10:
            raise RuntimeError("bug in a callback")

    run = run_twin(CTRL, SHORT, log_path=tmp_path / "e.csv", image_size=SMALL, on_frame=boom)
    assert run.result.reason == "internal_error" and "RuntimeError: bug" in run.result.detail
    assert run.result.output_off and not run.output_on_after
    with InstrumentProbe() as probe:
        assert probe.state()[0] is False
    log = read_log(tmp_path / "e.csv")
    assert log.frames == 11 and log.output_confirmed_off
    assert "internal_error" in log.end["command"]


_FULL_DISK = """
import json, resource, signal, sys
from hardware.twin import run_twin
from hardware.twin_scenarios import TwinScenario
from hybrid.controller import paper_controller
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), int(sys.argv[2])))
scenario = TwinScenario("short", starts=((0.0, 0.0, 0.3),), goals=((2.5, 0.0),))
run = run_twin(paper_controller(layout="rsminus"), scenario, log_path=sys.argv[1],
               image_size=(480, 360))
print(json.dumps({**run.result.to_dict(), "output_on_after": run.output_on_after}))
"""


def test_a_full_disk_ends_the_run_with_whole_rows_and_a_result(tmp_path):
    # The log's file system fills up mid-run (a file-size limit makes the kernel write
    # short): the run ends with the output OFF and its result, and no row is torn.
    import json
    import subprocess
    import sys

    path = tmp_path / "full.csv"
    proc = subprocess.run([sys.executable, "-c", _FULL_DISK, str(path), "3000"],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["reason"] == "log_error" and "could not be written" in result["detail"]
    assert result["output_off"] and not result["output_on_after"]
    log = read_log(path)  # whole rows only: a torn one would fail to parse
    assert 0 < log.frames < result["frames"] + 1 and path.stat().st_size <= 3000
    assert log["frame_id"].tolist() == list(range(log.frames))
