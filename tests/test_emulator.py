"""Tests of hardware.emulator: the TCP process and two independent clients.

One emulator subprocess per module (the ``resource`` fixture of ``conftest.py``),
reached through pyvisa-py (``@py``) from this process and from others.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import time

import pytest

from hardware import emulator
from hardware.dg822_model import IDN
from hardware.emulator import EmulatorServer, running_emulator
from hardware.generator import DG822, GeneratorConfig

OK = '0,"No error"'


def test_the_server_binds_only_a_loopback_address():
    with pytest.raises(ValueError, match="host"):
        EmulatorServer("0.0.0.0")


READ_OUTPUT = textwrap.dedent("""
    import sys, pyvisa
    res = pyvisa.ResourceManager("@py").open_resource(
        sys.argv[1], read_termination="\\n", write_termination="\\n", timeout=2000)
    print(res.query(":OUTP1?"))
""")


def read_output_elsewhere(resource: str) -> str:
    """``:OUTP1?`` read by a separate Python process."""
    done = subprocess.run([sys.executable, "-c", READ_OUTPUT, resource], capture_output=True,
                          text=True, timeout=20, check=True)
    return done.stdout.strip()


def test_resource_name_and_pyvisa_py(resource, probe):
    assert emulator._RESOURCE_LINE.fullmatch(resource)
    assert probe.query("*IDN?") == IDN
    assert probe.query(":SOURce1:FREQuency?") == "1.000000E+03"


def test_two_connections_and_another_process_share_one_instrument(resource, probe):
    import pyvisa

    other = pyvisa.ResourceManager("@py").open_resource(
        resource, read_termination="\n", write_termination="\n", timeout=2000)
    try:
        # each connection is served by its own thread: *OPC? on the writing
        # connection is the point after which every other client sees the write
        probe.write(":OUTP1 ON")
        assert probe.query("*OPC?") == "1"
        assert other.query(":OUTP1?") == "ON"
        assert read_output_elsewhere(resource) == "ON"
        other.write(":OUTP1 OFF")
        assert other.query("*OPC?") == "1"
        assert probe.query(":OUTP1?") == "OFF"
        assert read_output_elsewhere(resource) == "OFF"
    finally:
        other.close()


def test_the_limit_finding_over_tcp(probe):
    probe.write(":OUTP1:LOAD INF;:SOUR1:VOLT 4;:SOUR1:VOLT:OFFS 0.5;:OUTP1:VOLL:HIGH 3;"
                ":OUTP1:VOLL:LOW -3;:OUTP1:VOLL ON;:OUTP1 ON")
    probe.write(":SOUR1:VOLT 18")          # within the output's range, past the limit
    probe.write(":SOUR1:VOLT:OFFS 7")
    assert probe.query(":SYST:ERR?").startswith("-221,")
    assert probe.query(":SYST:ERR?").startswith("-221,")
    assert probe.query(":SYST:ERR?") == OK
    assert probe.query(":SOUR1:VOLT?;:SOUR1:VOLT:OFFS?") == "4.000000E+00;5.000000E-01"


def test_the_project_driver_session_and_another_process_reads_off(resource, probe):
    cfg = GeneratorConfig(frequencies_hz=(12.0, 30.0, 58.5), amplitude_vpp=4.0,
                          offset_v=0.5, limit_v=3.0)
    # a hostile previous state: limit ON and narrow, output ON, another load and offset
    probe.write(":SOUR1:VOLT 1;:OUTP1:VOLL:HIGH 1;:OUTP1:VOLL:LOW -1;:OUTP1:VOLL ON;"
                ":OUTP1:LOAD 75;:OUTP1 ON")
    assert probe.query(":SYST:ERR?") == OK
    gen = DG822(cfg, resource, backend="@py")
    with gen:
        assert probe.query(":OUTP1?;:OUTP1:VOLL?") == "OFF;ON"
        assert probe.query(":OUTP1:LOAD?") == "9.900000E+37"
        assert probe.query(":OUTP1:VOLL:HIGH?;:OUTP1:VOLL:LOW?") == \
            "3.000000E+00;-3.000000E+00"
        assert probe.query(":SOUR1:VOLT?;:SOUR1:VOLT:OFFS?") == "4.000000E+00;5.000000E-01"
        gen.set_frequency(30.0)
        gen.enable_output()
        assert gen.output_enabled() and probe.query(":OUTP1?") == "ON"
        assert probe.query(":SOUR1:FREQ?") == "3.000000E+01"
        gen.set_frequency(58.5)
        assert float(probe.query(":SOUR1:FREQ?")) == 58.5
    assert gen.confirmed_off and not gen.connected
    assert read_output_elsewhere(resource) == "OFF"
    assert probe.query(":SYST:ERR?") == OK


def test_pymeasure_dg800_driver_session(resource, probe):
    from pymeasure.instruments.rigol import DG800

    dg = DG800(resource, visa_library="@py", read_termination="\n", write_termination="\n",
               timeout=2000)
    try:
        assert dg.id == IDN
        assert dg.check_errors() == []
        dg.reset()
        assert dg.complete == "1"
        ch = dg.channel_1
        assert ch.output_enabled is False
        ch.load = 50
        assert ch.load == 50.0
        ch.high_impedance = True
        assert ch.load == 9.9e37          # pymeasure's own getter cannot map a number
        ch.sine = (500, 1, 0.25, 0)
        assert ch.waveform == ['"SIN', 500.0, 1.0, 0.25, '0.000000E+00"']
        assert ch.shape == "SIN"
        ch.shape = "SQU"
        assert ch.shape == "SQU"
        ch.frequency = 678.3
        assert ch.frequency == 678.3
        ch.square = (1000, 2, 0, 90)
        assert ch.waveform == ['"SQU', 1000.0, 2.0, 0.0, '9.000000E+01"']
        ch.pulse = (50, 1, 0, 0)
        ch.duty_cycle = 20
        assert ch.duty_cycle == 20.0
        ch.pulse_width = 1e-4
        assert ch.pulse_width == 1e-4
        ch.triangle = (500, 1, 0, 0)
        assert ch.waveform[0] == '"RAMP'
        ch.noise = (2, 0)
        assert ch.waveform == ['"NOISE', "DEF", 2.0, 0.0, 'DEF"']
        ch.dc = 1
        assert ch.waveform == ['"DC', "DEF", "DEF", '1.000000E+00"']
        ch.sync_enabled = False
        assert ch.sync_enabled is False
        ch.output_enabled = True
        assert ch.output_enabled is True
        dg.channel_2.output_enabled = False
        assert dg.channel_2.output_enabled is False
        ch.output_enabled = False
        assert ch.output_enabled is False
        assert dg.status == "0"
        assert dg.check_errors() == []
        ch.sine = (500, 1, 0, 0)
        ch.frequency = 1e9                 # out of range: refused, and pymeasure sees it
        assert ch.frequency == 500.0
        assert [int(e[0]) for e in dg.check_errors()] == [-222]
    finally:
        dg.channel_1.output_enabled = False
        dg.adapter.close()


# ------------------------------------------------------------------ running_emulator


def _port_of(resource: str) -> int:
    return int(resource.split("::")[2])


def _refuses(port: int, within_s: float = 5.0) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
        except OSError:
            return True
        time.sleep(0.05)
    return False


HELPER_USER = textwrap.dedent("""
    import signal, sys, time
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from hardware.emulator import running_emulator
    import pyvisa
    with running_emulator() as name:
        res = pyvisa.ResourceManager("@py").open_resource(
            name, read_termination="\\n", write_termination="\\n", timeout=2000)
        print(name, res.query("*IDN?").split(",")[1], flush=True)
        res.close()
        if sys.argv[1] == "hang":
            time.sleep(60)
    print("left", flush=True)
