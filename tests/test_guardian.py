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

from hardware.guardian import start_guardian

PARENT = """
import sys, time
from hardware.guardian import start_guardian
g = start_guardian({res!r}, {backend!r}, record_file={record!r})
print("ready", flush=True)
time.sleep(60)
"""


@pytest.fixture
def probe(probe):
    """The session of conftest.py (reset; OFF again at the end) with the output switched ON."""
    probe.write(":OUTP1 ON")
    assert probe.query(":OUTP1?") == "ON"
    return probe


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


DROPPED_LINK = """
import socket, sys, threading, time
import hardware.guardian as guardian

server = socket.create_server(("127.0.0.1", 0))
state = ["ON"]

def serve():  # closes its first connection at once, then behaves like the DG822
    first, _ = server.accept()
    first.close()
    while True:
        conn, _ = server.accept()
        with conn, conn.makefile("rwb") as io:
            for line in io:
                if line.strip().upper() == b":OUTP1 OFF":
                    state[0] = "OFF"
                elif line.strip().upper() == b":OUTP1?":
                    io.write(state[0].encode() + b"\\n")
                    io.flush()

threading.Thread(target=serve, daemon=True).start()
opened = guardian._open

def open_late(*args):  # the instrument's close arrives before the first command
    res = opened(*args)
    time.sleep(0.3)
    return res

guardian._open = open_late
port = server.getsockname()[1]
code = guardian._make_safe(f"TCPIP::127.0.0.1::{port}::SOCKET", "@py", sys.argv[1])
print(code, state[0])
"""


def test_a_connection_closed_by_the_instrument_does_not_hang_the_guardian(tmp_path):
    # pyvisa-py's device clear of a raw socket spins forever once the peer has closed the
    # connection (a leaked guardian was found at 96 % CPU for 20 min): the guardian must
    # not clear a socket, bound every attempt, and switch OFF on a fresh connection.  In a
    # child process, so that a regression fails on the timeout instead of hanging the run.
    record = tmp_path / "guardian.log"
    proc = subprocess.run([sys.executable, "-c", DROPPED_LINK, str(record)],
                          capture_output=True, text=True, timeout=30)
    assert proc.stdout.split() == ["0", "OFF"], proc.stderr
    assert "-> OFF" in record.read_text()


def test_the_attempt_deadline_interrupts_a_call_that_never_returns():
    from hardware.guardian import _deadline

    start = time.monotonic()
    with pytest.raises(TimeoutError), _deadline(0.2):
        while True:
            pass
    assert time.monotonic() - start < 1.0
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)  # disarmed afterwards


def test_device_clear_is_not_sent_to_a_raw_socket():
    from hardware.generator_session import device_clear

    class Resource:
        cleared = False

        def __init__(self, name: str) -> None:
            self.resource_name = name

        def clear(self) -> None:
            self.cleared = True

    socket, usb = Resource("TCPIP0::10.0.0.5::5555::SOCKET"), Resource("USB0::1::2::3::INSTR")
    assert not device_clear(socket) and not socket.cleared
    assert device_clear(usb) and usb.cleared
