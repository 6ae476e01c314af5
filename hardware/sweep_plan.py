"""What a sweep drives: its frequencies (:func:`parse_frequencies`,
:func:`check_frequencies`) and its settings (:class:`SweepSettings`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, Final

from hybrid.checks import check_int, check_number

__all__ = ["MAX_FREQUENCIES", "SAME_RTOL", "SweepSettings", "check_frequencies",
           "parse_frequencies"]

#: Most frequencies one sweep drives.
MAX_FREQUENCIES: Final = 200
#: Frequencies closer than this (relative) are the same frequency (as a robot's motions).
SAME_RTOL: Final = 1e-6


def parse_frequencies(text: str) -> tuple[float, ...]:
    """The frequencies of ``"START:STOP:STEP"`` (STOP included) or ``"F1,F2,..."``, Hz.

    Raises
    ------
    ValueError
        Naming the text: not numbers, not finite, a step <= 0, a stop below the
        start, or what :func:`check_frequencies` refuses.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"needs START:STOP:STEP or F1,F2,... (Hz), got {text!r}")
    if ":" not in text:
        return check_frequencies([_number(p, text) for p in text.split(",")])
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(f"a range is START:STOP:STEP (Hz), got {text!r}")
    start, stop, step = (_number(p, text) for p in parts)
    if step <= 0:
        raise ValueError(f"the step must be > 0 Hz, got {step:g} in {text!r}")
    if stop < start:
        raise ValueError(f"the stop {stop:g} Hz lies below the start {start:g} Hz in {text!r}")
    steps = (stop - start) / step
    if not steps < MAX_FREQUENCIES:
        raise ValueError(f"{text!r} gives more than {MAX_FREQUENCIES} frequencies")
    count = math.floor(steps + 1e-9) + 1
    return check_frequencies([round(start + k * step, 6) for k in range(count)])


def _number(part: str, text: str) -> float:
    try:
        value = float(part)
    except ValueError:
        raise ValueError(f"{part.strip()!r} is not a number in {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{part.strip()!r} is not a finite number in {text!r}")
    return value


def check_frequencies(frequencies_hz: Sequence[float]) -> tuple[float, ...]:
    """A sweep's frequencies, checked: 1 to :data:`MAX_FREQUENCIES` finite values > 0 Hz,
    none listed twice (relative tolerance 1e-6); the order is kept.

    The generator's own limits (range, resolution) are checked by
    :meth:`hardware.bench.Bench.generator_config`.

    Raises
    ------
    ValueError
        Naming the offending value.
    """
    freqs = [check_number("frequencies_hz", f) for f in frequencies_hz]
    if not freqs:
        raise ValueError("a sweep needs at least one frequency")
    if len(freqs) > MAX_FREQUENCIES:
        raise ValueError(f"{len(freqs)} frequencies, more than {MAX_FREQUENCIES}")
    for i, f in enumerate(freqs):
        if f <= 0:
            raise ValueError(f"frequencies must be > 0 Hz, got {f:g}")
        if any(math.isclose(f, g, rel_tol=SAME_RTOL) for g in freqs[:i]):
            raise ValueError(f"{f:g} Hz is listed twice")
    return tuple(freqs)


@dataclass(frozen=True)
class SweepSettings:
    """What a sweep drives and when it stops a frequency early.

    Parameters
    ----------
    frequencies_hz : sequence of float
        The frequencies, in the order driven, Hz (see :func:`check_frequencies`).
    dwell_s : float
        Time with the output ON in each run, s (frame time); at the paper's noise level
        (0.01 R_min and 0.01 rad per frame) 20 s measures a fast mode's speed or yaw rate
        within about 5 %, a slow one needs more runs (``precision``).
    off_before_s, off_after_s : float
        Time with the output OFF before switching it ON and after switching it OFF,
        s (frame time).
    edge_margin_px : float
        Stop a frequency when a tracked foot comes within this many pixels of the
        border of the calibrated image, px (0: never).
    max_speed_mm_s : float
        Fastest the robot can move at any frequency, mm/s (bounds pose jumps).
    max_yaw_rate_rad_s : float
        Fastest it can turn, rad/s (bounds heading jumps), at most 10.
    precision : float
        Target of a frequency's relative 95 % half-width (0.04: ±4 %): an armed sweep
        drives a frequency again while the speed or yaw rate it moves by, estimated
        from all its runs (:func:`hardware.identify.measure_response`), is less
        precise; 0: one run each.  A frequency that does not move is not repeated.
    max_runs : int
        Most runs of one frequency, 1 to 20.
    """

    frequencies_hz: tuple[float, ...]
    dwell_s: float = 20.0
    off_before_s: float = 0.5
    off_after_s: float = 0.5
    edge_margin_px: float = 40.0
    max_speed_mm_s: float = 50.0
    max_yaw_rate_rad_s: float = 2.0
    precision: float = 0.04
    max_runs: int = 3

    def __post_init__(self) -> None:
        object.__setattr__(self, "frequencies_hz", check_frequencies(self.frequencies_hz))
        for name, bounds, low_open in (
                ("dwell_s", (0.0, 3600.0), True), ("off_before_s", (0.0, 60.0), True),
                ("off_after_s", (0.0, 60.0), True), ("max_speed_mm_s", (0.0, 1e4), True),
                ("max_yaw_rate_rad_s", (0.0, 10.0), True), ("edge_margin_px", (0.0, 1e4), False),
                ("precision", (0.0, 1.0), False)):
            object.__setattr__(self, name, check_number(name, getattr(self, name), bounds,
                                                        low_open=low_open))
        check_int("max_runs", self.max_runs, 1, 20)

    @property
    def run_s(self) -> float:
        """Frame time of one run, OFF before, ON and OFF after, s."""
        return self.off_before_s + self.dwell_s + self.off_after_s

    def log_name(self, frequency_hz: float, run: int = 1) -> str:
        """The log file of a frequency's run, e.g. ``sweep-030.000Hz.csv`` for the first
        and ``sweep-030.000Hz-run2.csv`` for the second (µHz digits when a frequency of
        the sweep needs them)."""
        d = 3 if all(round(f, 3) == f for f in self.frequencies_hz) else 6
        again = "" if run == 1 else f"-run{run}"
        return f"sweep-{frequency_hz:0{4 + d}.{d}f}Hz{again}.csv"

    def to_dict(self) -> dict[str, Any]:
        """The settings but the frequencies."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "frequencies_hz"}
