"""Tests of hardware.dg822_model: the SCPI interpreter and the channel rules, no I/O.

They call :meth:`DG822Model.execute` directly; the TCP process is tested in
``test_emulator.py``.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.dg822_model import IDN, DG822Model
from hardware.scpi import ScpiError

OK = '0,"No error"'


def errors(model: DG822Model) -> list[str]:
    """Drain the model's error queue."""
    found = []
    while (entry := model.execute(":SYST:ERR?")) != OK:
        assert entry is not None
        found.append(entry)
    return found


def codes(model: DG822Model) -> list[int]:
    return [int(e.split(",", 1)[0]) for e in errors(model)]


def number(model: DG822Model, query: str) -> float:
    reply = model.execute(query)
    assert reply is not None
    return float(reply)


@pytest.fixture
def model() -> DG822Model:
    return DG822Model()


@settings(max_examples=40)
@given(source=st.sampled_from(["", ":SOUR", ":SOURCE", ":SOUR1", ":SOURce1", "SOUR1"]),
       node=st.sampled_from(["FREQ", "FREQUENCY", "FREQ:FIX", "FREQuency:FIXed"]),
       case=st.sampled_from([str.upper, str.lower, str.swapcase, lambda s: s]),
       hz=st.integers(1, 25_000_000))
def test_short_long_case_and_optional_nodes_name_one_setting(source, node, case, hz):
    model = DG822Model()
    header = f"{source}:{node}" if source else node
    model.execute(case(f"{header} {hz}"))
    assert errors(model) == []
    assert number(model, case(f"{header}?")) == pytest.approx(hz, rel=1e-6)
    assert number(model, ":SOURce1:FREQuency?") == pytest.approx(hz, rel=1e-6)


@pytest.mark.parametrize(("command", "query", "reply"), [
    (":OUTP1 ON", ":OUTPut1:STATe?", "ON"),
    ("outp1:stat on", ":OUTP1?", "ON"),
    (":OUTPut ON", "OUTP1?", "ON"),          # [<n>] omitted: channel 1
    (":OUTP2 ON", ":OUTP1?", "OFF"),          # channel 2 is separate
    (":OUTP2 ON", ":OUTPut2:STATe?", "ON"),
    (":OUTP1:VOLLimit:STATe ON", ":OUTP1:VOLL?", "ON"),
    (":VOLT:UNIT VRMS", ":SOUR1:VOLT:UNIT?", "VRMS"),
    (":SOUR1:FUNC SQUare", ":SOURce1:FUNCtion:SHAPe?", "SQU"),
    (":SOUR1:FUNCtion:SHAPe pulse", "FUNC?", "PULSE"),
])
def test_headers_in_any_form(model, command, query, reply):
    model.execute(command)
    assert model.execute(query) == reply
    assert errors(model) == []


def test_system_error_forms_and_empty_queue(model):
    for query in (":SYST:ERR?", "SYST:ERR?", ":SYSTem:ERRor:NEXT?", "syst:err:next?"):
        assert model.execute(query) == OK


def test_relative_path_after_semicolon_and_fallback_to_the_root(model):
    model.execute(":OUTP1:LOAD INF;:SOUR1:VOLT 2;VOLT:OFFS 0.5")  # VOLT:OFFS under :SOUR1
    assert model.execute(":SOUR1:VOLT?;VOLT:OFFS?") == "2.000000E+00;5.000000E-01"
    assert model.execute(":SOUR1:FREQ 10;SYST:ERR?") == OK  # not under :SOUR1: from the root
    assert model.execute("*IDN?;:OUTP1?;*OPC?") == f"{IDN};OFF;1"


# ------------------------------------------------------------------ parameters


@pytest.mark.parametrize(("word", "state"), [
    ("ON", "ON"), ("on", "ON"), ("1", "ON"), ("OFF", "OFF"), ("off", "OFF"), ("0", "OFF")])
def test_booleans(model, word, state):
    model.execute(f":OUTP1 {word}")
    assert model.execute(":OUTP1?") == state and errors(model) == []


