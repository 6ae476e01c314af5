"""Tests of hardware.generator: exact protocol replay, the pyvisa-sim DG822, safety."""

from __future__ import annotations

import pytest
from pyvisa import constants, errors

from hardware.generator import DG822, SIM_RESOURCE, GeneratorConfig, sim_backend
from hardware.generator_session import GeneratorError, GeneratorTimeout

IDN = "Rigol Technologies,DG822,DG8A000000001,00.02.05.00.00"
OK = '0,"No error"'
CONFIG = GeneratorConfig(frequencies_hz=(12.0, 30.0, 58.5), amplitude_vpp=4.0,
                         offset_v=0.5, limit_v=3.0)


class ScriptedResource:
    """Replays an exact transcript of bytes: [(bytes sent, bytes answered | None)]."""

    def __init__(self, script):
        self.script = list(script)
        self.timeout = None
        self.read_termination = None
        self.write_termination = None
        self.closed = False
        self.sent: list[bytes] = []

    def _take(self, message: str, is_query: bool):
        data = (message + self.write_termination).encode("ascii")
        self.sent.append(data)
        assert self.script, f"unexpected extra message {data!r}"
        expected, reply = self.script.pop(0)
        assert data == expected, f"sent {data!r}, expected {expected!r}"
        assert (reply is not None) == is_query, f"{data!r}: query/write mismatch"
        return reply

    def write(self, message: str) -> int:
        self._take(message, False)
        return len(message)

    def query(self, message: str) -> str:
        reply = self._take(message, True)
        if isinstance(reply, BaseException):
            raise reply
        assert reply.endswith(self.read_termination.encode())
        return reply.decode("ascii")[: -len(self.read_termination)]

    def clear(self) -> None:
        self.sent.append(b"<device clear>")
        expected, _ = self.script.pop(0)
        assert expected == b"<device clear>", f"device clear, expected {expected!r}"

    def close(self) -> None:
        self.closed = True


class ScriptedManager:
    def __init__(self, resource):
        self.resource = resource
        self.opened: list[str] = []

    def open_resource(self, name, **kwargs):
        self.opened.append(name)
        return self.resource


def w(cmd):
    return (cmd.encode() + b"\n", None)


def q(cmd, reply):
    return (cmd.encode() + b"\n",
            reply if isinstance(reply, BaseException) else reply.encode() + b"\n")


def setting(cmd, value, readback):
    return [w(f"{cmd} {value}"), q(":SYST:ERR?", OK), q(f"{cmd}?", readback)]


CONNECT = [
    q("*IDN?", IDN),
    w("*RST"), q("*OPC?", "1"), w("*CLS"), q(":SYST:ERR?", OK),
    *setting(":OUTP1", "OFF", "OFF"),
    w(":OUTP1:LOAD INF"), q(":SYST:ERR?", OK), q(":OUTP1:LOAD?", "9.900000E+37"),
    # limit OFF, then the waveform, then the limit (its range depends on the levels)
    *setting(":OUTP1:VOLL", "OFF", "OFF"),
    *setting(":SOUR1:FUNC", "SIN", "SIN"),
    *setting(":SOUR1:FREQ", "12.000000", "1.200000E+01"),
    *setting(":SOUR1:VOLT:OFFS", "0.000000", "0.000000E+00"),
    *setting(":SOUR1:VOLT", "4.000000", "4.000000E+00"),
    *setting(":SOUR1:VOLT:OFFS", "0.500000", "5.000000E-01"),
    *setting(":OUTP1:VOLL:HIGH", "10.000000", "1.000000E+01"),
    *setting(":OUTP1:VOLL:LOW", "-10.000000", "-1.000000E+01"),
    *setting(":OUTP1:VOLL:HIGH", "3.000000", "3.000000E+00"),
    *setting(":OUTP1:VOLL:LOW", "-3.000000", "-3.000000E+00"),
    *setting(":OUTP1:VOLL", "ON", "ON"),
]
SHUTDOWN = [w(":OUTP1 OFF"), q(":OUTP1?", "OFF")]


def _driver(script):
    res = ScriptedResource(script)
    return DG822(CONFIG, "USB0::FAKE::INSTR", resource_manager=ScriptedManager(res)), res


