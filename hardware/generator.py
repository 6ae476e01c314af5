"""Driver of the RIGOL DG822 function generator that drives the HV amplifier.

The generator's channel 1 feeds a kilovolt amplifier whose input is high impedance.
The driver makes the instrument safe before anything else and keeps it so:

1. ``*IDN?`` must name a DG822 (or a listed compatible model), else nothing is sent;
2. ``*RST``, then ``*OPC?`` (wait until the reset is complete), then ``*CLS``;
3. the set-up below: output OFF, load high Z (``:OUTP1:LOAD INF``, **read back**: at
   the 50 Ω default the real output voltage is double the programmed one), the drive
   signal with the voltage limit OFF, then the limit set and switched ON;
4. frequencies are accepted only from the configured set of mode frequencies.

Set-up order
------------
The DG800 ties the voltage limit to the waveform: ``:OUTP1:VOLL:HIGH`` may not lie
below the present high level (nor ``LOW`` above the present low level), and while
the limit is ON a setting that would leave it is refused.  After ``*RST`` and the
switch to high Z the waveform is 10 Vpp (±5 V), above any limit below 5 V, so
setting the limit first, as this driver once did, is refused (or clamped) by a real
unit.  The order used is valid whatever state the instrument was left in (a reset
that restored nothing included):

a. output OFF, load high Z (both read back);
b. limit OFF, so that no level setting can conflict with an old limit;
c. sine, then the first mode frequency (the amplitude range depends on it);
d. offset 0 V, then the amplitude, then the offset: with the offset at 0 V any
   amplitude within the instrument's range is accepted, and the configured offset
   fits the configured amplitude (``GeneratorConfig`` checks
   ``|offset| + amplitude/2 <= limit_v <= 10 V``);
e. limits widened to ±10 V (HIGH first: any old LOW lies below +10 V), then
   narrowed to ``±limit_v`` (HIGH first: it stays above LOW = -10 V and at or above
   the high level; then LOW), then the limit ON.

Every setting is followed by a read-back and a check of the SCPI error queue
(``:SYST:ERR?``).  Any failure raises :class:`~hardware.generator_session.GeneratorError`
(or its subclass ``GeneratorTimeout``).  :meth:`DG822.shutdown` switches the output off,
is idempotent and never raises.  The port is opened in :meth:`DG822.connect` (or
``__enter__``), never in the constructor; the I/O is :mod:`hardware.generator_session`'s.

Commands are those of the RIGOL DG800 programming guide (``:SOURce1:FREQuency``,
``:SOURce1:VOLTage``, ``:SOURce1:VOLTage:OFFSet``, ``:OUTPut1:LOAD``,
``:OUTPut1:VOLLimit``, ``:OUTPut1[:STATe]``, ``:SYSTem:ERRor?``), in short form.
The driver runs against the real unit (``backend="@py"`` or the system VISA), the
pyvisa-sim file ``dg822.yaml`` (:func:`sim_backend`) and the TCP emulator of
:mod:`hardware.emulator` (its ``TCPIP::127.0.0.1::<port>::SOCKET`` resource with
``backend="@py"``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from importlib import resources
from typing import Any

from hardware.generator_session import GeneratorError, GeneratorSession, ResourceManagerLike
from hybrid.checks import check_number, check_text
from hybrid.geometry import check_finite, check_positive

__all__ = ["DG822", "SIM_RESOURCE", "GeneratorConfig", "on_off", "sim_backend"]

log = logging.getLogger(__name__)

#: Resource name of the simulated instrument in ``dg822.yaml``.
SIM_RESOURCE = "USB0::0x1AB1::0x0643::DG8A000000001::INSTR"

#: Models accepted by the ``*IDN?`` check.
ACCEPTED_MODELS = ("DG822",)

#: Relative tolerance of frequency and voltage read-backs.
READBACK_RTOL = 1e-6

#: A load read-back at or above this value means high impedance (the DG800 answers
#: 9.900000E+37 for INFinity), ohms.
HIGH_Z_OHMS = 9.0e37

#: The voltage limits' range into high impedance, V (the set-up widens to it first).
_LIMIT_RANGE_V = 10.0

_MAX_ERRORS = 32


def sim_backend() -> str:
    """The pyvisa backend string of the simulated DG822 shipped with the package."""
    path = resources.files("hardware").joinpath("dg822.yaml")
    return f"{path}@sim"


@dataclass(frozen=True)
class GeneratorConfig:
    """Fixed electrical settings of the drive signal.

    Parameters
    ----------
    frequencies_hz : sequence of float
        The only frequencies the generator may be set to (one per mode), Hz.
    amplitude_vpp : float
        Sine amplitude, volts peak-to-peak at the generator output (high-Z load).
    offset_v : float
        DC offset, V.
    limit_v : float
        Voltage limit: the output is clamped to ``[-limit_v, +limit_v]`` by the
        instrument, V.  The sine's extremes must lie inside it.
    timeout_s : float
        I/O timeout, s.
    """

    frequencies_hz: tuple[float, ...]
    amplitude_vpp: float = 2.0
    offset_v: float = 0.0
    limit_v: float = 5.0
    timeout_s: float = 2.0

    def __post_init__(self) -> None:
        freqs = tuple(float(f) for f in check_finite("frequencies_hz", self.frequencies_hz).ravel())
        if not freqs:
            raise ValueError("frequencies_hz must list at least one frequency")
        for f in freqs:
            check_number("frequencies_hz", f, (0.0, 25e6), low_open=True)
            if round(f, 6) != f:
                raise ValueError(f"frequencies_hz must have µHz resolution (6 decimals), got {f!r}")
        object.__setattr__(self, "frequencies_hz", freqs)
        amp = check_positive("amplitude_vpp", self.amplitude_vpp)
        offset = float(check_finite("offset_v", self.offset_v))
        limit = check_number("limit_v", self.limit_v, (0.0, 10.0), low_open=True)  # high-Z range
        if abs(offset) + amp / 2.0 > limit:
            raise ValueError(f"the sine (amplitude_vpp={amp}, offset_v={offset}) exceeds "
                             f"limit_v={limit}")
        check_positive("timeout_s", self.timeout_s)

    def allows(self, hz: float) -> bool:
        """Whether ``hz`` is one of the configured frequencies."""
        return any(math.isclose(hz, f, rel_tol=1e-12, abs_tol=0.0) for f in self.frequencies_hz)

    def to_dict(self) -> dict[str, Any]:
        """Return the settings as a dictionary."""
        return dict(vars(self), frequencies_hz=list(self.frequencies_hz))


def on_off(reply: str) -> bool | None:
    """A boolean reply: ``ON``/``1`` (the DG800 answers ``ON``/``OFF``, a SCPI-generic
    instrument ``1``/``0``) → True, ``OFF``/``0`` → False, anything else → None."""
    text = reply.strip().upper().lstrip("+")
    if text in ("ON", "1"):
        return True
    if text in ("OFF", "0"):
        return False
    return None


def _number(text: str, what: str) -> float:
    try:
        return float(text.strip())
    except ValueError:
        raise GeneratorError(f"{what}: cannot parse instrument reply {text!r}") from None


class DG822(GeneratorSession):
    """A RIGOL DG822 channel 1 as the robot's drive.

    Parameters
    ----------
    resource_name : str
        VISA resource, e.g. ``"USB0::0x1AB1::0x0643::DG8A...::INSTR"`` (the
        simulated one by default).
    config : GeneratorConfig
        Fixed amplitude, offset, limits and the allowed frequencies.
    resource_manager : object, optional
        Anything with ``open_resource(name, **kwargs)``; when omitted, a
        ``pyvisa.ResourceManager(backend)`` is made in :meth:`connect`.
    backend : str, optional
        pyvisa backend when ``resource_manager`` is omitted (the simulated DG822 by
        default; ``"@py"`` or ``""`` for real hardware, ``"@py"`` for the emulator of
        :mod:`hardware.emulator`).
    """

    def __init__(self, config: GeneratorConfig, resource_name: str = SIM_RESOURCE, *,
                 resource_manager: ResourceManagerLike | None = None,
                 backend: str | None = None) -> None:
        if not isinstance(config, GeneratorConfig):
            raise TypeError(f"config must be a GeneratorConfig, got {type(config).__name__}")
        self.config = config
        super().__init__(check_text("resource_name", resource_name), config.timeout_s)
        self._rm = resource_manager
        self._backend = backend
        self._safe_to_drive = False
        self._frequency: float | None = None
        self.idn: str | None = None
        #: Whether the last :meth:`shutdown` read the output back as OFF (or the
        #: instrument was never set up and so never driven).
        self.confirmed_off = True

    def __enter__(self) -> DG822:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    @property
    def connected(self) -> bool:
        """Whether the port is open and the instrument passed its set-up."""
        return self._res is not None and self._safe_to_drive

    @property
    def frequency_hz(self) -> float | None:
        """The last frequency set and read back, Hz."""
        return self._frequency

    def connect(self) -> None:
        """Open the port, identify the instrument and put it in a safe, known state.

        Raises
        ------
        GeneratorError
            On a wrong model, a refused setting, a wrong read-back or a timeout; the
            port is closed again (after switching the output off if the instrument
            was identified).
        """
        if self._res is not None:
            raise GeneratorError("already connected")
        rm = self._rm
        if rm is None:
            import pyvisa

            rm = pyvisa.ResourceManager(sim_backend() if self._backend is None else self._backend)
        self._manager = rm  # kept for a reconnect in shutdown()
        try:
            res: Any = rm.open_resource(self.resource_name)
        except Exception as exc:
            raise GeneratorError(f"cannot open {self.resource_name!r}: {exc}") from exc
        self._res = self._configured(res)
        self.confirmed_off = False
        try:
            self._identify()
        except BaseException:
            self._close()
            self.confirmed_off = True  # not our instrument: nothing was driven
            raise
        try:
            self._setup()
        except BaseException:
            self.shutdown()
            raise
        self._safe_to_drive = True
        log.info("DG822 ready: %s", self.idn)

    def _identify(self) -> None:
        idn = self._query("*IDN?")
        fields = [f.strip() for f in idn.split(",")]
        if len(fields) < 2 or fields[0].upper() != "RIGOL TECHNOLOGIES" \
                or fields[1].upper() not in ACCEPTED_MODELS:
            raise GeneratorError(f"instrument is not a RIGOL {'/'.join(ACCEPTED_MODELS)}: "
                                 f"*IDN? answered {idn!r}")
        self.idn = idn

    def _setup(self) -> None:
        cfg = self.config
        self._write("*RST")
        self._wait_complete("*RST")
        self._write("*CLS")
        self._check_errors("*RST/*CLS")
        self.disable_output()
        self._write(":OUTP1:LOAD INF")
        self._check_errors(":OUTP1:LOAD INF")
        if not self.load_is_high_z():
            raise GeneratorError("output load did not read back as high impedance")
        self._set_text(":OUTP1:VOLL", "OFF")
        self._set_text(":SOUR1:FUNC", "SIN")
        self._frequency = None
        self.set_frequency(cfg.frequencies_hz[0])
        self._set_number(":SOUR1:VOLT:OFFS", 0.0, "V")
        self._set_number(":SOUR1:VOLT", cfg.amplitude_vpp, "Vpp")
        self._set_number(":SOUR1:VOLT:OFFS", cfg.offset_v, "V")
        self._set_number(":OUTP1:VOLL:HIGH", _LIMIT_RANGE_V, "V")
        self._set_number(":OUTP1:VOLL:LOW", -_LIMIT_RANGE_V, "V")
        self._set_number(":OUTP1:VOLL:HIGH", cfg.limit_v, "V")
        self._set_number(":OUTP1:VOLL:LOW", -cfg.limit_v, "V")
        self._set_text(":OUTP1:VOLL", "ON")

    def _wait_complete(self, after: str) -> None:
        """``*OPC?``: block until the instrument has finished ``after`` (it answers 1)."""
        reply = self._query("*OPC?").strip().lstrip("+")
        if reply != "1":
            raise GeneratorError(f"*OPC? after {after} answered {reply!r}, expected '1'")

    def shutdown(self, attempts: int = 3) -> None:
        """Switch the output OFF and close the port.  Idempotent; never raises.

        When OFF cannot be confirmed, the port is closed, reopened and OFF sent again,
        up to ``attempts`` times in all; :attr:`confirmed_off` says how it ended.
        """
        self._safe_to_drive = False
        with self._lock:
            if self._res is None:
                return
            for attempt in range(attempts):
                if attempt and not self._reopen():
                    continue
                self.confirmed_off = self._off_confirmed()
                if self.confirmed_off:
                    break
                log.error("DG822: output OFF not confirmed (attempt %d of %d)", attempt + 1,
                          attempts)
            self._close()

    def _off_confirmed(self) -> bool:
        try:
            self._write(":OUTP1 OFF")
            state = self._query(":OUTP1?").strip().upper()
        except BaseException as exc:  # shutdown must never raise, not even on Ctrl-C
            log.error("DG822: could not confirm output OFF: %r", exc)
            return False
        if on_off(state) is not False:
            log.error("DG822 output reads %r after OFF", state)
            return False
        return True

    def emergency_off(self) -> bool:
        """Switch the output OFF from any thread (e.g. a watchdog); never raises.

        Returns whether OFF was read back.  The instrument stays connected, but no
        further output enable is accepted until the next :meth:`connect`.
        """
        self._safe_to_drive = False
        if not self._lock.acquire(timeout=self.config.timeout_s):
            log.critical("DG822 emergency off: the port is busy; output state unknown")
            return False
        try:
            if self._res is None:
                return True
            return self._off_confirmed()
        finally:
            self._lock.release()

    def set_frequency(self, hz: float) -> None:
        """Set the sine frequency to one of the configured mode frequencies.

        Parameters
        ----------
        hz : float
            Frequency, Hz; must be in ``config.frequencies_hz``.

        Raises
        ------
        ValueError
            If ``hz`` is not an allowed frequency (nothing is sent).
        GeneratorError
            If the instrument refuses it or reads back another value.
        """
        hz = float(check_finite("hz", hz))
        if not self.config.allows(hz):
            raise ValueError(f"hz={hz!r} is not one of the mode frequencies "
                             f"{self.config.frequencies_hz}")
        self._set_number(":SOUR1:FREQ", hz, "Hz")
        self._frequency = hz

    def enable_output(self) -> None:
        """Switch the output ON (only after a complete, successful :meth:`connect`)."""
        if not self.connected:
            raise GeneratorError("refusing to enable the output: the instrument is not set up")
        if not self.load_is_high_z():
            raise GeneratorError("refusing to enable the output: load is not high impedance")
        self._set_text(":OUTP1", "ON")

    def disable_output(self) -> None:
        """Switch the output OFF and confirm it (raises if it cannot be confirmed)."""
        self._set_text(":OUTP1", "OFF")

    def output_enabled(self) -> bool:
        """Query the output state."""
        state = self._query(":OUTP1?")
        value = on_off(state)
        if value is None:
            raise GeneratorError(f":OUTP1? answered {state!r}")
        return value

    def load_is_high_z(self) -> bool:
        """Query the output load setting: is it high impedance?"""
        text = self._query(":OUTP1:LOAD?").strip().upper()
        if text in ("INF", "INFINITY", "HIGHZ"):
            return True
        return _number(text, ":OUTP1:LOAD?") >= HIGH_Z_OHMS

    def errors(self) -> list[str]:
        """Drain the error queue; returns the non-zero entries."""
        found: list[str] = []
        for _ in range(_MAX_ERRORS):
            reply = self._query(":SYST:ERR?").strip()
            code = reply.split(",", 1)[0].strip().lstrip("+")
            try:
                if int(code) == 0:
                    return found
            except ValueError:
                raise GeneratorError(f":SYST:ERR? answered {reply!r}") from None
            found.append(reply)
        raise GeneratorError(f"error queue does not empty: {found[:3]}")

    def _check_errors(self, after: str) -> None:
        errs = self.errors()
        if errs:
            raise GeneratorError(f"instrument reported after {after}: {'; '.join(errs)}")

    def _set_number(self, header: str, value: float, unit: str) -> None:
        self._write(f"{header} {value:.6f}")
        self._check_errors(f"{header} {value}")
        back = _number(self._query(f"{header}?"), f"{header}?")
        if not math.isclose(back, value, rel_tol=READBACK_RTOL, abs_tol=1e-9):
            raise GeneratorError(f"{header} read back {back} {unit}, expected {value} {unit}")

    def _set_text(self, header: str, value: str) -> None:
        self._write(f"{header} {value}")
        self._check_errors(f"{header} {value}")
        back = self._query(f"{header}?").strip().upper()
        wanted = on_off(value) if value in ("ON", "OFF") else value
        if (on_off(back) if value in ("ON", "OFF") else back) != wanted:
            raise GeneratorError(f"{header} read back {back!r}, expected {value!r}")