@pytest.mark.parametrize("word", ["2", "YES", "TRUE", "O", ""])
def test_bad_boolean_is_refused_and_changes_nothing(model, word):
    model.execute(":OUTP1 ON")
    model.execute(f":OUTP1 {word}".strip())
    assert model.execute(":OUTP1?") == "ON"
    assert codes(model) == [-109 if not word else -224]


@given(hz=st.floats(1e-6, 25e6, allow_nan=False, allow_infinity=False),
       form=st.sampled_from(["{:.6f}", "{:E}", "{:+.6E}", "{:.9e}", "{!r}"]))
def test_any_scpi_number_form(hz, form):
    model = DG822Model()
    text = form.format(hz)
    model.execute(f":SOUR1:FREQ {text}")
    assert errors(model) == []
    assert number(model, ":SOUR1:FREQ?") == pytest.approx(float(text), rel=1e-6, abs=1e-12)


@pytest.mark.parametrize(("command", "query", "value"), [
    (":SOUR1:FREQ 30", ":SOUR1:FREQ?", 30.0),
    (":SOUR1:FREQ 3.0E+01", ":SOUR1:FREQ?", 30.0),
    (":SOUR1:FREQ +3.000000E+01", ":SOUR1:FREQ?", 30.0),
    (":SOUR1:FREQ 30Hz", ":SOUR1:FREQ?", 30.0),
    (":SOUR1:FREQ 2.5 kHz", ":SOUR1:FREQ?", 2500.0),
    (":SOUR1:FREQ 2 MHz", ":SOUR1:FREQ?", 2e6),        # SCPI: MHZ is mega
    (":SOUR1:VOLT 500 mVpp", ":SOUR1:VOLT?", 0.5),
    (":SOUR1:VOLT 2Vpp", ":SOUR1:VOLT?", 2.0),
    (":SOUR1:VOLT 2 V", ":SOUR1:VOLT?", 2.0),
    (":SOUR1:VOLT:OFFS -250mV", ":SOUR1:VOLT:OFFS?", -0.25),
    (":SOUR1:VOLT MIN", ":SOUR1:VOLT?", 1e-3),          # into the default 50 Ω
    (":SOUR1:VOLT MAXimum", ":SOUR1:VOLT?", 10.0),
    (":OUTP1:LOAD 1 kOHM", ":OUTP1:LOAD?", 1000.0),
    (":OUTP1:LOAD MIN", ":OUTP1:LOAD?", 1.0),
    (":OUTP1:LOAD INFinity", ":OUTP1:LOAD?", 9.9e37),
    (":OUTP1:LOAD inf", ":OUTP1:IMP?", 9.9e37),
    (":OUTP1:IMP INF", ":OUTP1:LOAD?", 9.9e37),
    (":OUTP1:LOAD 9.9E+37", ":OUTP1:LOAD?", 9.9e37),
    (":SOUR1:PHAS 90", ":SOUR1:PHAS?", 90.0),
])
def test_numbers_units_and_keywords(model, command, query, value):
    model.execute(command)
    assert errors(model) == []
    assert number(model, query) == pytest.approx(value, rel=1e-6)


def test_min_max_queries(model):
    assert number(model, ":SOUR1:FREQ? MAX") == 25e6
    assert number(model, ":SOUR1:FREQ? MIN") == 1e-6
    assert number(model, ":SOUR1:VOLT? MAX") == 10.0
    assert number(model, ":OUTP1:LOAD? MAX") == 10e3
    model.execute(":SOUR1:FUNC RAMP")
    assert number(model, ":SOUR1:FREQ? MAX") == 500e3


def test_high_z_load_reads_as_the_real_unit(model):
    model.execute(":OUTP1:LOAD INF")
    assert model.execute(":OUTP1:LOAD?") == "9.900000E+37"
    assert model.execute(":OUTP1:IMP?") == "9.900000E+37"


