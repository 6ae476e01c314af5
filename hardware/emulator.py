"""A stateful RIGOL DG822 emulator that speaks SCPI on a loopback TCP port.

Every process that connects to the port sees the same instrument, so a test can
switch the output ON in one process and check from another that it reads OFF.
The module has two parts:

* :class:`DG822Model` parses and executes SCPI messages against the state of the
  two channels (pure, no I/O, thread-safe: one lock around each message);
* :class:`EmulatorServer` serves one model to any number of TCP connections
  (newline-terminated messages, several ``;``-separated commands per line; the
  replies of the queries in one message are joined by ``;`` on one line).

Run it as its own process with ``python -m hardware.emulator [--port 0]
[--host 127.0.0.1]``: it prints exactly one line, the VISA resource name
``TCPIP::127.0.0.1::<port>::SOCKET``, and serves until SIGTERM or SIGINT.  From
Python, :func:`running_emulator` starts that process and yields the resource name;
open it with ``pyvisa.ResourceManager("@py")`` and ``read_termination="\\n"``,
``write_termination="\\n"``.

What is emulated (RIGOL DG800 programming guide)
------------------------------------------------
Headers match in short or long form (``:SOUR1:FREQ`` = ``:SOURce1:FREQuency``), in
any case, with or without the leading colon; optional nodes may be left out
(``[:SOURce[<n>]]`` defaults to channel 1, ``:OUTPut1[:STATe]``,
``:SYSTem:ERRor[:NEXT]?``).  A command after a ``;`` without a leading colon is
looked up first under the path of the previous command (SCPI), then from the root.
Booleans are ``ON|OFF|1|0``; numbers take any SCPI numeric form (``30``,
``3.0E+01``, ``+3.000000E+01``) with an optional unit (``Hz``, ``kHz``, ``MHz``
(mega), ``V``, ``mV``, ``Vpp``, ``mVpp``, ``Vrms``, ``dBm``, ``OHM``, ``kOHM``,
``DEG``, ``s``, ``ms``, ``us``, ``ns``), ``MINimum``/``MAXimum`` where the guide
allows them and ``INFinity`` for the output load.

Rules:

* ranges of the DG822 (25 MHz model): sine 1 µHz – 25 MHz, square, pulse,
  harmonic and arbitrary 1 µHz – 10 MHz, ramp 1 µHz – 500 kHz; amplitude
  2 mVpp – 20 Vpp into high Z (1 mVpp – 10 Vpp into 50 Ω), half the maximum above
  10 MHz; the offset keeps ``|offset| + amplitude/2`` within half the maximum
  amplitude (±10 V into high Z, ±5 V into 50 Ω).
* load coupling: the generator is a source behind 50 Ω.  The model keeps the
  open-circuit (EMF) waveform and displays the level at the load,
  ``EMF · R/(R + 50 Ω)`` (``R`` = ∞ for high Z).  Changing the load keeps the
  physical output and rescales the displayed amplitude and offset: 5 Vpp into
  50 Ω reads 10 Vpp after ``:OUTP1:LOAD INF``, and back.  (The DG800 guide says the
  load setting "affects the output amplitude and DC offset" without giving the
  rule; this is the rule of comparable generators, e.g. the 33120A's "the
  displayed amplitude will double".)
* voltage limit: ``:OUTP:VOLL:HIGH`` must be at or above the present high level
  and above ``LOW``; ``:OUTP:VOLL:LOW`` at or below the present low level and
  below ``HIGH`` (the guide: "the range of the limit depends on the current
  amplitude and offset"), else -222.  While the limit is ON, any setting
  (amplitude, offset, high/low level, load, function, APPLy) that would put the
  waveform's extremes outside ``[LOW, HIGH]`` is refused with -221 "Settings
  conflict" and nothing changes; switching the limit ON while the present levels
  are outside it is refused the same way.
* ``*RST``: both channels to sine, 1 kHz, 5 Vpp, 0 V offset, 0°, load 50 Ω,
  output OFF, limit OFF with HIGH +5 V / LOW -5 V, unit Vpp.  The error queue and
  the status registers are kept (``*CLS`` clears them).
* errors: FIFO queue of :data:`ERROR_QUEUE_SIZE` entries; on overflow the newest
  entry becomes -350 "Queue overflow"; ``:SYST:ERR?`` answers ``0,"No error"``
  when empty.  Unknown headers queue -113, a suffix other than 1 or 2 -114,
  missing or extra parameters -109/-108, an unknown keyword or bad boolean -224,
  an unparsable number -121/-131, a value out of range -222.
* every query is answered: a query that fails queues its error and, if the
  message produced no other reply, the emulator sends an empty line so that a
  client never waits for its time-out (a real DG822 sends nothing).
* ``APPLy`` sets function and parameters at once (as ``FUNC`` + ``FREQ`` + ``VOLT``
  + ``OFFS`` + ``PHAS``, checked as a whole) and does not switch the output on;
  ``:APPLy?`` answers the quoted form ``"SIN,1.000000E+03,5.000000E+00,...``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import ipaddress
import logging
import math
import os
import re
import selectors
import signal
import socket
import socketserver
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from hybrid.checks import check_int, check_number, check_text

__all__ = [
    "ERROR_QUEUE_SIZE",
    "IDN",
    "DG822Model",
    "EmulatorServer",
    "ScpiError",
    "main",
    "resource_name",
    "running_emulator",
]

log = logging.getLogger(__name__)

#: ``*IDN?`` answer of the emulated instrument.
IDN = "Rigol Technologies,DG822,DG8A000000001,00.02.05.00.00"

#: Length of the SCPI error queue (the last place holds -350 on overflow).
ERROR_QUEUE_SIZE = 20

#: Source impedance of the generator's outputs, Ω.
SOURCE_OHMS = 50.0

#: The load query answers this for high impedance, as the DG800 does.
HIGH_Z_REPLY = "9.900000E+37"

_MAX_LINE = 65536

ERROR_TEXT = {
    0: "No error",
    -100: "Command error",
    -102: "Syntax error",
    -108: "Parameter not allowed",
    -109: "Missing parameter",
    -113: "Undefined header",
    -114: "Header suffix out of range",
    -121: "Invalid character in number",
    -131: "Invalid suffix",
    -221: "Settings conflict",
    -222: "Data out of range",
    -224: "Illegal parameter value",
    -350: "Queue overflow",
}

# Maximum frequency of each function on the DG822, Hz (None: no frequency).
_MAX_FREQ: dict[str, float | None] = {
    "SIN": 25e6, "SQU": 10e6, "RAMP": 500e3, "PULSE": 10e6, "HARM": 10e6,
    "USER": 10e6, "NOISE": None, "DC": None,
}
# Function keywords of FUNCtion and APPLy, and the code the queries answer.
_FUNCTIONS = {"SINusoid": "SIN", "SQUare": "SQU", "RAMP": "RAMP", "PULSe": "PULSE",
              "NOISe": "NOISE", "USER": "USER", "HARMonic": "HARM", "DC": "DC"}
# Peak-to-peak over RMS of each function, for VOLT:UNIT VRMS|DBM (sine elsewhere).
_CREST = {"SQU": 2.0, "RAMP": 2.0 * math.sqrt(3.0)}
_MIN_FREQ = 1e-6
_MAX_EMF_VPP = 20.0            # open-circuit amplitude range up to 10 MHz
_MIN_EMF_VPP = 2e-3
_HIGH_BAND_HZ = 10e6           # above it, half the amplitude range
_LIMIT_RANGE_V = 10.0          # the voltage limits lie within ±10 V
_LOAD_RANGE = (1.0, 10e3)      # finite loads, Ω
_TOL = 1e-9                    # V, slack of level comparisons (float rounding)

_FREQ_UNITS = {"": 1.0, "HZ": 1.0, "UHZ": 1e-6, "MHZ": 1e6, "KHZ": 1e3}
_VOLT_UNITS = {"": 1.0, "V": 1.0, "MV": 1e-3, "UV": 1e-6}
_OHM_UNITS = {"": 1.0, "OHM": 1.0, "KOHM": 1e3, "MOHM": 1e6}
_DEG_UNITS = {"": 1.0, "DEG": 1.0}
_PCT_UNITS = {"": 1.0, "PCT": 1.0}
_TIME_UNITS = {"": 1.0, "S": 1.0, "MS": 1e-3, "US": 1e-6, "NS": 1e-9}
# Amplitude suffixes: (unit the number is in, or "" for the VOLT:UNIT one; factor).
_AMP_UNITS = {"": ("", 1.0), "V": ("", 1.0), "MV": ("", 1e-3), "VPP": ("VPP", 1.0),
              "MVPP": ("VPP", 1e-3), "VRMS": ("VRMS", 1.0), "MVRMS": ("VRMS", 1e-3),
              "DBM": ("DBM", 1.0)}

_NUMBER = re.compile(r"([+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:E[+-]?\d+)?)\s*([A-Z]*)")


class ScpiError(Exception):
    """A SCPI error: ``code`` and its standard message (the error queue entry)."""

    def __init__(self, code: int, detail: str = "") -> None:
        self.code = code
        self.detail = detail
        super().__init__(self.entry)

    @property
    def entry(self) -> str:
        """The ``:SYST:ERR?`` form, e.g. ``-113,"Undefined header"``."""
        text = ERROR_TEXT.get(self.code, "Error")
        if self.detail:
            text = f"{text}; {self.detail}"
        return f'{self.code},"{text}"'


# ---------------------------------------------------------------------- state


@dataclass(frozen=True)
class ChannelState:
    """The settings of one output channel.

    Levels are kept as the open-circuit (EMF) waveform; the displayed values, at
    the load, are ``EMF · k`` with ``k = R/(R + 50 Ω)`` (1 for high Z).
    """

    function: str = "SIN"
    frequency_hz: float = 1e3
    amplitude_emf_vpp: float = 10.0     # 5 Vpp into the default 50 Ω
    offset_emf_v: float = 0.0
    phase_deg: float = 0.0
    load_ohm: float = 50.0              # math.inf for high impedance
    output_on: bool = False
    limit_on: bool = False
    limit_high_v: float = 5.0
    limit_low_v: float = -5.0
    sync_on: bool = True
    duty_cycle_pct: float = 50.0
    pulse_width_s: float = 500e-6
    unit: str = "VPP"

    @property
    def k(self) -> float:
        """Displayed over open-circuit level (voltage divider with the 50 Ω source)."""
        return 1.0 if math.isinf(self.load_ohm) else self.load_ohm / (self.load_ohm + SOURCE_OHMS)

    @property
    def amplitude_vpp(self) -> float:
        """Displayed amplitude at the load, Vpp."""
        return self.amplitude_emf_vpp * self.k

    @property
    def offset_v(self) -> float:
        """Displayed offset at the load, V."""
        return self.offset_emf_v * self.k

    @property
    def high_v(self) -> float:
        """Displayed most positive level at the load, V (the offset for DC)."""
        swing = 0.0 if self.function == "DC" else self.amplitude_vpp / 2.0
        return self.offset_v + swing

    @property
    def low_v(self) -> float:
        """Displayed most negative level at the load, V."""
        swing = 0.0 if self.function == "DC" else self.amplitude_vpp / 2.0
        return self.offset_v - swing

    @property
    def max_emf_vpp(self) -> float:
        """Open-circuit amplitude range at the present frequency, Vpp."""
        high_band = _MAX_FREQ.get(self.function) is not None \
            and self.frequency_hz > _HIGH_BAND_HZ
        return _MAX_EMF_VPP / 2.0 if high_band else _MAX_EMF_VPP


def _amplitude_range(ch: ChannelState) -> tuple[float, float]:
    """Displayed amplitude range, Vpp."""
    return _MIN_EMF_VPP * ch.k, ch.max_emf_vpp * ch.k


def _offset_range(ch: ChannelState) -> tuple[float, float]:
    """Displayed offset range for the present amplitude, V."""
    swing = 0.0 if ch.function == "DC" else ch.amplitude_vpp / 2.0
    top = ch.max_emf_vpp * ch.k / 2.0 - swing
    return -top, top


def _frequency_range(function: str) -> tuple[float, float]:
    top = _MAX_FREQ[function]
    if top is None:
        raise ScpiError(-221, f"no frequency for {function}")
    return _MIN_FREQ, top


# ---------------------------------------------------------------------- parsing


def _short(keyword: str) -> str:
    """Short form of a guide keyword: its leading capitals (``FREQuency`` → ``FREQ``)."""
    match = re.match(r"[A-Z0-9]+", keyword)
    return match.group(0) if match else keyword.upper()


def _keyword_regex(keyword: str) -> str:
    short, long = _short(keyword), keyword.upper()
    return short if short == long else f"(?:{short}|{long})"


def compile_header(spec: str) -> re.Pattern[str]:
    """Regex of a header in guide syntax (``[:SOURce#]:FREQuency[:FIXed]``).

    ``[...]`` is an optional part, ``#`` the channel suffix (group ``n``).  The
    regex matches an upper-case header with its leading colon.
    """
    text = re.sub(r"[A-Za-z]+", lambda m: _keyword_regex(m.group(0)), spec)
    text = text.replace("[", "(?:").replace("]", ")?").replace("#", r"(?P<n>\d+)?")
    return re.compile(f"^{text}$")


def _match_keyword(name: str, value: str, choices: Sequence[str]) -> str:
    """The guide keyword in ``choices`` that ``value`` spells (short or long form)."""
    word = value.strip().upper()
    for choice in choices:
        if word in (_short(choice), choice.upper()):
            return choice
    raise ScpiError(-224, f"{name} {value!r}")


def parse_bool(value: str) -> bool:
    """``ON|1`` → True, ``OFF|0`` → False (any case); else -224."""
    word = value.strip().upper()
    if word in ("ON", "1"):
        return True
    if word in ("OFF", "0"):
        return False
    raise ScpiError(-224, f"boolean {value!r}")


def parse_number(value: str, units: dict[str, float],
                 specials: dict[str, float] | None = None) -> float:
    """A SCPI numeric value in base units.

    Parameters
    ----------
    value : str
        ``30``, ``3.0E+01``, ``+3.000000E+01``, ``30 kHz``, ``MIN``, ``INF``...
    units : dict
        Allowed unit suffixes (upper case, "" for none) and their factors.
    specials : dict, optional
        Allowed keywords in guide form (``MINimum``, ``INFinity``) and their values.
    """
    text = value.strip().upper()
    for keyword, number in (specials or {}).items():
        if text in (_short(keyword), keyword.upper()):
            return number
    match = _NUMBER.fullmatch(text)
    if match is None:
        raise ScpiError(-121 if text[:1].isdigit() or text[:1] in "+-." else -224,
                        f"number {value!r}")
    suffix = match.group(2)
    if suffix not in units:
        raise ScpiError(-131, f"{suffix!r}")
    number = float(match.group(1)) * units[suffix]
    if not math.isfinite(number):
        raise ScpiError(-222, f"{value!r}")
    return number


def _number_reply(x: float) -> str:
    return f"{x:.6E}"


def _split_commands(message: str) -> list[str]:
    """Split a program message at ``;`` outside quoted strings."""
    parts: list[str] = []
    current: list[str] = []
    quote = ""
    for char in message:
        if quote:
            quote = "" if char == quote else quote
        elif char in "\"'":
            quote = char
        elif char == ";":
            parts.append("".join(current))
            current = []
            continue
        current.append(char)
    parts.append("".join(current))
    return [p.strip() for p in parts if p.strip()]


def _split_params(text: str) -> list[str]:
    text = text.strip()
    return [] if not text else [p.strip() for p in text.split(",")]


# ---------------------------------------------------------------------- model


Setter = Callable[[int, list[str]], None]
Getter = Callable[[int, list[str]], str]


@dataclass(frozen=True)
class _Command:
    pattern: re.Pattern[str]
    setter: Setter | None
    getter: Getter | None


class DG822Model:
    """The state of an emulated DG822 and its SCPI interpreter.

    Parameters
    ----------
    queue_size : int, optional
        Length of the error queue (at least 2).

    Notes
    -----
    :meth:`execute` runs one program message under a lock, so that concurrent
    clients see each message applied atomically and in some order.
    """

    CHANNELS = (1, 2)

    def __init__(self, queue_size: int = ERROR_QUEUE_SIZE) -> None:
        self.queue_size = check_int("queue_size", queue_size, 2)
        self._lock = threading.RLock()
        self._errors: deque[str] = deque()
        self._esr = 0
        self._ese = 0
        self._sre = 0
        self._channels: dict[int, ChannelState] = {}
        self._commands = self._command_table()
        self.reset()

    # ----------------------------------------------------------- public API

    def execute(self, message: str) -> str | None:
        """Execute one program message (without its terminator).

        Returns
        -------
        str or None
            The response message (the replies of its queries joined by ``;``; an
            empty string if every query failed), or None when the message held no
            query.
        """
        check_text("message", message, empty=True)
        with self._lock:
            replies: list[str] = []
            asked = False
            path = ""
            for command in _split_commands(message):
                is_query = self._header(command).endswith("?")
                asked = asked or is_query
                try:
                    reply, path = self._execute_one(command, path)
                except ScpiError as exc:
                    self.push_error(exc)
                    continue
                if reply is not None:
                    replies.append(reply)
            return ";".join(replies) if asked else None

    def channel(self, n: int = 1) -> ChannelState:
        """A snapshot of channel ``n``'s settings (for tests and logs)."""
        check_int("n", n, 1, 2)
        with self._lock:
            return self._channels[n]

    def reset(self) -> None:
        """``*RST``: the guide's defaults on both channels, outputs OFF."""
        with self._lock:
            self._channels = {n: ChannelState() for n in self.CHANNELS}

    def push_error(self, error: ScpiError) -> None:
        """Queue an error (FIFO; the newest place becomes -350 when full)."""
        with self._lock:
            self._esr |= _esr_bit(error.code)
            if len(self._errors) < self.queue_size:
                self._errors.append(error.entry)
            else:
                self._errors[-1] = ScpiError(-350).entry
                self._esr |= _esr_bit(-350)

    def pop_error(self) -> str:
        """The oldest queued error, or ``0,"No error"``."""
        with self._lock:
            return self._errors.popleft() if self._errors else ScpiError(0).entry

    # ----------------------------------------------------------- dispatch

    @staticmethod
    def _header(command: str) -> str:
        return command.split(None, 1)[0] if command.split() else ""

    def _execute_one(self, command: str, path: str) -> tuple[str | None, str]:
        parts = command.split(None, 1)
        header = parts[0].upper()
        params = _split_params(parts[1]) if len(parts) > 1 else []
        is_query = header.endswith("?")
        bare = header[:-1] if is_query else header
        if bare.startswith("*"):
            return self._common(bare, is_query, params), path
        candidates = [bare] if bare.startswith(":") else \
            ([f"{path}:{bare}"] if path else []) + [f":{bare}"]
        for candidate in candidates:
            found = self._lookup(candidate)
            if found is None:
                continue
            cmd, n = found
            new_path = candidate.rsplit(":", 1)[0]
            if is_query:
                if cmd.getter is None:
                    raise ScpiError(-113, f"{header} cannot be queried")
                return cmd.getter(n, params), new_path
            if cmd.setter is None:
                raise ScpiError(-113, f"{header} is a query only")
            cmd.setter(n, params)
            return None, new_path
        raise ScpiError(-113, header)

    def _lookup(self, header: str) -> tuple[_Command, int] | None:
        for cmd in self._commands:
            match = cmd.pattern.match(header)
            if match is None:
                continue
            suffix = match.groupdict().get("n")
            n = int(suffix) if suffix else 1
            if n not in self.CHANNELS:
                raise ScpiError(-114, header)
            return cmd, n
        return None

    def _common(self, header: str, is_query: bool, params: list[str]) -> str | None:
        key = header + ("?" if is_query else "")
        if key in ("*ESE", "*SRE"):
            value = int(parse_number(_one(params, key), {"": 1.0}))
            if not 0 <= value <= 255:
                raise ScpiError(-222, key)
            if key == "*ESE":
                self._ese = value
            else:
                self._sre = value
            return None
        if params:
            raise ScpiError(-108, key)
        actions: dict[str, Callable[[], str | None]] = {
            "*IDN?": lambda: IDN,
            "*RST": self._rst,
            "*CLS": self._cls,
            "*OPC": self._opc,
            "*OPC?": lambda: "1",
            "*WAI": lambda: None,
            "*ESR?": self._read_esr,
            "*ESE?": lambda: str(self._ese),
            "*SRE?": lambda: str(self._sre),
            "*STB?": lambda: str(self._stb()),
            "*TST?": lambda: "0",
            "*OPT?": lambda: "0",
        }
        if key not in actions:
            raise ScpiError(-113, key)
        return actions[key]()

    def _rst(self) -> None:
        self.reset()

    def _cls(self) -> None:
        self._errors.clear()
        self._esr = 0

    def _opc(self) -> None:
        self._esr |= 1

    def _read_esr(self) -> str:
        value, self._esr = self._esr, 0
        return str(value)

    def _stb(self) -> int:
        stb = 4 if self._errors else 0
        if self._esr & self._ese:
            stb |= 32
        if stb & self._sre:
            stb |= 64
        return stb

    # ----------------------------------------------------------- state changes

    def _update(self, n: int, **changes: Any) -> None:
        """Apply ``changes`` to channel ``n`` if the result is valid (else raise)."""
        old = self._channels[n]
        new = dataclasses.replace(old, **changes)
        _check_levels(new)
        if new.limit_on and (new.high_v > new.limit_high_v + _TOL
                             or new.low_v < new.limit_low_v - _TOL):
            raise ScpiError(-221, f"levels [{new.low_v:g}, {new.high_v:g}] V outside the "
                                  f"voltage limit [{new.limit_low_v:g}, {new.limit_high_v:g}] V")
        self._channels[n] = new

    def _command_table(self) -> list[_Command]:
        src = "[:SOURce#]"
        volt = f"{src}:VOLTage[:LEVel][:IMMediate]"
        table: list[tuple[str, Setter | None, Getter | None]] = [
            (f"{src}:FREQuency[:FIXed]", self._set_frequency, self._get_frequency),
            (f"{src}:FUNCtion[:SHAPe]", self._set_function, self._get_function),
            (f"{volt}[:AMPLitude]", self._set_amplitude, self._get_amplitude),
            (f"{volt}:OFFSet", self._set_offset, self._get_offset),
            (f"{volt}:HIGH", self._set_high, self._get_high),
            (f"{volt}:LOW", self._set_low, self._get_low),
            (f"{src}:VOLTage:UNIT", self._set_unit, self._get_unit),
            (f"{src}:PHASe[:ADJust]", self._set_phase, self._get_phase),
            (f"{src}[:FUNCtion]:PULSe:DCYCle", self._set_duty, self._get_duty),
            (f"{src}[:FUNCtion]:PULSe:WIDTh", self._set_width, self._get_width),
            (f"{src}:APPLy", None, self._get_apply),
            *((f"{src}:APPLy:{kw}", self._apply_setter(code), None)
              for kw, code in _FUNCTIONS.items()),
            (":OUTPut#[:STATe]", self._set_output, self._get_output),
            (":OUTPut#:LOAD", self._set_load, self._get_load),
            (":OUTPut#:IMPedance", self._set_load, self._get_load),
            (":OUTPut#:SYNC[:STATe]", self._set_sync, self._get_sync),
            (":OUTPut#:VOLLimit[:STATe]", self._set_limit_state, self._get_limit_state),
            (":OUTPut#:VOLLimit:HIGH", self._set_limit_high, self._get_limit_high),
            (":OUTPut#:VOLLimit:LOW", self._set_limit_low, self._get_limit_low),
            (":SYSTem:ERRor[:NEXT]", None, self._get_error),
            (":SYSTem:ERRor:COUNt", None, lambda n, p: str(len(self._errors))),
        ]
        return [_Command(compile_header(spec), s, g) for spec, s, g in table]

    # frequency, function, phase ------------------------------------------------

    def _set_frequency(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        lo, hi = _frequency_range(ch.function)
        hz = parse_number(_one(params, "FREQ"), _FREQ_UNITS,
                          {"MINimum": lo, "MAXimum": hi})
        _check_range("frequency", hz, lo, hi, "Hz")
        self._update(n, frequency_hz=hz)

    def _get_frequency(self, n: int, params: list[str]) -> str:
        ch = self._channels[n]
        if params:
            lo, hi = _frequency_range(ch.function)
            return _number_reply(_min_max(params, lo, hi))
        return _number_reply(ch.frequency_hz)

    def _set_function(self, n: int, params: list[str]) -> None:
        code = _FUNCTIONS[_match_keyword("function", _one(params, "FUNC"), list(_FUNCTIONS))]
        self._update(n, **self._function_change(n, code))

    def _function_change(self, n: int, code: str) -> dict[str, Any]:
        """The function and a frequency clamped to the new function's range."""
        ch = self._channels[n]
        top = _MAX_FREQ[code]
        if top is not None and ch.frequency_hz > top:
            return {"function": code, "frequency_hz": top}
        return {"function": code}

    def _get_function(self, n: int, params: list[str]) -> str:
        _none(params, "FUNC?")
        return self._channels[n].function

    def _set_phase(self, n: int, params: list[str]) -> None:
        deg = parse_number(_one(params, "PHAS"), _DEG_UNITS, {"MINimum": 0.0, "MAXimum": 360.0})
        _check_range("phase", deg, 0.0, 360.0, "°")
        self._update(n, phase_deg=deg)

    def _get_phase(self, n: int, params: list[str]) -> str:
        _none(params, "PHAS?")
        return _number_reply(self._channels[n].phase_deg)

    def _set_duty(self, n: int, params: list[str]) -> None:
        pct = parse_number(_one(params, "DCYC"), _PCT_UNITS)
        _check_range("duty cycle", pct, 0.001, 99.999, "%")
        self._update(n, duty_cycle_pct=pct)

    def _get_duty(self, n: int, params: list[str]) -> str:
        _none(params, "DCYC?")
        return _number_reply(self._channels[n].duty_cycle_pct)

    def _set_width(self, n: int, params: list[str]) -> None:
        seconds = parse_number(_one(params, "WIDT"), _TIME_UNITS)
        period = 1.0 / self._channels[n].frequency_hz
        _check_range("pulse width", seconds, 16e-9, period, "s")
        self._update(n, pulse_width_s=seconds)

    def _get_width(self, n: int, params: list[str]) -> str:
        _none(params, "WIDT?")
        return _number_reply(self._channels[n].pulse_width_s)

    # amplitude, offset, levels ----------------------------------------------------

    def _set_amplitude(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        lo, hi = _amplitude_range(ch)
        vpp = self._parse_amplitude(ch, _one(params, "VOLT"), lo, hi)
        _check_range("amplitude", vpp, lo, hi, "Vpp")
        self._update(n, amplitude_emf_vpp=vpp / ch.k)

    def _parse_amplitude(self, ch: ChannelState, value: str, lo: float, hi: float) -> float:
        """An amplitude in the given or the VOLT:UNIT unit, as displayed Vpp."""
        text = value.strip().upper()
        for keyword, vpp in (("MINimum", lo), ("MAXimum", hi)):
            if text in (_short(keyword), keyword.upper()):
                return vpp
        match = _NUMBER.fullmatch(text)
        if match is None:
            raise ScpiError(-121 if text[:1].isdigit() else -224, f"amplitude {value!r}")
        if match.group(2) not in _AMP_UNITS:
            raise ScpiError(-131, f"{match.group(2)!r}")
        unit, factor = _AMP_UNITS[match.group(2)]
        return _to_vpp(ch, float(match.group(1)) * factor, unit or ch.unit)

    def _get_amplitude(self, n: int, params: list[str]) -> str:
        ch = self._channels[n]
        vpp = _min_max(params, *_amplitude_range(ch)) if params else ch.amplitude_vpp
        return _number_reply(_from_vpp(ch, vpp, ch.unit))

    def _set_offset(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        lo, hi = _offset_range(ch)
        volts = parse_number(_one(params, "OFFS"), _VOLT_UNITS, {"MINimum": lo, "MAXimum": hi})
        _check_range("offset", volts, lo, hi, "V")
        self._update(n, offset_emf_v=volts / ch.k)

    def _get_offset(self, n: int, params: list[str]) -> str:
        ch = self._channels[n]
        return _number_reply(_min_max(params, *_offset_range(ch)) if params else ch.offset_v)

    def _set_high(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        self._set_levels(n, parse_number(_one(params, "HIGH"), _VOLT_UNITS), ch.low_v)

    def _set_low(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        self._set_levels(n, ch.high_v, parse_number(_one(params, "LOW"), _VOLT_UNITS))

    def _set_levels(self, n: int, high: float, low: float) -> None:
        ch = self._channels[n]
        if high <= low:
            raise ScpiError(-221, f"high level {high:g} V not above low level {low:g} V")
        amp_lo, amp_hi = _amplitude_range(ch)
        _check_range("amplitude", high - low, amp_lo, amp_hi, "Vpp")
        self._update(n, amplitude_emf_vpp=(high - low) / ch.k,
                     offset_emf_v=(high + low) / 2.0 / ch.k)

    def _get_high(self, n: int, params: list[str]) -> str:
        _none(params, "HIGH?")
        return _number_reply(self._channels[n].high_v)

    def _get_low(self, n: int, params: list[str]) -> str:
        _none(params, "LOW?")
        return _number_reply(self._channels[n].low_v)

    def _set_unit(self, n: int, params: list[str]) -> None:
        unit = _match_keyword("unit", _one(params, "UNIT"), ["VPP", "VRMS", "DBM"])
        if unit == "DBM" and math.isinf(self._channels[n].load_ohm):
            raise ScpiError(-221, "dBm needs a finite load")
        self._update(n, unit=unit)

    def _get_unit(self, n: int, params: list[str]) -> str:
        _none(params, "UNIT?")
        return self._channels[n].unit

    # APPLy -------------------------------------------------------------------------

    def _apply_setter(self, code: str) -> Setter:
        def setter(n: int, params: list[str]) -> None:
            self._apply(n, code, params)
        return setter

    def _apply(self, n: int, code: str, params: list[str]) -> None:
        """``APPLy:<fn> [freq[,amp[,offset[,phase]]]]`` (NOISe: amp, offset), checked whole."""
        names = ["amp", "offset"] if code == "NOISE" else ["freq", "amp", "offset", "phase"]
        if len(params) > len(names):
            raise ScpiError(-108, f"APPLy:{code} takes at most {len(names)} parameters")
        given = {name: p for name, p in zip(names, params, strict=False)
                 if p.upper() not in ("DEF", "DEFAULT")}
        if code == "DC":  # the frequency and amplitude of DC are placeholders
            given.pop("freq", None)
            given.pop("amp", None)
        changes = self._function_change(n, code)
        ch = dataclasses.replace(self._channels[n], **changes)
        if "freq" in given:
            lo, hi = _frequency_range(code)
            hz = parse_number(given["freq"], _FREQ_UNITS, {"MINimum": lo, "MAXimum": hi})
            _check_range("frequency", hz, lo, hi, "Hz")
            ch = dataclasses.replace(ch, frequency_hz=hz)
        if "amp" in given:
            lo, hi = _amplitude_range(ch)
            vpp = self._parse_amplitude(ch, given["amp"], lo, hi)
            _check_range("amplitude", vpp, lo, hi, "Vpp")
            ch = dataclasses.replace(ch, amplitude_emf_vpp=vpp / ch.k)
        if "offset" in given:
            lo, hi = _offset_range(ch)
            volts = parse_number(given["offset"], _VOLT_UNITS, {"MINimum": lo, "MAXimum": hi})
            _check_range("offset", volts, lo, hi, "V")
            ch = dataclasses.replace(ch, offset_emf_v=volts / ch.k)
        if "phase" in given:
            deg = parse_number(given["phase"], _DEG_UNITS)
            _check_range("phase", deg, 0.0, 360.0, "°")
            ch = dataclasses.replace(ch, phase_deg=deg)
        self._update(n, **{f.name: getattr(ch, f.name) for f in dataclasses.fields(ch)})

    def _get_apply(self, n: int, params: list[str]) -> str:
        _none(params, "APPL?")
        ch = self._channels[n]
        freq, amp = _number_reply(ch.frequency_hz), _number_reply(ch.amplitude_vpp)
        offs, phase = _number_reply(ch.offset_v), _number_reply(ch.phase_deg)
        if ch.function == "DC":
            fields = ["DC", "DEF", "DEF", offs]
        elif ch.function == "NOISE":
            fields = ["NOISE", "DEF", amp, offs, "DEF"]
        else:
            fields = [ch.function, freq, amp, offs, phase]
        return '"' + ",".join(fields) + '"'

    # output, load, sync ------------------------------------------------------------

    def _set_output(self, n: int, params: list[str]) -> None:
        self._update(n, output_on=parse_bool(_one(params, "OUTP")))

    def _get_output(self, n: int, params: list[str]) -> str:
        _none(params, "OUTP?")
        return "ON" if self._channels[n].output_on else "OFF"

    def _set_load(self, n: int, params: list[str]) -> None:
        ohms = parse_number(_one(params, "LOAD"), _OHM_UNITS,
                            {"INFinity": math.inf, "MINimum": _LOAD_RANGE[0],
                             "MAXimum": _LOAD_RANGE[1]})
        if ohms >= 9.9e37:
            ohms = math.inf
        elif not _LOAD_RANGE[0] <= ohms <= _LOAD_RANGE[1]:
            raise ScpiError(-222, f"load {ohms:g} Ω outside [1, 10000] Ω or INFinity")
        changes: dict[str, Any] = {"load_ohm": ohms}
        if math.isinf(ohms) and self._channels[n].unit == "DBM":
            changes["unit"] = "VPP"  # dBm has no meaning into high impedance
        self._update(n, **changes)

    def _get_load(self, n: int, params: list[str]) -> str:
        ohms = _min_max(params, *_LOAD_RANGE) if params else self._channels[n].load_ohm
        return HIGH_Z_REPLY if math.isinf(ohms) else _number_reply(ohms)

    def _set_sync(self, n: int, params: list[str]) -> None:
        self._update(n, sync_on=parse_bool(_one(params, "SYNC")))

    def _get_sync(self, n: int, params: list[str]) -> str:
        _none(params, "SYNC?")
        return "ON" if self._channels[n].sync_on else "OFF"

    # voltage limit -------------------------------------------------------------------

    def _set_limit_state(self, n: int, params: list[str]) -> None:
        self._update(n, limit_on=parse_bool(_one(params, "VOLL")))

    def _get_limit_state(self, n: int, params: list[str]) -> str:
        _none(params, "VOLL?")
        return "ON" if self._channels[n].limit_on else "OFF"

    def _set_limit_high(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        volts = parse_number(_one(params, "VOLL:HIGH"), _VOLT_UNITS)
        _check_range("voltage limit HIGH", volts, max(ch.high_v, -_LIMIT_RANGE_V),
                     _LIMIT_RANGE_V, "V")
        if volts <= ch.limit_low_v:
            raise ScpiError(-222, f"voltage limit HIGH {volts:g} V not above LOW "
                                  f"{ch.limit_low_v:g} V")
        self._update(n, limit_high_v=volts)

    def _set_limit_low(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        volts = parse_number(_one(params, "VOLL:LOW"), _VOLT_UNITS)
        _check_range("voltage limit LOW", volts, -_LIMIT_RANGE_V,
                     min(ch.low_v, _LIMIT_RANGE_V), "V")
        if volts >= ch.limit_high_v:
            raise ScpiError(-222, f"voltage limit LOW {volts:g} V not below HIGH "
                                  f"{ch.limit_high_v:g} V")
        self._update(n, limit_low_v=volts)

    def _get_limit_high(self, n: int, params: list[str]) -> str:
        _none(params, "VOLL:HIGH?")
        return _number_reply(self._channels[n].limit_high_v)

    def _get_limit_low(self, n: int, params: list[str]) -> str:
        _none(params, "VOLL:LOW?")
        return _number_reply(self._channels[n].limit_low_v)

    # system --------------------------------------------------------------------------

    def _get_error(self, n: int, params: list[str]) -> str:
        _none(params, "SYST:ERR?")
        return self.pop_error()


def _esr_bit(code: int) -> int:
    """Event status register bit of an error class (command, execution, device, query)."""
    if -199 <= code <= -100:
        return 32
    if -299 <= code <= -200:
        return 16
    if -399 <= code <= -300:
        return 8
    if -499 <= code <= -400:
        return 4
    return 0


def _one(params: list[str], what: str) -> str:
    if not params:
        raise ScpiError(-109, what)
    if len(params) > 1:
        raise ScpiError(-108, what)
    return params[0]


def _none(params: list[str], what: str) -> None:
    if params:
        raise ScpiError(-108, what)


def _min_max(params: list[str], lo: float, hi: float) -> float:
    """The value a ``? MIN|MAX`` query asks for."""
    choice = _match_keyword("query parameter", _one(params, "?"), ["MINimum", "MAXimum"])
    return lo if choice == "MINimum" else hi


def _check_range(name: str, value: float, lo: float, hi: float, unit: str) -> None:
    if not lo - _slack(lo) <= value <= hi + _slack(hi):
        raise ScpiError(-222, f"{name} {value:g} {unit} outside [{lo:g}, {hi:g}] {unit}")


def _slack(bound: float) -> float:
    """Rounding slack of a range bound (relative, so that 1 µHz stays above 0 Hz)."""
    return 1e-9 * abs(bound) + 1e-12


def _check_levels(ch: ChannelState) -> None:
    """Settings conflict if the combination of settings is outside the output's range."""
    if ch.function != "DC":
        lo, hi = _amplitude_range(ch)
        if not lo - _TOL <= ch.amplitude_vpp <= hi + _TOL:
            raise ScpiError(-221, f"amplitude {ch.amplitude_vpp:g} Vpp outside "
                                  f"[{lo:g}, {hi:g}] Vpp for this load and frequency")
    lo, hi = _offset_range(ch)
    if not lo - _TOL <= ch.offset_v <= hi + _TOL:
        raise ScpiError(-221, f"offset {ch.offset_v:g} V with amplitude {ch.amplitude_vpp:g} Vpp "
                              f"exceeds the output range")


def _rms_factor(ch: ChannelState) -> float:
    return _CREST.get(ch.function, 2.0 * math.sqrt(2.0))


def _to_vpp(ch: ChannelState, value: float, unit: str) -> float:
    """An amplitude in ``unit`` (VPP, VRMS, DBM) as Vpp at the load."""
    if unit == "VPP":
        return value
    if unit == "VRMS":
        return value * _rms_factor(ch)
    if math.isinf(ch.load_ohm):
        raise ScpiError(-221, "dBm needs a finite load")
    vrms = math.sqrt(1e-3 * ch.load_ohm * 10.0 ** (value / 10.0))
    return vrms * _rms_factor(ch)


def _from_vpp(ch: ChannelState, vpp: float, unit: str) -> float:
    if unit == "VPP":
        return vpp
    vrms = vpp / _rms_factor(ch)
    if unit == "VRMS":
        return vrms
    return 10.0 * math.log10(vrms**2 / ch.load_ohm / 1e-3)


# ---------------------------------------------------------------------- server


class _Handler(socketserver.BaseRequestHandler):
    """One client connection: each line is a program message."""

    server: EmulatorServer
    request: socket.socket

    def handle(self) -> None:
        sock = self.request
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        log.debug("emulator: client %s connected", self.client_address)
        for message in _lines(sock):
            reply = self.server.model.execute(message)
            log.debug("emulator: %r -> %r", message, reply)
            if reply is not None:
                try:
                    sock.sendall((reply + "\n").encode("ascii", errors="replace"))
                except OSError:
                    break
        log.debug("emulator: client %s left", self.client_address)


def _lines(sock: socket.socket) -> Iterator[str]:
    """The newline-terminated messages a client sends, until it closes.

    The ACK of each segment is sent at once (``TCP_QUICKACK`` where the system has
    it): a client that writes a command and then a query without ``TCP_NODELAY``
    (pyvisa-py's SOCKET sessions) would otherwise wait for the delayed ACK, ~40 ms.
    """
    quickack = getattr(socket, "TCP_QUICKACK", None)
    pending = b""
    while True:
        if quickack is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, quickack, 1)
        try:
            chunk = sock.recv(65536)
        except OSError:
            return
        if not chunk:
            return
        pending += chunk
        while b"\n" in pending:
            line, pending = pending.split(b"\n", 1)
            yield line.decode("ascii", errors="replace").rstrip("\r")
        if len(pending) > _MAX_LINE:
            log.warning("emulator: dropping a message longer than %d bytes", _MAX_LINE)
            pending = b""


class EmulatorServer(socketserver.ThreadingTCPServer):
    """Serves one :class:`DG822Model` on a loopback TCP port (a thread per client).

    Parameters
    ----------
    host : str, optional
        Loopback address to bind (``127.0.0.1`` by default; others are refused).
    port : int, optional
        TCP port; 0 picks a free one (see :attr:`port`).
    model : DG822Model, optional
        The instrument; a new one by default.
    """

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, host: str = "127.0.0.1", port: int = 0,
                 model: DG822Model | None = None) -> None:
        check_text("host", host)
        check_int("port", port, 0, 65535)
        try:
            loopback = ipaddress.ip_address(host).is_loopback
        except ValueError:
            loopback = False
        if not loopback or ipaddress.ip_address(host).version != 4:
            raise ValueError(f"host must be an IPv4 loopback address, got {host!r}")
        self.model = model if model is not None else DG822Model()
        super().__init__((host, port), _Handler)

    @property
    def port(self) -> int:
        """The bound TCP port."""
        return int(self.server_address[1])

    @property
    def resource_name(self) -> str:
        """The VISA resource name of the emulator (pyvisa-py ``@py`` backend)."""
        return resource_name(str(self.server_address[0]), self.port)


def resource_name(host: str, port: int) -> str:
    """``TCPIP::<host>::<port>::SOCKET``."""
    return f"TCPIP::{host}::{port}::SOCKET"


# ---------------------------------------------------------------------- process


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hardware.emulator``: serve until SIGTERM/SIGINT (or stdin EOF).

    Prints exactly one line on stdout, the resource name, once the port is bound.
    """
    parser = argparse.ArgumentParser(prog="python -m hardware.emulator",
                                     description="RIGOL DG822 SCPI emulator on a loopback port")
    parser.add_argument("--host", default="127.0.0.1", help="loopback address (127.0.0.1)")
    parser.add_argument("--port", type=int, default=0, help="TCP port (0: a free one)")
    parser.add_argument("--exit-on-stdin-eof", action="store_true",
                        help="also stop when standard input closes (the parent died)")
    parser.add_argument("--log-level", default="WARNING", help="logging level on stderr")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s emulator %(levelname)s %(message)s")
    try:
        server = EmulatorServer(args.host, args.port)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    if args.exit_on_stdin_eof:
        threading.Thread(target=_wait_for_eof, args=(stop,), daemon=True).start()
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                              daemon=True)
    thread.start()
    print(server.resource_name, flush=True)
    try:
        while not stop.wait(0.2):
            pass
    finally:
        server.shutdown()
        server.server_close()
    return 0


def _wait_for_eof(stop: threading.Event) -> None:
    try:
        while os.read(sys.stdin.fileno(), 1024):
            pass
    except OSError:
        pass
    stop.set()


_RESOURCE_LINE = re.compile(r"TCPIP::127\.0\.0\.1::\d+::SOCKET")


@contextlib.contextmanager
def running_emulator(*, port: int = 0, start_timeout_s: float = 10.0,
                     stop_timeout_s: float = 5.0) -> Iterator[str]:
    """Run the emulator as a separate process for the duration of a ``with`` block.

    Parameters
    ----------
    port : int, optional
        TCP port on 127.0.0.1; 0 (the default) lets the system pick a free one.
    start_timeout_s : float, optional
        How long to wait for the process to print its resource name, s.
    stop_timeout_s : float, optional
        How long to wait after SIGTERM before SIGKILL, s.

    Yields
    ------
    str
        The resource name ``TCPIP::127.0.0.1::<port>::SOCKET`` (open it with the
        ``"@py"`` pyvisa backend and ``"\\n"`` terminations).

    Raises
    ------
    RuntimeError
        If the process exits or prints no resource name within ``start_timeout_s``
        (its standard error is quoted).

    Notes
    -----
    The process runs in its own session (a Ctrl-C at the terminal does not reach
    it), installs its own SIGTERM/SIGINT handlers (so it works when the caller
    ignores SIGINT), and exits when its standard input closes, so it does not
    outlive a caller killed with SIGKILL.  On leaving the block, whatever ended it,
    the process is sent SIGTERM and, if still alive after ``stop_timeout_s``,
    SIGKILL, and is reaped.
    """
    check_int("port", port, 0, 65535)
    start_timeout_s = check_number("start_timeout_s", start_timeout_s, (0.0, 600.0),
                                   low_open=True)
    stop_timeout_s = check_number("stop_timeout_s", stop_timeout_s, (0.0, 600.0),
                                  low_open=True)
    args = _emulator_command(port)
    with tempfile.TemporaryFile() as stderr:
        proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=stderr, start_new_session=True)
        try:
            line = _read_resource_line(proc, start_timeout_s, stderr)
            log.info("emulator process %d serves %s", proc.pid, line)
            yield line
        finally:
            _stop_process(proc, stop_timeout_s)


def _emulator_command(port: int) -> list[str]:
    """The command line of the emulator process."""
    return [sys.executable, "-m", "hardware.emulator", "--port", str(port),
            "--exit-on-stdin-eof"]


def _read_resource_line(proc: subprocess.Popen[bytes], timeout_s: float, stderr: Any) -> str:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    data = b""
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        while b"\n" not in data:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not sel.select(remaining):
                raise RuntimeError(f"the emulator printed no resource name within {timeout_s:g} s"
                                   f"{_stderr_text(stderr)}")
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                proc.wait(timeout=1.0)
                raise RuntimeError(f"the emulator exited with code {proc.returncode} before "
                                   f"printing its resource name{_stderr_text(stderr)}")
            data += chunk
    line = data.split(b"\n", 1)[0].decode("ascii", errors="replace").strip()
    if not _RESOURCE_LINE.fullmatch(line):
        raise RuntimeError(f"the emulator printed {line!r}, not a resource name")
    return line


def _stderr_text(stderr: Any) -> str:
    try:
        stderr.seek(0)
        text = stderr.read().decode(errors="replace").strip()
    except (OSError, ValueError):
        return ""
    return f"; its stderr: {text[-2000:]}" if text else ""


def _stop_process(proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    """SIGTERM, wait, then SIGKILL; reaps the process whatever interrupts this."""
    try:
        for pipe in (proc.stdin, proc.stdout):
            if pipe is not None:
                with contextlib.suppress(OSError):
                    pipe.close()
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        log.warning("emulator process %d ignored SIGTERM; killing it", proc.pid)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


if __name__ == "__main__":
    sys.exit(main())