""")


def test_running_emulator_with_sigint_ignored_stops_its_process():
    done = subprocess.run([sys.executable, "-c", HELPER_USER, "exit"], capture_output=True,
                          text=True, timeout=30, check=True)
    first, second = done.stdout.split("\n")[:2]
    name, model = first.split()
    assert model == "DG822" and second == "left"
    assert _refuses(_port_of(name))


def test_the_emulator_does_not_outlive_a_killed_parent():
    parent = subprocess.Popen([sys.executable, "-c", HELPER_USER, "hang"],
                              stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    name = parent.stdout.readline().split()[0]
    parent.kill()                                  # SIGKILL: no finally runs
    parent.wait(timeout=10)
    parent.stdout.close()
    assert _refuses(_port_of(name))                # the emulator saw stdin close


def test_running_emulator_reports_a_process_that_fails_to_start():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(RuntimeError, match=r"exited with code 2.*stderr.*error"), \
                running_emulator(port=port):
            pass


def test_running_emulator_times_out_and_kills_a_silent_process(monkeypatch, tmp_path):
    pid_file = tmp_path / "pid"
    silent = f"import os, time; open({str(pid_file)!r}, 'w').write(str(os.getpid())); " \
             "time.sleep(60)"
    monkeypatch.setattr(emulator, "_emulator_command",
                        lambda port: [sys.executable, "-c", silent])
    start = time.monotonic()
    with pytest.raises(RuntimeError, match="no resource name within 1 s"), \
            running_emulator(start_timeout_s=1.0):
        pass
    assert time.monotonic() - start < 5.0
    pid = int(pid_file.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