def test_exact_protocol_of_a_full_session():
    script = [
        *CONNECT,
        q(":OUTP1:LOAD?", "9.900000E+37"), *setting(":OUTP1", "ON", "ON"),
        *setting(":SOUR1:FREQ", "58.500000", "5.850000E+01"),
        *SHUTDOWN,
    ]
    gen, res = _driver(script)
    assert res.sent == []  # the constructor sends nothing
    with gen:
        assert res.timeout == 2000 and res.write_termination == "\n"
        gen.enable_output()
        gen.set_frequency(58.5)
        assert gen.frequency_hz == 58.5
    assert res.script == [] and res.closed
    gen.shutdown()  # idempotent: nothing more is sent
    assert res.script == []


def test_wrong_model_is_refused_before_anything_is_sent():
    gen, res = _driver([q("*IDN?", "Rigol Technologies,DG1062Z,DG1ZA0000,00.01")])
    with pytest.raises(GeneratorError, match="not a RIGOL DG822"):
        gen.connect()
    assert res.closed and res.script == []


def test_load_not_high_z_aborts_setup_and_turns_off():
    script = [*CONNECT[:10], q(":OUTP1:LOAD?", "5.000000E+01"), *SHUTDOWN]
    gen, res = _driver(script)
    with pytest.raises(GeneratorError, match="high impedance"):
        gen.connect()
    assert res.script == [] and res.closed and not gen.connected


def test_error_queue_after_a_setting_raises_and_shutdown_still_turns_off():
    script = [*CONNECT, w(":SOUR1:FREQ 30.000000"), q(":SYST:ERR?", '-222,"Data out of range"'),
              q(":SYST:ERR?", OK), *SHUTDOWN]
    gen, res = _driver(script)
    gen.connect()
    with pytest.raises(GeneratorError, match="-222"):
        gen.set_frequency(30.0)
    gen.shutdown()
    assert res.script == []


def test_readback_mismatch_raises():
    script = [*CONNECT, *setting(":SOUR1:FREQ", "30.000000", "3.100000E+01"), *SHUTDOWN]
    gen, res = _driver(script)
    gen.connect()
    with pytest.raises(GeneratorError, match="read back"):
        gen.set_frequency(30.0)
    gen.shutdown()
    assert res.script == []


def test_timeout_is_reported_and_shutdown_never_raises():
    tmo = errors.VisaIOError(constants.StatusCode.error_timeout)
    script = [*CONNECT, w(":SOUR1:FREQ 30.000000"), q(":SYST:ERR?", tmo),
              w(":OUTP1 OFF"), q(":OUTP1?", tmo)]
    gen, res = _driver(script)
    gen.connect()
    with pytest.raises(GeneratorTimeout):
        gen.set_frequency(30.0)
    gen.shutdown()  # cannot confirm OFF: logs, closes, does not raise
    assert res.closed and res.script == []


def test_interrupted_query_is_resynchronised_before_shutdown():
    # Ctrl-C between a query's write and read leaves its reply in the instrument;
    # the driver clears the device before confirming the output OFF.
    script = [*CONNECT, w(":SOUR1:FREQ 30.000000"), q(":SYST:ERR?", KeyboardInterrupt()),
              (b"<device clear>", None), *SHUTDOWN]
    gen, res = _driver(script)
    gen.connect()
    with pytest.raises(KeyboardInterrupt):
        gen.set_frequency(30.0)
    gen.shutdown()
    assert res.script == [] and gen.confirmed_off


def test_disallowed_frequency_sends_nothing():
    gen, res = _driver(list(CONNECT))
    gen.connect()
    for bad in (13.0, 0.0, float("nan"), 1e9):
        with pytest.raises(ValueError):
            gen.set_frequency(bad)
    assert res.script == []


def test_enable_refused_unless_set_up():
    gen, _ = _driver([])
    with pytest.raises(GeneratorError, match="not set up"):
        gen.enable_output()