@pytest.mark.parametrize(("command", "code"), [
    (":SOUR1:FRQ 10", -113),          # unknown header
    (":SOUR1:FREQU 10", -113),        # neither short nor long form
    (":OUTP3 ON", -114),              # no channel 3
    (":SOUR1:FREQ", -109),            # missing parameter
    (":SOUR1:FREQ 10,20", -108),      # one too many
    (":SOUR1:FREQ ten", -224),
    (":SOUR1:FREQ 10 V", -131),       # wrong unit
    (":SOUR1:FREQ 1e3x", -131),
    (":SOUR1:FREQ 30 MHz", -222),     # above 25 MHz
    (":SOUR1:FREQ 0", -222),
    (":SOUR1:FREQ INF", -224),
    (":SOUR1:FUNC TRIANGLE", -224),
    (":OUTP1:LOAD 0.5", -222),
    (":OUTP1:LOAD 20000", -222),
    (":SOUR1:VOLT 10.5", -222),       # above 10 Vpp into 50 Ω
    (":SOUR1:VOLT 0.0005", -222),     # below 1 mVpp into 50 Ω
    (":SOUR1:VOLT:OFFS 3", -222),     # 3 V + 2.5 V > 5 V into 50 Ω
    ("*BOGUS", -113),
    ("*IDN? 1", -108),
    (":SYST:ERR 1", -113),            # a query only
])
def test_errors_are_queued_and_change_nothing(model, command, code):
    before = model.execute(":SOUR1:APPL?;:OUTP1:LOAD?;:OUTP1?")
    model.execute(command)
    assert codes(model) == [code]
    assert model.execute(":SOUR1:APPL?;:OUTP1:LOAD?;:OUTP1?") == before


def test_every_query_is_answered(model):
    assert model.execute(":SOUR1:FRQ?") == ""              # error queued, empty reply
    assert model.execute(":SOUR1:FRQ?;*IDN?") == IDN       # the failing one is left out
    assert model.execute(":SOUR1:FREQ 10") is None         # no query, no reply
    assert codes(model) == [-113, -113]


# ------------------------------------------------------------------ *RST and status


def test_rst_restores_the_defaults_and_switches_the_output_off(model):
    model.execute(":OUTP1:LOAD INF;:SOUR1:APPL:SQU 20,3,1,45;:OUTP1:VOLL:HIGH 4;"
                  ":OUTP1:VOLL ON;:OUTP1 ON;:OUTP2 ON;:BOGUS")
    assert model.execute(":OUTP1?;:OUTP2?;:OUTP1:VOLL?") == "ON;ON;ON"
    model.execute("*RST")
    for n in (1, 2):
        assert model.execute(f":OUTP{n}?;:OUTP{n}:VOLL?;:SOUR{n}:FUNC?") == "OFF;OFF;SIN"
        assert number(model, f":SOUR{n}:FREQ?") == 1e3
        assert number(model, f":SOUR{n}:VOLT?") == 5.0
        assert number(model, f":SOUR{n}:VOLT:OFFS?") == 0.0
        assert number(model, f":OUTP{n}:LOAD?") == 50.0
    assert codes(model) == [-113]  # *RST keeps the error queue; *CLS empties it
    model.execute(":BOGUS;*CLS")
    assert errors(model) == []


def test_status_registers(model):
    assert model.execute("*STB?;*ESR?") == "0;0"
    model.execute(":BOGUS")
    assert int(model.execute("*STB?") or "0") & 4    # error queue not empty
    assert int(model.execute("*ESR?") or "0") & 32   # command error
    assert model.execute("*ESR?") == "0"             # read clears it
    model.execute(":SOUR1:FREQ 1e9")
    assert int(model.execute("*ESR?") or "0") & 16   # execution error
    model.execute("*CLS;*OPC")
    assert model.execute("*ESR?;*STB?;*OPC?") == "1;0;1"


# ------------------------------------------------------------------ error queue


def test_error_queue_is_fifo(model):
    for header in ("A", "B", "C"):
        model.execute(f":NOPE{header}")
    assert [e.split("; ")[1].rstrip('"') for e in errors(model)] == [":NOPEA", ":NOPEB",
                                                                      ":NOPEC"]


