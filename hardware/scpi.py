"""SCPI syntax as the DG822 emulator reads it: headers, parameters, numbers, errors.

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

Headers (:func:`compile_header`), parameters and errors (:class:`ScpiError`) only, no
state: the instrument is :class:`hardware.dg822_model.DG822Model`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

__all__ = [
    "AMP_UNITS", "DEG_UNITS", "ERROR_TEXT", "FREQ_UNITS", "NUMBER", "OHM_UNITS", "PCT_UNITS",
    "TIME_UNITS", "VOLT_UNITS", "ScpiError", "check_range", "compile_header", "esr_bit",
    "match_keyword", "min_max", "no_params", "number_reply", "one_param", "parse_bool",
    "parse_number", "short_form", "split_commands", "split_params",
]

#: The standard message of each error code the emulator queues.
ERROR_TEXT = {
    0: "No error", -100: "Command error", -102: "Syntax error",
    -108: "Parameter not allowed", -109: "Missing parameter", -113: "Undefined header",
    -114: "Header suffix out of range", -121: "Invalid character in number",
    -131: "Invalid suffix", -221: "Settings conflict", -222: "Data out of range",
    -224: "Illegal parameter value", -350: "Queue overflow",
}

FREQ_UNITS = {"": 1.0, "HZ": 1.0, "UHZ": 1e-6, "MHZ": 1e6, "KHZ": 1e3}
VOLT_UNITS = {"": 1.0, "V": 1.0, "MV": 1e-3, "UV": 1e-6}
OHM_UNITS = {"": 1.0, "OHM": 1.0, "KOHM": 1e3, "MOHM": 1e6}
DEG_UNITS = {"": 1.0, "DEG": 1.0}
PCT_UNITS = {"": 1.0, "PCT": 1.0}
TIME_UNITS = {"": 1.0, "S": 1.0, "MS": 1e-3, "US": 1e-6, "NS": 1e-9}
#: Amplitude suffixes: (unit the number is in, or "" for the VOLT:UNIT one; factor).
AMP_UNITS = {"": ("", 1.0), "V": ("", 1.0), "MV": ("", 1e-3), "VPP": ("VPP", 1.0),
             "MVPP": ("VPP", 1e-3), "VRMS": ("VRMS", 1.0), "MVRMS": ("VRMS", 1e-3),
             "DBM": ("DBM", 1.0)}

#: A SCPI number (group 1) and its unit suffix (group 2), upper case.
NUMBER = re.compile(r"([+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:E[+-]?\d+)?)\s*([A-Z]*)")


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


def esr_bit(code: int) -> int:
    """Event status register bit of an error class (command, execution, device, query)."""
    return {1: 32, 2: 16, 3: 8, 4: 4}.get(-code // 100, 0) if code < 0 else 0


def short_form(keyword: str) -> str:
    """Short form of a guide keyword: its leading capitals (``FREQuency`` → ``FREQ``)."""
    match = re.match(r"[A-Z0-9]+", keyword)
    return match.group(0) if match else keyword.upper()


def _keyword_regex(keyword: str) -> str:
    short, long = short_form(keyword), keyword.upper()
    return short if short == long else f"(?:{short}|{long})"


def compile_header(spec: str) -> re.Pattern[str]:
    """Regex of a header in guide syntax (``[:SOURce#]:FREQuency[:FIXed]``).

    ``[...]`` is an optional part, ``#`` the channel suffix (group ``n``).  The
    regex matches an upper-case header with its leading colon.
    """
    text = re.sub(r"[A-Za-z]+", lambda m: _keyword_regex(m.group(0)), spec)
    text = text.replace("[", "(?:").replace("]", ")?").replace("#", r"(?P<n>\d+)?")
    return re.compile(f"^{text}$")


def split_commands(message: str) -> list[str]:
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


def split_params(text: str) -> list[str]:
    """The comma-separated parameters of a command."""
    text = text.strip()
    return [] if not text else [p.strip() for p in text.split(",")]


def one_param(params: list[str], what: str) -> str:
    """The only parameter of ``what`` (-109 if none, -108 if more)."""
    if not params:
        raise ScpiError(-109, what)
    if len(params) > 1:
        raise ScpiError(-108, what)
    return params[0]


def no_params(params: list[str], what: str) -> None:
    """-108 unless ``what`` has no parameter."""
    if params:
        raise ScpiError(-108, what)


def match_keyword(name: str, value: str, choices: Sequence[str]) -> str:
    """The guide keyword in ``choices`` that ``value`` spells (short or long form)."""
    word = value.strip().upper()
    for choice in choices:
        if word in (short_form(choice), choice.upper()):
            return choice
    raise ScpiError(-224, f"{name} {value!r}")


def min_max(params: list[str], lo: float, hi: float) -> float:
    """The value a ``? MIN|MAX`` query asks for."""
    choice = match_keyword("query parameter", one_param(params, "?"), ["MINimum", "MAXimum"])
    return lo if choice == "MINimum" else hi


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
        if text in (short_form(keyword), keyword.upper()):
            return number
    match = NUMBER.fullmatch(text)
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


def check_range(name: str, value: float, lo: float, hi: float, unit: str) -> None:
    """-222 unless ``lo <= value <= hi`` (with a relative rounding slack)."""
    if not lo - _slack(lo) <= value <= hi + _slack(hi):
        raise ScpiError(-222, f"{name} {value:g} {unit} outside [{lo:g}, {hi:g}] {unit}")


def _slack(bound: float) -> float:
    """Rounding slack of a range bound (relative, so that 1 µHz stays above 0 Hz)."""
    return 1e-9 * abs(bound) + 1e-12


def number_reply(x: float) -> str:
    """A number as the DG822 answers it (``1.000000E+03``)."""
    return f"{x:.6E}"
