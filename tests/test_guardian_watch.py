"""The guardian is checked before arming and watched every frame (heartbeats)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from hardware.generator import SIM_RESOURCE, sim_backend
from hardware.guardian import GuardianError, GuardianLost, _read_line, start_guardian
from hardware.twin import InstrumentProbe, run_twin
from hardware.twin_scenarios import TwinScenario
from hybrid.controller import paper_controller

CTRL = paper_controller(layout="rsminus")
SHORT = TwinScenario("short", starts=((0.0, 0.0, 0.3),), goals=((2.5, 0.0),),
                     max_run_time_s=30.0)


def test_a_guardian_that_cannot_reach_the_instrument_is_refused_at_start(tmp_path):
    record = tmp_path / "g.log"
    with pytest.raises(GuardianError, match=r"cannot reach 'TCPIP::127\.0\.0\.1::9::SOCKET'"):
        start_guardian("TCPIP::127.0.0.1::9::SOCKET", "@py", record, ready_timeout_s=20)
    assert "cannot reach" in record.read_text()
    with pytest.raises(GuardianError, match="cannot reach"):
        start_guardian(SIM_RESOURCE, "no-such-backend@nowhere", ready_timeout_s=20)


def test_heartbeats_see_a_guardian_that_died(tmp_path):
    record = tmp_path / "g.log"
    guardian = start_guardian(SIM_RESOURCE, sim_backend(), record)
    for _ in range(5):
        guardian.heartbeat()
        time.sleep(0.01)
    assert "watching" in record.read_text()
    guardian.process.send_signal(signal.SIGKILL)
    guardian.process.wait(timeout=10)
    with pytest.raises(GuardianLost):
        guardian.heartbeat()
    guardian.release()


def test_a_hung_guardian_is_lost_after_the_heartbeat_timeout(tmp_path):
    guardian = start_guardian(SIM_RESOURCE, sim_backend(), heartbeat_timeout_s=0.3)
    guardian.heartbeat()
    guardian.process.send_signal(signal.SIGSTOP)  # alive, but answering nothing
    try:
        with pytest.raises(GuardianLost, match="no heartbeat"):
            for _ in range(100):
                guardian.heartbeat()
                time.sleep(0.02)
    finally:
        guardian.process.send_signal(signal.SIGCONT)
        guardian.release()


def test_the_run_stops_with_the_output_off_when_the_guardian_dies(tmp_path):
    guardian = start_guardian(SIM_RESOURCE, sim_backend(), tmp_path / "g.log")

    def kill_guardian(row):
        if row["frame_id"] == 10:
            guardian.process.send_signal(signal.SIGKILL)
            guardian.process.wait(timeout=10)

    run = run_twin(CTRL, SHORT, image_size=(480, 360), guardian=guardian,
                   on_frame=kill_guardian, log_path=tmp_path / "run.csv")
    guardian.release()
    assert run.result.reason == "guardian_lost" and not run.result.reached
    assert run.result.output_off and not run.output_on_after
    assert run.result.frames <= 12
    with InstrumentProbe() as probe:
        assert probe.state()[0] is False


def test_a_released_guardian_records_its_life(tmp_path):
    record = tmp_path / "g.log"
    guardian = start_guardian(SIM_RESOURCE, sim_backend(), record)
    guardian.heartbeat()
    guardian.release()
    assert guardian.process.returncode == 0
    lines = record.read_text().splitlines()
    assert "watching" in lines[0] and "Rigol Technologies,DG822" in lines[0]
    assert lines[-1].endswith("released")


def test_a_record_that_cannot_be_written_does_not_stop_the_guardian(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("")
    guardian = start_guardian(SIM_RESOURCE, sim_backend(), blocked / "sub" / "g.log")
    guardian.heartbeat()
    guardian.release()
    assert guardian.process.returncode == 0


def _emulator_probe(name):
    import pyvisa

    return pyvisa.ResourceManager("@py").open_resource(
        name, read_termination="\n", write_termination="\n", timeout=2000)


def test_a_guardian_handed_over_switches_the_output_off_at_the_instrument(tmp_path, caplog):
    from hardware.emulator import running_emulator

    record = tmp_path / "g.log"
    with running_emulator() as name:
        guardian = start_guardian(name, record_file=record)  # the default VISA backend
        probe = _emulator_probe(name)
        try:
            probe.write(":OUTP1 ON")
            assert probe.query(":OUTP1?") == "ON"
            with caplog.at_level("WARNING", logger="hardware.guardian"):
                assert guardian.finish(output_off=False) is True
            assert guardian.process.returncode == 0
            assert not [r for r in caplog.records if r.levelname == "CRITICAL"]
            assert probe.query(":OUTP1?") == "OFF"  # read by another client
        finally:
            probe.write(":OUTP1 OFF")
            probe.close()
    text = record.read_text()
    assert "executor died" in text and ":OUTP1? -> OFF" in text


def test_a_guardian_that_cannot_confirm_off_says_so(tmp_path, caplog):
    from hardware.emulator import running_emulator

    record = tmp_path / "g.log"
    with running_emulator() as name:
        guardian = start_guardian(name, "@py", record)
    # the instrument is gone: every attempt to switch it off fails
    with caplog.at_level("CRITICAL", logger="hardware.guardian"):
        assert guardian.hand_over(timeout_s=60.0) is False
    assert guardian.process.returncode == 1
    assert [r.getMessage() for r in caplog.records if r.levelname == "CRITICAL"] == [
        "the guardian could not confirm the output OFF either (exit 1)"]
    lines = record.read_text().splitlines()
    attempts = [int(line.split(": attempt ")[1].split(" of 20: ")[0]) for line in lines
                if ": attempt " in line]
    assert attempts == list(range(1, 21))  # every attempt, counted from 1
    assert lines[-1].endswith("the output could NOT be confirmed OFF")


def test_a_refused_guardian_leaves_no_descriptor_open_and_exits_non_zero(tmp_path):
    before = sorted(os.listdir("/proc/self/fd"))
    with pytest.raises(GuardianError):
        start_guardian("TCPIP::127.0.0.1::9::SOCKET", "@py", ready_timeout_s=20)
    assert sorted(os.listdir("/proc/self/fd")) == before
    cmd_read, cmd_write = os.pipe()
    reply_read, reply_write = os.pipe()
    try:
        done = subprocess.run([sys.executable, "-m", "hardware.guardian",
                               "TCPIP::127.0.0.1::9::SOCKET", "@py", str(cmd_read),
                               str(reply_write)], pass_fds=(cmd_read, reply_write),
                              timeout=60, check=False)
        assert done.returncode == 1
        assert os.read(reply_read, 4096).startswith(b"cannot open the instrument")
    finally:
        for fd in (cmd_read, cmd_write, reply_read, reply_write):
            os.close(fd)


def test_a_run_that_confirmed_off_releases_its_guardian(tmp_path):
    record = tmp_path / "g.log"
    before = sorted(os.listdir("/proc/self/fd"))
    guardian = start_guardian(SIM_RESOURCE, sim_backend(), record)
    guardian.heartbeat()
    assert guardian.finish(output_off=True) is True
    assert sorted(os.listdir("/proc/self/fd")) == before  # both pipe ends closed
    assert guardian.process.returncode == 0
    assert record.read_text().splitlines()[-1].endswith("released")


def test_a_guardian_that_does_not_answer_in_time_is_refused_saying_so():
    import socket

    with socket.socket() as silent:  # accepts the connection, never answers *IDN?
        silent.bind(("127.0.0.1", 0))
        silent.listen(1)
        name = f"TCPIP::127.0.0.1::{silent.getsockname()[1]}::SOCKET"
        # the guardian's own VISA timeout (2 s) would only answer later, so the wait for
        # "ready" must give up first, after ready_timeout_s
        start = time.monotonic()
        with pytest.raises(GuardianError, match=r"no answer within 1\.5 s"):
            start_guardian(name, "@py", ready_timeout_s=1.5)
        assert time.monotonic() - start < 10.0


def test_a_dead_guardian_handed_over_is_reported(caplog):
    guardian = start_guardian(SIM_RESOURCE, sim_backend())
    guardian.process.send_signal(signal.SIGKILL)
    guardian.process.wait(timeout=10)
    with caplog.at_level("CRITICAL", logger="hardware.guardian"):
        assert guardian.hand_over(timeout_s=10.0) is False
    assert any(r.levelname == "CRITICAL" and "could not confirm" in r.getMessage()
               for r in caplog.records)


def test_an_answer_that_arrives_late_in_pieces_is_read_whole():
    """The ready wait uses the whole timeout and joins a line written in parts."""
    read_fd, write_fd = os.pipe()
    pieces = iter((b"rea", b"dy DG822\nrest"))

    def write_later() -> None:
        for piece in pieces:
            time.sleep(0.15)
            os.write(write_fd, piece)

    writer = threading.Thread(target=write_later)
    writer.start()
    try:
        assert _read_line(read_fd, 0.9) == "ready DG822"
    finally:
        writer.join()
        os.close(read_fd)
        os.close(write_fd)


def test_a_live_guardian_answers_heartbeats_for_longer_than_its_timeout(tmp_path):
    guardian = start_guardian(SIM_RESOURCE, sim_backend(), tmp_path / "g.log",
                              heartbeat_timeout_s=0.3)
    try:
        end = time.monotonic() + 1.2  # four timeouts: only echoes keep it alive
        while time.monotonic() < end:
            guardian.heartbeat()
            time.sleep(0.02)
    finally:
        guardian.finish(True)


def test_a_guardian_is_lost_after_two_seconds_without_an_echo_by_default():
    guardian = start_guardian(SIM_RESOURCE, sim_backend())
    guardian.heartbeat()
    guardian.process.send_signal(signal.SIGSTOP)  # alive, but answering nothing
    try:
        start = time.monotonic()
        with pytest.raises(GuardianLost, match="no heartbeat"):
            while time.monotonic() - start < 10.0:
                guardian.heartbeat()
                time.sleep(0.05)
        assert 2.0 <= time.monotonic() - start < 8.0  # not before the 2 s default
    finally:
        guardian.process.send_signal(signal.SIGCONT)
        guardian.release()
