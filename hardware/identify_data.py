"""What robot identification reads and returns: the logs, the settings, the estimates.

:func:`load_logs` reads executor logs (or a sweep folder through its ``sweep.json``);
:class:`IdentifyConfig` holds the thresholds of :func:`hardware.identify.identify`;
:class:`Estimate`, :class:`FrequencyResponse`, :class:`NoiseEstimate` and
:class:`Identification` are its results, and :meth:`Identification.robot` makes a
robot file of them.  The estimation itself, and the model of a log it rests on, is in
:mod:`hardware.identify`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from hardware.runlog import RunLog, read_log
from hybrid.checks import check_int, check_number, file_hash
from hybrid.robot import Motion, ResponseRow, Robot

__all__ = [
    "SWEEP_INDEX",
    "Z95",
    "Estimate",
    "FrequencyResponse",
    "Identification",
    "IdentifyConfig",
    "LogSource",
    "NoiseEstimate",
    "load_logs",
]

#: File name of a sweep's index in its folder.
SWEEP_INDEX: Final = "sweep.json"
#: The two-sided 95 % quantile of the normal distribution.
Z95: Final = 1.959963984540054


@dataclass(frozen=True)
class LogSource:
    """One executor log and what is known of where it came from.

    Parameters
    ----------
    path : Path
    sha256 : str
        ``"sha256:<hex>"`` of the file's bytes.
    calibration_hash : str or None
        Content hash of the calibration the run used (from a sweep index), None if
        unknown (a log given on its own).
    log : RunLog
    """

    path: Path
    sha256: str
    calibration_hash: str | None
    log: RunLog = field(repr=False)


def load_logs(paths: Iterable[str | Path]) -> list[LogSource]:
    """The logs of sweep folders (with a ``sweep.json`` index) and of single CSV files.

    Raises
    ------
    ValueError
        One line naming the file: not a log, a torn or malformed row, a log that differs
        from its index's hash, a folder without an index, or logs of different
        calibrations mixed.
    OSError
        A file cannot be read.
    """
    sources: list[LogSource] = []
    for given in paths:
        path = Path(given)
        if path.is_dir():
            sources += _sweep_logs(path)
        elif path.is_file():
            sources.append(LogSource(path, file_hash(path), None, read_log(path)))
        else:
            raise ValueError(f"{str(path)!r}: no such log file or sweep folder")
    if not sources:
        raise ValueError("no logs given")
    calibrations = sorted({s.calibration_hash for s in sources if s.calibration_hash})
    if len(calibrations) > 1:
        raise ValueError(f"the logs come from {len(calibrations)} different calibrations "
                         f"({', '.join(c[:19] for c in calibrations)}): identify each "
                         "calibration's logs on their own")
    return sources


def _sweep_logs(folder: Path) -> list[LogSource]:
    index_path = folder / SWEEP_INDEX
    if not index_path.is_file():
        raise ValueError(f"{str(folder)!r} has no {SWEEP_INDEX}: not a sweep folder "
                         "(give its CSV logs one by one)")
    try:
        index = json.loads(index_path.read_text())
        runs = index["runs"]
        calibration = (index.get("calibration") or {}).get("content_hash")
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"{str(index_path)!r} is not a sweep index: {exc}") from None
    out = []
    for run in runs:
        if not run.get("log"):
            continue  # a run that ended before its log was opened
        path = folder / str(run["log"])
        digest = file_hash(path)
        indexed = str(run.get("log_sha256")).removeprefix("sha256:")
        if digest.removeprefix("sha256:") != indexed:
            raise ValueError(f"{str(path)!r} differs from its sweep index (sha256 "
                             f"{digest[7:19]}..., index {indexed[:12]}...): it was changed "
                             "after the sweep")
        out.append(LogSource(path, digest, calibration, read_log(path)))
    return out


@dataclass(frozen=True)
class IdentifyConfig:
    """Settings of the identification.

    Parameters
    ----------
    min_frames : int
        Least tracked, driven increments a frequency needs.
    max_latency_frames : int
        Largest latency considered, frames.
    outlier_sd : float
        A pose this many robust standard deviations off the midpoint of its
        neighbours is dropped as a bad frame.
    z_moving : float
        Standard errors by which a speed or yaw rate must differ from zero to count as
        motion (3.29: two-sided 0.1 %).
    min_speed_mm_s, min_yaw_rate_rad_s : float
        Smallest speed (mm/s) and yaw rate (rad/s) that count as motion.
    """

    min_frames: int = 30
    max_latency_frames: int = 5
    outlier_sd: float = 8.0
    z_moving: float = 3.29
    min_speed_mm_s: float = 0.5
    min_yaw_rate_rad_s: float = 0.02

    def __post_init__(self) -> None:
        check_int("min_frames", self.min_frames, 3)
        check_int("max_latency_frames", self.max_latency_frames, 0, 100)
        for name in ("outlier_sd", "z_moving", "min_speed_mm_s", "min_yaw_rate_rad_s"):
            check_number(name, getattr(self, name), (0.0, math.inf), low_open=True)


@dataclass(frozen=True)
class Estimate:
    """An estimate with its standard error and 95 % interval."""

    value: float
    se: float

    @property
    def ci(self) -> tuple[float, float]:
        """The 95 % interval ``(lo, hi)`` (normal, ±1.96 standard errors)."""
        return (self.value - Z95 * self.se, self.value + Z95 * self.se)

    def differs_from_zero(self, z: float, least: float) -> bool:
        """Whether ``|value|`` exceeds both ``z`` standard errors and ``least``."""
        return abs(self.value) > max(z * self.se, least)


@dataclass(frozen=True)
class FrequencyResponse:
    """What the robot did at one drive frequency.

    Attributes
    ----------
    frequency_hz : float
    increments : int
        Driven increments used (tracked, not dropped).
    speed, slip : Estimate
        Along and across the heading (left positive), mm/s.
    yaw : Estimate
        Yaw rate, rad/s, counter-clockwise positive.
    label : str
        Class (see the module docstring).
    logs : tuple of str
        Names of the logs it was measured in.
    """

    frequency_hz: float
    increments: int
    speed: Estimate
    slip: Estimate
    yaw: Estimate
    label: str
    logs: tuple[str, ...]

    def relative_half_width(self, config: IdentifyConfig | None = None) -> float | None:
        """The widest relative 95 % half-width, ``1.96·se / |value|``, of the speed and
        the yaw rate, each counted when it moves (differs from zero as in the classes);
        None when neither does."""
        cfg = config or IdentifyConfig()
        widths = [Z95 * est.se / abs(est.value)
                  for est, least in ((self.speed, cfg.min_speed_mm_s),
                                     (self.yaw, cfg.min_yaw_rate_rad_s))
                  if est.differs_from_zero(cfg.z_moving, least)]
        return max(widths, default=None)

    def to_dict(self) -> dict[str, Any]:
        """Plain data: values, intervals, class."""
        return {"frequency_hz": self.frequency_hz, "class": self.label,
                "increments": self.increments,
                "speed_mm_s": self.speed.value, "speed_mm_s_ci": list(self.speed.ci),
                "slip_mm_s": self.slip.value, "slip_mm_s_ci": list(self.slip.ci),
                "yaw_rate_rad_s": self.yaw.value, "yaw_rate_rad_s_ci": list(self.yaw.ci)}


@dataclass(frozen=True)
class NoiseEstimate:
    """Per-frame process noise: kind, amplitude (as a robot file's), per component.

    Attributes
    ----------
    kind : {"gauss", "uniform"}
    amplitude : float
        In R_min units on x, y and rad on θ, per frame (robot file convention).
    process_sd : dict of str to float
        Process noise standard deviation per frame: ``x``, ``y`` in mm, ``theta`` rad.
    measurement_sd : dict of str to float
        Tracking noise standard deviation per pose, same units.
    excess_kurtosis : float
        Of the process noise, pooled over the components (gauss 0, uniform -1.2).
    excess_kurtosis_se : float
        Its standard error (``sqrt(24/n)`` per component, divided by the process share of
        the increments' variance squared): when tracking noise dominates the increments
        the kind cannot be told apart, and :attr:`kind_certain` is False.
    """

    kind: str
    amplitude: float
    process_sd: Mapping[str, float]
    measurement_sd: Mapping[str, float]
    excess_kurtosis: float
    excess_kurtosis_se: float

    @property
    def kind_certain(self) -> bool:
        """Whether the kind is 2 standard errors nearer its value than the other kind's."""
        return abs(self.excess_kurtosis + 0.6) > 2.0 * self.excess_kurtosis_se

    def to_dict(self) -> dict[str, Any]:
        """Plain data."""
        return {"kind": self.kind, "amplitude": self.amplitude,
                "process_sd": dict(self.process_sd),
                "measurement_sd": dict(self.measurement_sd),
                "excess_kurtosis": self.excess_kurtosis,
                "excess_kurtosis_se": self.excess_kurtosis_se, "kind_certain": self.kind_certain}


@dataclass(frozen=True)
class Identification:
    """Everything :func:`identify` found (see :meth:`robot` for the robot file)."""

    response: tuple[FrequencyResponse, ...]
    modes: Mapping[str, FrequencyResponse]
    rmin: Estimate
    noise: NoiseEstimate
    latency_frames: int
    sample_time_s: float
    sources: tuple[LogSource, ...] = field(repr=False)

    def evidence(self) -> dict[str, Any]:
        """What the result rests on: each log's name, hash and frame count."""
        calibration = next((s.calibration_hash for s in self.sources if s.calibration_hash),
                           None)
        return {"method": "softdubins identify", "calibration": calibration or "unknown",
                "logs": [{"file": s.path.name, "sha256": s.sha256, "frames": s.log.frames}
                         for s in self.sources]}

    def robot(self, name: str = "identified") -> Robot:
        """The identified robot: modes at the chosen frequencies, the response table,
        noise, latency, R_min (its length unit) and the evidence."""
        r = self.rmin.value
        motions = {m: Motion(fr.frequency_hz, fr.speed.value / r, fr.yaw.value)
                   for m, fr in self.modes.items()}
        rows = tuple(ResponseRow(fr.frequency_hz, fr.speed.value, fr.yaw.value, fr.label)
                     for fr in self.response)
        return Robot(motions, r, noise=self.noise.kind, amplitude=self.noise.amplitude,
                     latency_frames=self.latency_frames, response=rows,
                     evidence=self.evidence(), name=name,
                     description=f"identified from {len(self.sources)} log(s)")

    def to_dict(self) -> dict[str, Any]:
        """The command line's result (``identify --json``), without the file fields."""
        r = self.rmin.value
        modes = {m: {"frequency_hz": fr.frequency_hz, "u1": fr.speed.value / r,
                     "u2": fr.yaw.value, "speed_mm_s": fr.speed.value,
                     "speed_mm_s_ci": list(fr.speed.ci), "yaw_rate_rad_s": fr.yaw.value,
                     "yaw_rate_rad_s_ci": list(fr.yaw.ci),
                     "half_width": fr.relative_half_width(), "runs": len(fr.logs)}
                 for m, fr in self.modes.items()}
        return {"rmin_mm": r, "rmin_mm_ci": list(self.rmin.ci), "modes": modes,
                "noise": self.noise.to_dict(), "latency_frames": self.latency_frames,
                "sample_time_s": self.sample_time_s,
                "response": [fr.to_dict() for fr in self.response],
                "logs": self.evidence()["logs"]}
