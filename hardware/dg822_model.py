"""The emulated RIGOL DG822: the state of its two channels and its SCPI command set.

:class:`DG822Model` parses and executes SCPI messages against the state of the two
channels (pure, no I/O, thread-safe: one lock around each message);
:mod:`hardware.emulator` serves it on a TCP port.

What is emulated (RIGOL DG800 programming guide)
------------------------------------------------
The syntax (headers, booleans, numbers, units): :mod:`hardware.scpi`; the ranges and
the load coupling: :mod:`hardware.dg822_channel`.  Rules:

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

import dataclasses
import functools
import math
import re
import threading
from collections import deque
from collections.abc import Callable
from typing import Any, NamedTuple

from hardware import scpi
from hardware.dg822_channel import (
    APPLY_PHASE,
    DUTY,
    FREQUENCY,
    FUNCTIONS,
    LIMIT_RANGE_V,
    LOAD_RANGE,
    MAX_FREQ,
    PHASE,
    WIDTH,
    ChannelState,
    NumberSetting,
    amplitude_emf,
    amplitude_range,
    check_levels,
    frequency_range,
    from_vpp,
    offset_emf,
    offset_range,
)
from hardware.scpi import ScpiError
from hybrid.checks import check_int, check_text

__all__ = ["ERROR_QUEUE_SIZE", "HIGH_Z_REPLY", "IDN", "DG822Model"]

#: ``*IDN?`` answer of the emulated instrument.
IDN = "Rigol Technologies,DG822,DG8A000000001,00.02.05.00.00"

#: Length of the SCPI error queue (the last place holds -350 on overflow).
ERROR_QUEUE_SIZE = 20

#: The load query answers this for high impedance, as the DG800 does.
HIGH_Z_REPLY = "9.900000E+37"

Setter = Callable[[int, list[str]], None]
Getter = Callable[[int, list[str]], str]


class _Command(NamedTuple):
    pattern: re.Pattern[str]
    setter: Setter | None
    getter: Getter | None


def _reply(value: bool | str | float) -> str:
    """A setting as the queries answer it: ``ON|OFF``, a keyword or a number."""
    if isinstance(value, bool):
        return "ON" if value else "OFF"
    return value if isinstance(value, str) else scpi.number_reply(value)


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
        self._enable = {"*ESE": 0, "*SRE": 0}  # the event and service request enable registers
        self._channels: dict[int, ChannelState] = {}
        self._commands = self._command_table()
        self.reset()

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
            for command in scpi.split_commands(message):  # non-empty, stripped
                asked = asked or command.split(None, 1)[0].endswith("?")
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
            self._esr |= scpi.esr_bit(error.code)
            if len(self._errors) < self.queue_size:
                self._errors.append(error.entry)
            else:
                self._errors[-1] = ScpiError(-350).entry
                self._esr |= scpi.esr_bit(-350)

    def pop_error(self) -> str:
        """The oldest queued error, or ``0,"No error"``."""
        with self._lock:
            return self._errors.popleft() if self._errors else ScpiError(0).entry

    def _execute_one(self, command: str, path: str) -> tuple[str | None, str]:
        parts = command.split(None, 1)
        header = parts[0].upper()
        params = scpi.split_params(parts[1]) if len(parts) > 1 else []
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
            value = int(scpi.parse_number(scpi.one_param(params, key), {"": 1.0}))
            if not 0 <= value <= 255:
                raise ScpiError(-222, key)
            self._enable[key] = value
            return None
        if params:
            raise ScpiError(-108, key)
        actions: dict[str, Callable[[], str | None]] = {
            "*IDN?": lambda: IDN,
            "*RST": self.reset,
            "*CLS": self._cls,
            "*OPC": self._opc,
            "*OPC?": lambda: "1",
            "*WAI": lambda: None,
            "*ESR?": self._read_esr,
            "*ESE?": lambda: str(self._enable["*ESE"]),
            "*SRE?": lambda: str(self._enable["*SRE"]),
            "*STB?": lambda: str(self._stb()),
            "*TST?": lambda: "0",
            "*OPT?": lambda: "0",
        }
        if key not in actions:
            raise ScpiError(-113, key)
        return actions[key]()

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
        if self._esr & self._enable["*ESE"]:
            stb |= 32
        if stb & self._enable["*SRE"]:
            stb |= 64
        return stb

    def _update(self, n: int, **changes: Any) -> None:
        """Apply ``changes`` to channel ``n`` if the result is valid (else raise)."""
        new = dataclasses.replace(self._channels[n], **changes)
        check_levels(new)
        self._channels[n] = new

    def _command_table(self) -> list[_Command]:
        src = "[:SOURce#]"
        volt = f"{src}:VOLTage[:LEVel][:IMMediate]"
        number, switch, show = self._set_number, self._set_bool, self._show
        table: list[tuple[str, Setter | None, Getter | None]] = [
            (f"{src}:FREQuency[:FIXed]", number(FREQUENCY), self._get_frequency),
            (f"{src}:FUNCtion[:SHAPe]", self._set_function, show("FUNC?", "function")),
            (f"{volt}[:AMPLitude]", self._set_amplitude, self._get_amplitude),
            (f"{volt}:OFFSet", self._set_offset, self._get_offset),
            (f"{volt}:HIGH", self._set_high, show("HIGH?", "high_v")),
            (f"{volt}:LOW", self._set_low, show("LOW?", "low_v")),
            (f"{src}:VOLTage:UNIT", self._set_unit, show("UNIT?", "unit")),
            (f"{src}:PHASe[:ADJust]", number(PHASE), show("PHAS?", "phase_deg")),
            (f"{src}[:FUNCtion]:PULSe:DCYCle", number(DUTY), show("DCYC?", "duty_cycle_pct")),
            (f"{src}[:FUNCtion]:PULSe:WIDTh", number(WIDTH), show("WIDT?", "pulse_width_s")),
            (f"{src}:APPLy", None, self._get_apply),
            *((f"{src}:APPLy:{kw}", functools.partial(self._apply, code), None)
              for kw, code in FUNCTIONS.items()),
            (":OUTPut#[:STATe]", switch("OUTP", "output_on"), show("OUTP?", "output_on")),
            (":OUTPut#:LOAD", self._set_load, self._get_load),
            (":OUTPut#:IMPedance", self._set_load, self._get_load),
            (":OUTPut#:SYNC[:STATe]", switch("SYNC", "sync_on"), show("SYNC?", "sync_on")),
            (":OUTPut#:VOLLimit[:STATe]", switch("VOLL", "limit_on"), show("VOLL?", "limit_on")),
            (":OUTPut#:VOLLimit:HIGH", self._set_limit_high, show("VOLL:HIGH?", "limit_high_v")),
            (":OUTPut#:VOLLimit:LOW", self._set_limit_low, show("VOLL:LOW?", "limit_low_v")),
            (":SYSTem:ERRor[:NEXT]", None, self._get_error),
            (":SYSTem:ERRor:COUNt", None, lambda n, p: str(len(self._errors))),
        ]
        return [_Command(scpi.compile_header(spec), s, g) for spec, s, g in table]

    def _set_number(self, setting: NumberSetting) -> Setter:
        def setter(n: int, params: list[str]) -> None:
            self._update(n, **{setting.field: setting.parse(self._channels[n], params)})
        return setter

    def _set_bool(self, what: str, field: str) -> Setter:
        def setter(n: int, params: list[str]) -> None:
            self._update(n, **{field: scpi.parse_bool(scpi.one_param(params, what))})
        return setter

    def _show(self, what: str, field: str) -> Getter:
        """The getter of a channel setting (or level) that takes no query parameter."""
        def getter(n: int, params: list[str]) -> str:
            scpi.no_params(params, what)
            return _reply(getattr(self._channels[n], field))
        return getter

    def _get_frequency(self, n: int, params: list[str]) -> str:
        ch = self._channels[n]
        hz = scpi.min_max(params, *frequency_range(ch.function)) if params else ch.frequency_hz
        return scpi.number_reply(hz)

    def _set_function(self, n: int, params: list[str]) -> None:
        keyword = scpi.match_keyword("function", scpi.one_param(params, "FUNC"), list(FUNCTIONS))
        code = FUNCTIONS[keyword]
        self._update(n, **self._function_change(n, code))

    def _function_change(self, n: int, code: str) -> dict[str, Any]:
        """The function and a frequency clamped to the new function's range."""
        ch = self._channels[n]
        top = MAX_FREQ[code]
        if top is not None and ch.frequency_hz > top:
            return {"function": code, "frequency_hz": top}
        return {"function": code}

    def _set_amplitude(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        self._update(n, amplitude_emf_vpp=amplitude_emf(ch, scpi.one_param(params, "VOLT")))

    def _get_amplitude(self, n: int, params: list[str]) -> str:
        ch = self._channels[n]
        vpp = scpi.min_max(params, *amplitude_range(ch)) if params else ch.amplitude_vpp
        return scpi.number_reply(from_vpp(ch, vpp, ch.unit))

    def _set_offset(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        self._update(n, offset_emf_v=offset_emf(ch, scpi.one_param(params, "OFFS")))

    def _get_offset(self, n: int, params: list[str]) -> str:
        ch = self._channels[n]
        return scpi.number_reply(scpi.min_max(params, *offset_range(ch)) if params else ch.offset_v)

    def _set_high(self, n: int, params: list[str]) -> None:
        high = scpi.parse_number(scpi.one_param(params, "HIGH"), scpi.VOLT_UNITS)
        self._set_levels(n, high, self._channels[n].low_v)

    def _set_low(self, n: int, params: list[str]) -> None:
        low = scpi.parse_number(scpi.one_param(params, "LOW"), scpi.VOLT_UNITS)
        self._set_levels(n, self._channels[n].high_v, low)

    def _set_levels(self, n: int, high: float, low: float) -> None:
        ch = self._channels[n]
        if high <= low:
            raise ScpiError(-221, f"high level {high:g} V not above low level {low:g} V")
        amp_lo, amp_hi = amplitude_range(ch)
        scpi.check_range("amplitude", high - low, amp_lo, amp_hi, "Vpp")
        self._update(n, amplitude_emf_vpp=(high - low) / ch.k,
                     offset_emf_v=(high + low) / 2.0 / ch.k)

    def _set_unit(self, n: int, params: list[str]) -> None:
        unit = scpi.match_keyword("unit", scpi.one_param(params, "UNIT"), ["VPP", "VRMS", "DBM"])
        if unit == "DBM" and math.isinf(self._channels[n].load_ohm):
            raise ScpiError(-221, "dBm needs a finite load")
        self._update(n, unit=unit)

    def _apply(self, code: str, n: int, params: list[str]) -> None:
        """``APPLy:<fn> [freq[,amp[,offset[,phase]]]]`` (NOISe: amp, offset), checked whole."""
        names = ["amp", "offset"] if code == "NOISE" else ["freq", "amp", "offset", "phase"]
        if len(params) > len(names):
            raise ScpiError(-108, f"APPLy:{code} takes at most {len(names)} parameters")
        given = {name: p for name, p in zip(names, params, strict=False)
                 if p.upper() not in ("DEF", "DEFAULT")}
        if code == "DC":  # the frequency and amplitude of DC are placeholders
            given.pop("freq", None)
            given.pop("amp", None)
        ch = dataclasses.replace(self._channels[n], **self._function_change(n, code))
        if "freq" in given:
            ch = dataclasses.replace(ch, frequency_hz=FREQUENCY.parse(ch, [given["freq"]]))
        if "amp" in given:
            ch = dataclasses.replace(ch, amplitude_emf_vpp=amplitude_emf(ch, given["amp"]))
        if "offset" in given:
            ch = dataclasses.replace(ch, offset_emf_v=offset_emf(ch, given["offset"]))
        if "phase" in given:
            ch = dataclasses.replace(ch, phase_deg=APPLY_PHASE.parse(ch, [given["phase"]]))
        self._update(n, **{f.name: getattr(ch, f.name) for f in dataclasses.fields(ch)})

    def _get_apply(self, n: int, params: list[str]) -> str:
        scpi.no_params(params, "APPL?")
        ch = self._channels[n]
        freq, amp = scpi.number_reply(ch.frequency_hz), scpi.number_reply(ch.amplitude_vpp)
        offs, phase = scpi.number_reply(ch.offset_v), scpi.number_reply(ch.phase_deg)
        if ch.function == "DC":
            fields = ["DC", "DEF", "DEF", offs]
        elif ch.function == "NOISE":
            fields = ["NOISE", "DEF", amp, offs, "DEF"]
        else:
            fields = [ch.function, freq, amp, offs, phase]
        return '"' + ",".join(fields) + '"'

    def _set_load(self, n: int, params: list[str]) -> None:
        ohms = scpi.parse_number(scpi.one_param(params, "LOAD"), scpi.OHM_UNITS,
                                 {"INFinity": math.inf, "MINimum": LOAD_RANGE[0],
                                  "MAXimum": LOAD_RANGE[1]})
        if ohms >= 9.9e37:
            ohms = math.inf
        elif not LOAD_RANGE[0] <= ohms <= LOAD_RANGE[1]:
            raise ScpiError(-222, f"load {ohms:g} Ω outside [1, 10000] Ω or INFinity")
        changes: dict[str, Any] = {"load_ohm": ohms}
        if math.isinf(ohms) and self._channels[n].unit == "DBM":
            changes["unit"] = "VPP"  # dBm has no meaning into high impedance
        self._update(n, **changes)

    def _get_load(self, n: int, params: list[str]) -> str:
        ohms = scpi.min_max(params, *LOAD_RANGE) if params else self._channels[n].load_ohm
        return HIGH_Z_REPLY if math.isinf(ohms) else scpi.number_reply(ohms)

    def _set_limit_high(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        volts = scpi.parse_number(scpi.one_param(params, "VOLL:HIGH"), scpi.VOLT_UNITS)
        scpi.check_range("voltage limit HIGH", volts, max(ch.high_v, -LIMIT_RANGE_V),
                         LIMIT_RANGE_V, "V")
        if volts <= ch.limit_low_v:
            raise ScpiError(-222, f"voltage limit HIGH {volts:g} V not above LOW "
                                  f"{ch.limit_low_v:g} V")
        self._update(n, limit_high_v=volts)

    def _set_limit_low(self, n: int, params: list[str]) -> None:
        ch = self._channels[n]
        volts = scpi.parse_number(scpi.one_param(params, "VOLL:LOW"), scpi.VOLT_UNITS)
        scpi.check_range("voltage limit LOW", volts, -LIMIT_RANGE_V,
                         min(ch.low_v, LIMIT_RANGE_V), "V")
        if volts >= ch.limit_high_v:
            raise ScpiError(-222, f"voltage limit LOW {volts:g} V not below HIGH "
                                  f"{ch.limit_high_v:g} V")
        self._update(n, limit_low_v=volts)

    def _get_error(self, n: int, params: list[str]) -> str:
        scpi.no_params(params, "SYST:ERR?")
        return self.pop_error()