def test_config_validators():
    with pytest.raises(ValueError, match="exceeds"):
        GeneratorConfig((10.0,), amplitude_vpp=8.0, limit_v=3.0)
    with pytest.raises(ValueError):
        GeneratorConfig(())
    with pytest.raises(ValueError):
        GeneratorConfig((float("inf"),))
    with pytest.raises(ValueError, match="µHz"):
        GeneratorConfig((10.0000001,))
    with pytest.raises(ValueError):
        GeneratorConfig((10.0,), limit_v=20.0)
    with pytest.raises(TypeError):
        DG822({"frequencies_hz": [1.0]})  # type: ignore[arg-type]


# ---------------------------------------------------------------- pyvisa-sim instrument


def test_sim_instrument_keeps_state_and_reports_errors():
    import pyvisa

    with DG822(CONFIG) as gen:
        probe = pyvisa.ResourceManager(sim_backend()).open_resource(
            SIM_RESOURCE, read_termination="\n", write_termination="\n")
        assert probe.query(":OUTP1:LOAD?") == "INF"
        assert probe.query(":OUTP1?") == "OFF"
        gen.enable_output()
        assert gen.output_enabled() and probe.query(":OUTP1?") == "ON"
        gen.set_frequency(30.0)
        assert float(probe.query(":SOUR1:FREQ?")) == 30.0
        assert float(probe.query(":SOUR1:VOLT?")) == 4.0
        probe.write(":SOUR1:FREQ 99999999.000000")  # out of the instrument's range
        assert gen.errors() != []
        assert gen.errors() == []
    assert probe.query(":OUTP1?") == "OFF"
    probe.close()


def test_sim_refuses_enable_after_failed_connect():
    bad = DG822(CONFIG, "USB0::0x1AB1::0x0643::NOPE::INSTR")
    with pytest.raises(GeneratorError, match="not a RIGOL"):
        bad.connect()
    with pytest.raises(GeneratorError):
        bad.enable_output()
    bad.shutdown()


def test_the_voltage_limit_spans_the_high_z_range_and_no_more():
    assert GeneratorConfig((10.0,), amplitude_vpp=0.2, limit_v=0.5).limit_v == 0.5
    assert GeneratorConfig((10.0,), amplitude_vpp=2.0, limit_v=10.0).limit_v == 10.0
    for bad in (0.0, -1.0, 10.5):
        with pytest.raises(ValueError, match="limit_v"):
            GeneratorConfig((10.0,), amplitude_vpp=0.2, limit_v=bad)


def test_an_idn_of_make_and_model_alone_is_enough_and_the_make_alone_is_not():
    gen, res = _driver([q("*IDN?", "Rigol Technologies,DG822"), *CONNECT[1:], *SHUTDOWN])
    with gen:
        assert gen.connected and gen.idn == "Rigol Technologies,DG822"
    assert res.script == []
    gen, res = _driver([q("*IDN?", "Rigol Technologies")])
    with pytest.raises(GeneratorError, match="not a RIGOL DG822"):
        gen.connect()
    assert res.closed and res.script == [] and not gen.connected


def test_a_frequency_of_zero_is_refused():
    for bad in (0.0, -1.0, 25e6 + 1.0):
        with pytest.raises(ValueError, match="frequencies_hz"):
            GeneratorConfig((10.0, bad))
    assert GeneratorConfig((1e-6, 25e6)).frequencies_hz == (1e-6, 25e6)


def test_device_specific_errors_with_a_positive_code_are_reported():
    script = [*CONNECT, q(":SYST:ERR?", '+5,"Device specific"'),
              q(":SYST:ERR?", '-113,"Undefined header"'), q(":SYST:ERR?", OK), *SHUTDOWN]
    gen, res = _driver(script)
    with gen:
        assert gen.errors() == ['+5,"Device specific"', '-113,"Undefined header"']
    assert res.script == []


def test_the_default_drive_is_2_vpp_without_offset_within_5_v():
    assert GeneratorConfig((10.0,)).to_dict() == {
        "frequencies_hz": [10.0], "amplitude_vpp": 2.0, "offset_v": 0.0, "limit_v": 5.0,
        "timeout_s": 2.0}


