"""Tests of hardware.guardian: the output goes off even after kill -9 of the executor.

The instrument is the TCP emulator (:mod:`hardware.emulator`) in its own process, so
the state the guardian leaves is read back by this test process, a different client
from the guardian: a guardian that never switched the output OFF fails the test.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
import pyvisa

from hardware.emulator import running_emulator
from hardware.guardian import start_guardian

PARENT = """
import sys, time
from hardware.guardian import start_guardian
g = start_guardian({res!r}, {backend!r}, record_file={record!r})
print("ready", flush=True)
time.sleep(60)
"""


@pytest.fixture(scope="module")
def resource():
    with running_emulator() as name:
        yield name


@pytest.fixture
def probe(resource):
    """A session on the emulator with the output switched ON; OFF again at the end."""
    res = pyvisa.ResourceManager("@py").open_resource(
        resource, read_termination="\n", write_termination="\n", timeout=2000)
    res.write("*RST;*CLS;:OUTP1 ON")
    assert res.query(":OUTP1?") == "ON"
    yield res
    res.write(":OUTP1 OFF")
    assert res.query(":OUTP1?") == "OFF"
    res.close()


def _wait_for(path, text, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text():
            return path.read_text()
        time.sleep(0.1)
    raise AssertionError(f"{text!r} not in {path.read_text() if path.exists() else None!r}")


def test_guardian_switches_off_after_kill_9(tmp_path, resource, probe):
    record = tmp_path / "guardian.log"
    code = PARENT.format(res=resource, backend="@py", record=str(record))
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None and parent.stdout.readline().strip() == "ready"
    assert probe.query(":OUTP1?") == "ON"
    parent.send_signal(signal.SIGKILL)
    parent.wait(timeout=10)
    parent.stdout.close()
    text = _wait_for(record, "sent :OUTP1 OFF")
    assert "executor died" in text and ":OUTP1? -> OFF" in text
    assert probe.query(":OUTP1?") == "OFF"  # read by another client, another process


def test_released_guardian_leaves_the_instrument_alone(tmp_path, resource, probe):
    record = tmp_path / "guardian.log"
    guardian = start_guardian(resource, "@py", record_file=record)
    guardian.release()
    assert guardian.process.returncode == 0
    assert record.read_text().splitlines()[-1].endswith("released")
    assert probe.query(":OUTP1?") == "ON"  # untouched (the probe switches it OFF)