@given(count=st.integers(0, 60), size=st.integers(2, 25))
def test_error_queue_is_bounded_and_overflow_is_reported_last(count, size):
    model = DG822Model(queue_size=size)
    for i in range(count):
        model.execute(f":NOPE{i}")
    found = errors(model)
    assert len(found) == min(count, size)
    if count > size:
        assert found[-1] == '-350,"Queue overflow"'
        assert [e.split("; ")[1].rstrip('"') for e in found[:-1]] == \
            [f":NOPE{i}" for i in range(size - 1)]
    else:
        assert all(e.startswith("-113,") for e in found)
    assert model.execute(":SYST:ERR?") == OK


# ------------------------------------------------------------------ load and levels


def test_load_change_rescales_the_displayed_amplitude(model):
    model.execute(":SOUR1:VOLT 5;:SOUR1:VOLT:OFFS 1")    # into 50 Ω
    model.execute(":OUTP1:LOAD INF")
    assert number(model, ":SOUR1:VOLT?") == 10.0
    assert number(model, ":SOUR1:VOLT:OFFS?") == 2.0
    model.execute(":OUTP1:LOAD 50")
    assert number(model, ":SOUR1:VOLT?") == 5.0
    assert number(model, ":SOUR1:VOLT:OFFS?") == 1.0
    assert errors(model) == []


def test_amplitude_range_depends_on_load_and_frequency(model):
    model.execute(":SOUR1:VOLT 10")
    assert errors(model) == []
    model.execute(":SOUR1:VOLT 10.1")
    assert codes(model) == [-222]
    model.execute(":OUTP1:LOAD INF;:SOUR1:VOLT 20")
    assert errors(model) == [] and number(model, ":SOUR1:VOLT?") == 20.0
    model.execute(":SOUR1:VOLT 0.002")
    assert errors(model) == []
    model.execute(":SOUR1:VOLT 20;:SOUR1:FREQ 20e6")     # 20 Vpp only up to 10 MHz
    assert codes(model) == [-221] and number(model, ":SOUR1:FREQ?") == 1e3


@settings(max_examples=40)
@given(r1=st.one_of(st.just(math.inf), st.floats(1.0, 10e3)),
       r2=st.one_of(st.just(math.inf), st.floats(1.0, 10e3)),
       fraction=st.floats(0.01, 1.0))
def test_load_change_keeps_the_open_circuit_output(r1, r2, fraction):
    def k(r):
        return 1.0 if math.isinf(r) else r / (r + 50.0)

    model = DG822Model()
    model.execute(f":OUTP1:LOAD {'INF' if math.isinf(r1) else repr(r1)}")
    amp = 20.0 * k(r1) * fraction
    model.execute(f":SOUR1:VOLT {amp!r}")
    model.execute(f":OUTP1:LOAD {'INF' if math.isinf(r2) else repr(r2)}")
    assert errors(model) == []
    assert number(model, ":SOUR1:VOLT?") == pytest.approx(amp * k(r2) / k(r1), rel=2e-6)


def test_offset_range_tied_to_amplitude(model):
    model.execute(":OUTP1:LOAD INF;:SOUR1:VOLT 4;:SOUR1:VOLT:OFFS 8")     # 8 + 2 = 10 V
    assert errors(model) == []
    model.execute(":SOUR1:VOLT:OFFS 8.1")
    assert codes(model) == [-222]
    model.execute(":SOUR1:VOLT 5")                                        # 8 + 2.5 > 10 V
    assert codes(model) == [-221] and number(model, ":SOUR1:VOLT?") == 4.0


def test_high_and_low_levels(model):
    model.execute(":OUTP1:LOAD INF;:SOUR1:VOLT:HIGH 3;:SOUR1:VOLT:LOW -1")
    assert errors(model) == []
    assert number(model, ":SOUR1:VOLT?") == 4.0
    assert number(model, ":SOUR1:VOLT:OFFS?") == 1.0
    assert number(model, ":SOUR1:VOLT:HIGH?") == 3.0
    model.execute(":SOUR1:VOLT:LOW 5")
    assert codes(model) == [-221]