def test_an_instrument_of_another_make_is_refused_and_counts_as_never_driven():
    for make in ("Agilent Technologies", "Siglent Technologies"):
        gen, res = _driver([q("*IDN?", f"{make},DG822,X,1")])
        with pytest.raises(GeneratorError, match="not a RIGOL DG822"):
            gen.connect()
        assert res.closed and res.script == [] and not gen.connected
        assert gen.confirmed_off  # nothing was sent to it, so nothing was driven


def test_emergency_off_does_not_claim_off_while_the_port_stays_busy():
    import threading

    gen, res = _driver([*CONNECT, q(":OUTP1?", "ON"), *SHUTDOWN])
    gen.connect()
    entered, release = threading.Event(), threading.Event()
    scripted = res.query

    def hung(message):
        entered.set()
        release.wait(10.0)
        return scripted(message)

    res.query = hung
    busy = threading.Thread(target=gen.output_enabled)
    busy.start()
    try:
        assert entered.wait(5.0)
        assert gen.emergency_off() is False  # the port is held: the state is unknown
    finally:
        release.set()
        busy.join(10.0)
        res.query = scripted
    with pytest.raises(GeneratorError, match="not set up"):
        gen.enable_output()
    gen.shutdown()
    assert gen.confirmed_off and res.script == []


def test_shutdown_does_not_confirm_off_when_the_output_reads_otherwise():
    for reply in ("ON", "1", "??"):
        unconfirmed = [w(":OUTP1 OFF"), q(":OUTP1?", reply)]
        res = ScriptedResource([*CONNECT, *unconfirmed * 3])  # three attempts
        manager = ScriptedManager(res)
        gen = DG822(CONFIG, "USB0::FAKE::INSTR", resource_manager=manager)
        gen.connect()
        gen.shutdown()  # never raises
        assert gen.confirmed_off is False, reply
        assert res.script == [] and res.closed
        assert len(manager.opened) == 3  # connect, then a reconnect before each retry


def test_emergency_off_sends_off_and_reads_it_back():
    gen, res = _driver([*CONNECT, w(":OUTP1 OFF"), q(":OUTP1?", "OFF"), *SHUTDOWN])
    gen.connect()
    assert gen.emergency_off() is True
    assert res.sent[-2:] == [b":OUTP1 OFF\n", b":OUTP1?\n"]
    with pytest.raises(GeneratorError, match="not set up"):
        gen.enable_output()
    gen.shutdown()
    assert res.script == []


def test_a_load_at_the_high_z_threshold_counts_as_high_z():
    replies = [("9.000000E+37", True), ("9.900000E+37", True), ("8.999999E+37", False),
               ("INF", True), ("5.000000E+01", False)]
    gen, res = _driver([*CONNECT, *(q(":OUTP1:LOAD?", r) for r, _ in replies), *SHUTDOWN])
    with gen:
        assert [gen.load_is_high_z() for _ in replies] == [high for _, high in replies]
    assert res.script == []


def test_a_sine_whose_peak_exceeds_the_limit_is_refused():
    with pytest.raises(ValueError, match="exceeds"):
        GeneratorConfig((10.0,), amplitude_vpp=2.5, limit_v=1.0)  # peak 1.25 V
    with pytest.raises(ValueError, match="exceeds"):
        GeneratorConfig((10.0,), amplitude_vpp=2.0, offset_v=-0.5, limit_v=1.25)
    assert GeneratorConfig((10.0,), amplitude_vpp=2.0, offset_v=-0.5, limit_v=1.5).limit_v == 1.5


def test_a_port_that_cannot_be_opened_is_a_generator_error():
    class Refusing:
        def open_resource(self, name, **kwargs):
            raise errors.VisaIOError(constants.StatusCode.error_resource_not_found)

    gen = DG822(CONFIG, "USB0::FAKE::INSTR", resource_manager=Refusing())
    with pytest.raises(GeneratorError, match="cannot open 'USB0::FAKE::INSTR'"):
        gen.connect()
    assert not gen.connected and gen.confirmed_off


def test_a_shutdown_confirmed_at_once_does_not_reconnect():
    res = ScriptedResource([*CONNECT, *SHUTDOWN])
    manager = ScriptedManager(res)
    with DG822(CONFIG, "USB0::FAKE::INSTR", resource_manager=manager) as gen:
        pass
    assert gen.confirmed_off and manager.opened == ["USB0::FAKE::INSTR"]


