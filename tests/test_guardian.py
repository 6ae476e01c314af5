"""Tests of hardware.guardian: the output goes off even after kill -9 of the executor."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

from hardware.generator import SIM_RESOURCE, sim_backend
from hardware.guardian import start_guardian

PARENT = """
import sys, time
from hardware.guardian import start_guardian
g = start_guardian({res!r}, {backend!r}, record_file={record!r})
print("ready", flush=True)
time.sleep(60)
"""


def _wait_for(path, text, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text():
            return path.read_text()
        time.sleep(0.1)
    raise AssertionError(f"{text!r} not in {path.read_text() if path.exists() else None!r}")


def test_guardian_switches_off_after_kill_9(tmp_path):
    record = tmp_path / "guardian.log"
    code = PARENT.format(res=SIM_RESOURCE, backend=sim_backend(), record=str(record))
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None and parent.stdout.readline().strip() == "ready"
    parent.send_signal(signal.SIGKILL)
    parent.wait(timeout=10)
    text = _wait_for(record, "sent :OUTP1 OFF")
    assert "executor died" in text and ":OUTP1? -> OFF" in text


def test_released_guardian_leaves_the_instrument_alone(tmp_path):
    record = tmp_path / "guardian.log"
    guardian = start_guardian(SIM_RESOURCE, sim_backend(), record_file=record)
    guardian.release()
    assert guardian.process.returncode == 0
    assert record.read_text().splitlines()[-1].endswith("released")