def test_apply_sets_everything_at_once_and_reads_back_quoted(model):
    model.execute(":OUTP1:LOAD INF;:SOUR1:APPL:SIN 500,1,0.25,30")
    assert model.execute(":SOUR1:APPL?") == \
        '"SIN,5.000000E+02,1.000000E+00,2.500000E-01,3.000000E+01"'
    model.execute(":SOUR1:APPL:NOIS 2,0")
    assert model.execute(":SOUR1:APPL?") == '"NOISE,DEF,2.000000E+00,0.000000E+00,DEF"'
    model.execute(":SOUR1:APPL:DC 1,1,1.5")
    assert model.execute(":SOUR1:APPL?") == '"DC,DEF,DEF,1.500000E+00"'
    model.execute(":SOUR1:APPL:SIN 500,30,0,0")   # refused as a whole
    assert codes(model) == [-222]
    assert model.execute(":SOUR1:FUNC?;:OUTP1?") == "DC;OFF"  # APPLy does not enable


def test_voltage_unit(model):
    model.execute(":SOUR1:VOLT 2;:SOUR1:VOLT:UNIT VRMS")
    assert number(model, ":SOUR1:VOLT?") == pytest.approx(2.0 / (2 * math.sqrt(2)))
    model.execute(":SOUR1:VOLT 1")                 # now in Vrms
    model.execute(":SOUR1:VOLT:UNIT VPP")
    assert number(model, ":SOUR1:VOLT?") == pytest.approx(2 * math.sqrt(2))
    model.execute(":SOUR1:VOLT:UNIT DBM;:SOUR1:VOLT 10")    # 10 dBm into 50 Ω
    assert number(model, ":SOUR1:VOLT?") == pytest.approx(10.0)
    model.execute(":SOUR1:VOLT:UNIT VPP")
    assert number(model, ":SOUR1:VOLT?") == pytest.approx(math.sqrt(0.5) * 2 * math.sqrt(2))
    assert errors(model) == []


def test_a_huge_dbm_amplitude_is_an_error_not_an_overflow(model):
    model.execute(":SOUR1:VOLT 2;:SOUR1:VOLT:UNIT DBM;:SOUR1:VOLT 1e9")
    assert codes(model) == [-222]
    model.execute(":SOUR1:VOLT:UNIT VPP")
    assert number(model, ":SOUR1:VOLT?") == pytest.approx(2.0)


# ------------------------------------------------------------------ voltage limit


def _limited(model: DG822Model, limit: float = 3.0) -> None:
    model.execute(f":OUTP1:LOAD INF;:SOUR1:VOLT 4;:SOUR1:VOLT:OFFS 0.5;"
                  f":OUTP1:VOLL:HIGH {limit};:OUTP1:VOLL:LOW {-limit};:OUTP1:VOLL ON")
    assert errors(model) == [] and model.execute(":OUTP1:VOLL?") == "ON"


def test_finding_a_3v_limit_refuses_20vpp_and_a_9v_offset(model):
    """The pyvisa-sim file accepted 20 Vpp and a 9 V offset under a ±3 V limit."""
    _limited(model)
    model.execute(":OUTP1 ON")
    model.execute(":SOUR1:VOLT 20")
    model.execute(":SOUR1:VOLT:OFFS 9")
    assert [c in (-221, -222) for c in codes(model)] == [True, True]
    assert number(model, ":SOUR1:VOLT?") == 4.0
    assert number(model, ":SOUR1:VOLT:OFFS?") == 0.5
    model.execute(":SOUR1:VOLT 1;:SOUR1:VOLT:OFFS 9")   # offset alone past the limit
    assert codes(model) == [-221]
    assert number(model, ":SOUR1:VOLT:OFFS?") == 0.5