def test_frequencies_finer_than_a_microhertz_are_refused_whichever_way_they_round():
    for bad in (10.0000001, 10.0000009):
        with pytest.raises(ValueError, match="µHz"):
            GeneratorConfig((bad,))
    assert GeneratorConfig((10.000001,)).frequencies_hz == (10.000001,)


def test_a_reconnect_that_fails_is_retried_and_never_raises():
    # attempt 1: OFF not read back; attempt 2: the port cannot be reopened (any exception);
    # attempt 3: reopened, OFF confirmed.
    res = ScriptedResource([*CONNECT, w(":OUTP1 OFF"), q(":OUTP1?", "ON"), *SHUTDOWN])

    class FlakyManager(ScriptedManager):
        def open_resource(self, name, **kwargs):
            self.opened.append(name)
            if len(self.opened) == 2:
                raise RuntimeError("USB re-enumeration")
            return self.resource

    manager = FlakyManager(res)
    gen = DG822(CONFIG, "USB0::FAKE::INSTR", resource_manager=manager)
    gen.connect()
    gen.shutdown()
    assert gen.confirmed_off and res.script == [] and len(manager.opened) == 3
    assert res.timeout == round(CONFIG.timeout_s * 1000)  # the reopened port's, ms


def test_an_error_queue_answer_that_is_not_a_number_is_a_generator_error():
    gen, res = _driver([*CONNECT, q(":SYST:ERR?", "garbled"), *SHUTDOWN])
    with gen, pytest.raises(GeneratorError, match=r":SYST:ERR\? answered 'garbled'"):
        gen.errors()
    assert res.script == [] and gen.confirmed_off


def test_a_read_back_that_is_not_a_number_is_a_generator_error():
    script = [*CONNECT, *setting(":SOUR1:FREQ", "30.000000", "thirty"), *SHUTDOWN]
    gen, res = _driver(script)
    gen.connect()
    with pytest.raises(GeneratorError, match=r":SOUR1:FREQ\?: cannot parse .*'thirty'"):
        gen.set_frequency(30.0)
    gen.shutdown()
    assert res.script == [] and gen.confirmed_off


def test_a_port_that_fails_to_close_is_logged_and_the_shutdown_still_ends(caplog):
    gen, res = _driver([*CONNECT, *SHUTDOWN])

    def broken_close() -> None:
        raise OSError("USB cable pulled")

    res.close = broken_close
    gen.connect()
    with caplog.at_level("WARNING", logger="hardware.generator"):
        gen.shutdown()  # never raises
    assert gen.confirmed_off and res.script == []
    assert any("closing the port failed: USB cable pulled" in r.getMessage()
               for r in caplog.records)


def test_an_error_queue_that_never_empties_is_reported_with_its_first_three_errors():
    from hardware.generator import _MAX_ERRORS

    stuck = [q(":SYST:ERR?", f'-{300 + i},"Device error {i}"') for i in range(_MAX_ERRORS)]
    gen, res = _driver([*CONNECT, *stuck, *SHUTDOWN])
    first_three = [f'-{300 + i},"Device error {i}"' for i in range(3)]
    with gen, pytest.raises(GeneratorError) as refused:
        gen.errors()
    assert str(refused.value) == f"error queue does not empty: {first_three}"
    assert res.script == [] and gen.confirmed_off


def test_a_validated_configuration_cannot_be_changed_afterwards():
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        CONFIG.limit_v = 20.0  # type: ignore[misc]
    assert CONFIG.limit_v == 3.0


@pytest.mark.parametrize("readback", ["OFF", "0"])
def test_an_output_that_reads_back_off_after_on_is_a_generator_error(readback):
    script = [*CONNECT, q(":OUTP1:LOAD?", "9.900000E+37"), *setting(":OUTP1", "ON", readback),
              *SHUTDOWN]
    gen, res = _driver(script)
    with gen, pytest.raises(GeneratorError, match=f":OUTP1 read back '{readback}'"):
        gen.enable_output()
    assert res.script == [] and gen.confirmed_off
