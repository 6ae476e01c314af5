"""One output channel of the emulated DG822: its settings and the ranges they obey.

* ranges of the DG822 (25 MHz model): sine 1 µHz – 25 MHz, square, pulse,
  harmonic and arbitrary 1 µHz – 10 MHz, ramp 1 µHz – 500 kHz; amplitude
  2 mVpp – 20 Vpp into high Z (1 mVpp – 10 Vpp into 50 Ω), half the maximum above
  10 MHz; the offset keeps ``|offset| + amplitude/2`` within half the maximum
  amplitude (±10 V into high Z, ±5 V into 50 Ω).
* load coupling: the generator is a source behind 50 Ω.  :class:`ChannelState` keeps
  the open-circuit (EMF) waveform and displays the level at the load,
  ``EMF · R/(R + 50 Ω)`` (``R`` = ∞ for high Z).  Changing the load keeps the
  physical output and rescales the displayed amplitude and offset: 5 Vpp into
  50 Ω reads 10 Vpp after ``:OUTP1:LOAD INF``, and back.  (The DG800 guide says the
  load setting "affects the output amplitude and DC offset" without giving the
  rule; this is the rule of comparable generators, e.g. the 33120A's "the
  displayed amplitude will double".)

:class:`NumberSetting`, :func:`amplitude_emf` and :func:`offset_emf` read a setting's
parameter within these ranges; the SCPI commands are in :mod:`hardware.dg822_model`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from hardware import scpi
from hardware.scpi import ScpiError

__all__ = [
    "APPLY_PHASE", "DUTY", "FREQUENCY", "FUNCTIONS", "LIMIT_RANGE_V", "LOAD_RANGE", "MAX_FREQ",
    "PHASE", "SOURCE_OHMS", "WIDTH", "ChannelState", "NumberSetting", "amplitude_emf",
    "amplitude_range", "check_levels", "frequency_range", "from_vpp", "offset_emf",
    "offset_range", "to_vpp",
]

#: Source impedance of the generator's outputs, Ω.
SOURCE_OHMS = 50.0

#: Maximum frequency of each function on the DG822, Hz (None: no frequency).
MAX_FREQ: dict[str, float | None] = {
    "SIN": 25e6, "SQU": 10e6, "RAMP": 500e3, "PULSE": 10e6, "HARM": 10e6,
    "USER": 10e6, "NOISE": None, "DC": None,
}
#: Function keywords of FUNCtion and APPLy, and the code the queries answer.
FUNCTIONS = {"SINusoid": "SIN", "SQUare": "SQU", "RAMP": "RAMP", "PULSe": "PULSE",
             "NOISe": "NOISE", "USER": "USER", "HARMonic": "HARM", "DC": "DC"}
LIMIT_RANGE_V = 10.0           # the voltage limits lie within ±10 V
LOAD_RANGE = (1.0, 10e3)       # finite loads, Ω
# Peak-to-peak over RMS of each function, for VOLT:UNIT VRMS|DBM (sine elsewhere).
_CREST = {"SQU": 2.0, "RAMP": 2.0 * math.sqrt(3.0)}
_MIN_FREQ = 1e-6
_MAX_EMF_VPP = 20.0            # open-circuit amplitude range up to 10 MHz
_MIN_EMF_VPP = 2e-3
_HIGH_BAND_HZ = 10e6           # above it, half the amplitude range
_TOL = 1e-9                    # V, slack of level comparisons (float rounding)


@dataclasses.dataclass(frozen=True)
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
    def swing_v(self) -> float:
        """Half the displayed peak-to-peak, V (0 for DC)."""
        return 0.0 if self.function == "DC" else self.amplitude_vpp / 2.0

    @property
    def high_v(self) -> float:
        """Displayed most positive level at the load, V (the offset for DC)."""
        return self.offset_v + self.swing_v

    @property
    def low_v(self) -> float:
        """Displayed most negative level at the load, V."""
        return self.offset_v - self.swing_v

    @property
    def max_emf_vpp(self) -> float:
        """Open-circuit amplitude range at the present frequency, Vpp."""
        high_band = MAX_FREQ.get(self.function) is not None and self.frequency_hz > _HIGH_BAND_HZ
        return _MAX_EMF_VPP / 2.0 if high_band else _MAX_EMF_VPP


def amplitude_range(ch: ChannelState) -> tuple[float, float]:
    """Displayed amplitude range, Vpp."""
    return _MIN_EMF_VPP * ch.k, ch.max_emf_vpp * ch.k


def offset_range(ch: ChannelState) -> tuple[float, float]:
    """Displayed offset range for the present amplitude, V."""
    top = ch.max_emf_vpp * ch.k / 2.0 - ch.swing_v
    return -top, top


def frequency_range(function: str) -> tuple[float, float]:
    """Frequency range of ``function``, Hz (-221 for a function without one)."""
    top = MAX_FREQ[function]
    if top is None:
        raise ScpiError(-221, f"no frequency for {function}")
    return _MIN_FREQ, top


def check_levels(ch: ChannelState) -> None:
    """Settings conflict if the settings are outside the output's range or its voltage limit."""
    if ch.function != "DC":
        lo, hi = amplitude_range(ch)
        if not lo - _TOL <= ch.amplitude_vpp <= hi + _TOL:
            raise ScpiError(-221, f"amplitude {ch.amplitude_vpp:g} Vpp outside "
                                  f"[{lo:g}, {hi:g}] Vpp for this load and frequency")
    lo, hi = offset_range(ch)
    if not lo - _TOL <= ch.offset_v <= hi + _TOL:
        raise ScpiError(-221, f"offset {ch.offset_v:g} V with amplitude {ch.amplitude_vpp:g} Vpp "
                              f"exceeds the output range")
    if ch.limit_on and (ch.high_v > ch.limit_high_v + _TOL or ch.low_v < ch.limit_low_v - _TOL):
        raise ScpiError(-221, f"levels [{ch.low_v:g}, {ch.high_v:g}] V outside the "
                              f"voltage limit [{ch.limit_low_v:g}, {ch.limit_high_v:g}] V")