@pytest.mark.parametrize("command", [
    ":SOUR1:VOLT 6.1",           # 0.5 + 3.05 > 3
    ":SOUR1:VOLT:OFFS -1.01",    # -1.01 - 2 < -3
    ":SOUR1:VOLT:HIGH 3.5",
    ":SOUR1:VOLT:LOW -3.5",
    ":SOUR1:APPL:SIN 100,8,0,0",
    ":SOUR1:APPL:DC 1,1,3.5",
])
def test_limit_refuses_every_way_past_it(model, command):
    _limited(model)
    before = model.execute(":SOUR1:APPL?")
    model.execute(command)
    assert codes(model) == [-221]
    assert model.execute(":SOUR1:APPL?") == before


def test_limit_follows_a_load_change():
    model = DG822Model()
    model.execute(":SOUR1:VOLT 4;:OUTP1:VOLL:HIGH 3;:OUTP1:VOLL:LOW -3;:OUTP1:VOLL ON")  # 50 Ω
    assert errors(model) == []
    model.execute(":OUTP1:LOAD INF")             # would display 8 Vpp: ±4 V past ±3 V
    assert codes(model) == [-221] and number(model, ":OUTP1:LOAD?") == 50.0


def test_limit_range_depends_on_the_present_levels(model):
    """A limit below the present level is refused: why the driver sets the waveform first."""
    model.execute(":OUTP1:LOAD INF")             # after *RST: 10 Vpp, ±5 V
    model.execute(":OUTP1:VOLL:HIGH 3")
    model.execute(":OUTP1:VOLL:LOW -3")
    assert codes(model) == [-222, -222]
    model.execute(":OUTP1:VOLL:HIGH -6")         # not above LOW (-5)
    assert codes(model) == [-222]


def test_enabling_the_limit_outside_it_is_refused(model):
    model.execute(":OUTP1:LOAD INF;:SOUR1:VOLT 2;:OUTP1:VOLL:HIGH 1;:OUTP1:VOLL:LOW -1")
    model.execute(":SOUR1:VOLT 6")               # the limit is OFF: accepted
    assert errors(model) == []
    model.execute(":OUTP1:VOLL ON")
    assert codes(model) == [-221] and model.execute(":OUTP1:VOLL?") == "OFF"


_SETTINGS = st.one_of(
    st.floats(0.0, 25.0).map(lambda v: f":SOUR1:VOLT {v!r}"),
    st.floats(-12.0, 12.0).map(lambda v: f":SOUR1:VOLT:OFFS {v!r}"),
    st.floats(-12.0, 12.0).map(lambda v: f":SOUR1:VOLT:HIGH {v!r}"),
    st.floats(-12.0, 12.0).map(lambda v: f":SOUR1:VOLT:LOW {v!r}"),
    st.sampled_from([":OUTP1:LOAD INF", ":OUTP1:LOAD 50", ":OUTP1:LOAD 1000",
                     ":SOUR1:FUNC DC", ":SOUR1:FUNC SIN", ":OUTP1 ON", ":OUTP1 OFF"]),
)


@settings(max_examples=40)
@given(limit=st.floats(0.5, 10.0), commands=st.lists(_SETTINGS, max_size=12))
def test_with_the_limit_on_the_levels_never_leave_it(limit, commands):
    model = DG822Model()
    model.execute(f":OUTP1:LOAD INF;:SOUR1:VOLT 0.5;:OUTP1:VOLL:HIGH {limit!r};"
                  f":OUTP1:VOLL:LOW {-limit!r};:OUTP1:VOLL ON")
    assert errors(model) == []
    for command in commands:
        model.execute(command)
        ch = model.channel(1)
        assert -limit - 1e-9 <= ch.low_v <= ch.high_v <= limit + 1e-9, command
    assert model.execute(":OUTP1:VOLL?") == "ON"


def test_model_checks_its_arguments():
    with pytest.raises(ValueError, match="queue_size"):
        DG822Model(queue_size=1)
    with pytest.raises(ValueError, match="message"):
        DG822Model().execute(None)  # type: ignore[arg-type]
    assert ScpiError(-222).entry == '-222,"Data out of range"'