def _rms_factor(ch: ChannelState) -> float:
    return _CREST.get(ch.function, 2.0 * math.sqrt(2.0))


def to_vpp(ch: ChannelState, value: float, unit: str) -> float:
    """An amplitude in ``unit`` (VPP, VRMS, DBM) as Vpp at the load."""
    if unit == "VPP":
        return value
    if unit == "VRMS":
        return value * _rms_factor(ch)
    if math.isinf(ch.load_ohm):
        raise ScpiError(-221, "dBm needs a finite load")
    if value > 300.0:  # 10**(value/10) overflows a float long before; far out of range
        raise ScpiError(-222, "amplitude out of range")
    vrms = math.sqrt(1e-3 * ch.load_ohm * 10.0 ** (value / 10.0))
    return vrms * _rms_factor(ch)


def from_vpp(ch: ChannelState, vpp: float, unit: str) -> float:
    """An amplitude in Vpp at the load, in ``unit`` (VPP, VRMS, DBM)."""
    if unit == "VPP":
        return vpp
    vrms = vpp / _rms_factor(ch)
    if unit == "VRMS":
        return vrms
    return 10.0 * math.log10(vrms**2 / ch.load_ohm / 1e-3)


@dataclasses.dataclass(frozen=True)
class NumberSetting:
    """A numeric channel setting with a range (``FREQ``, ``PHAS``, ``DCYC``, ``WIDT``)."""

    what: str                  # command name in the error details
    name: str                  # setting name in the range errors
    field: str                 # ChannelState field
    units: dict[str, float]
    unit: str
    bounds: Callable[[ChannelState], tuple[float, float]]
    keywords: bool = False     # MINimum/MAXimum allowed

    def parse(self, ch: ChannelState, params: list[str]) -> float:
        """The value the one parameter in ``params`` sets on ``ch`` (else ScpiError)."""
        lo, hi = self.bounds(ch)
        value = scpi.parse_number(scpi.one_param(params, self.what), self.units,
                                  {"MINimum": lo, "MAXimum": hi} if self.keywords else None)
        scpi.check_range(self.name, value, lo, hi, self.unit)
        return value


FREQUENCY = NumberSetting("FREQ", "frequency", "frequency_hz", scpi.FREQ_UNITS, "Hz",
                          lambda ch: frequency_range(ch.function), keywords=True)
PHASE = NumberSetting("PHAS", "phase", "phase_deg", scpi.DEG_UNITS, "°",
                      lambda ch: (0.0, 360.0), keywords=True)
APPLY_PHASE = dataclasses.replace(PHASE, keywords=False)  # APPLy takes no MIN|MAX phase
DUTY = NumberSetting("DCYC", "duty cycle", "duty_cycle_pct", scpi.PCT_UNITS, "%",
                     lambda ch: (0.001, 99.999))
WIDTH = NumberSetting("WIDT", "pulse width", "pulse_width_s", scpi.TIME_UNITS, "s",
                      lambda ch: (16e-9, 1.0 / ch.frequency_hz))


def amplitude_emf(ch: ChannelState, value: str) -> float:
    """The open-circuit Vpp an amplitude parameter (in its or the VOLT:UNIT unit) sets."""
    lo, hi = amplitude_range(ch)
    text = value.strip().upper()
    for keyword, bound in (("MINimum", lo), ("MAXimum", hi)):
        if text in (scpi.short_form(keyword), keyword.upper()):
            vpp = bound
            break
    else:
        match = scpi.NUMBER.fullmatch(text)
        if match is None:
            raise ScpiError(-121 if text[:1].isdigit() else -224, f"amplitude {value!r}")
        if match.group(2) not in scpi.AMP_UNITS:
            raise ScpiError(-131, f"{match.group(2)!r}")
        unit, factor = scpi.AMP_UNITS[match.group(2)]
        vpp = to_vpp(ch, float(match.group(1)) * factor, unit or ch.unit)
    scpi.check_range("amplitude", vpp, lo, hi, "Vpp")
    return vpp / ch.k


def offset_emf(ch: ChannelState, value: str) -> float:
    """The open-circuit offset an offset parameter sets, V."""
    lo, hi = offset_range(ch)
    volts = scpi.parse_number(value, scpi.VOLT_UNITS, {"MINimum": lo, "MAXimum": hi})
    scpi.check_range("offset", volts, lo, hi, "V")
    return volts / ch.k
