"""A sweep's record in its folder (:func:`prepare_out_dir`): ``sweep.json``
(:class:`SweepIndex`, schema :data:`SWEEP_SCHEMA`) lists the runs (:class:`SweepRun`)
with the SHA-256 of their logs (``sweep-<f>Hz.csv``, ``sweep-<f>Hz-run2.csv``, ...:
:meth:`hardware.sweep_plan.SweepSettings.log_name`) and is rewritten atomically after
every run, so an interrupted sweep keeps what it recorded."""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from hardware.calibration import Calibration
from hardware.executor_config import RunResult
from hardware.runlog import read_log
from hardware.sweep_plan import SweepSettings
from hybrid.checks import content_hash, file_hash

__all__ = ["CLEAN_REASONS", "INDEX_NAME", "SWEEP_SCHEMA", "SweepIndex", "SweepRun",
           "calibration_record", "prepare_out_dir"]

log = logging.getLogger(__name__)

SWEEP_SCHEMA: Final = "softdubins-sweep/1"
#: The index file in a sweep's folder.
INDEX_NAME: Final = "sweep.json"
#: Run endings after which the sweep goes on (with the output confirmed OFF).
CLEAN_REASONS: Final = ("done", "view_edge")


@dataclass(frozen=True)
class SweepRun:
    """One frequency of a sweep, as the index records it.

    Attributes
    ----------
    frequency_hz : float
    log : str
        The log's file name, relative to the sweep's folder.
    log_sha256 : str or None
        SHA-256 of the log file (hex, as ``sha256sum`` prints it); None without a file.
    frames : int
        Logged frames (the end row not counted).
    reason : str
        What ended the run (:attr:`hardware.executor_config.RunResult.reason`, or
        ``"view_edge"``).
    output_off : bool
        The output was read back OFF at the end.
    detail : str
    time_s : float
        Frame time from the first to the last frame, s.
    start_mm : tuple of float, optional
        Twin: where the robot was put back, ``(x, y, theta)`` (world frame, mm, rad).
    guardian : mapping, optional
        ``{"record", "output_off"}`` when a guardian watched the run.
    run : int
        Which run of its frequency, from 1.
    half_width : float, optional
        The frequency's relative 95 % half-width from its runs so far
        (:meth:`hardware.identify_data.FrequencyResponse.relative_half_width`); None when
        not measured (a dry run, no motion, or too few frames).
    """

    frequency_hz: float
    log: str
    log_sha256: str | None
    frames: int
    reason: str
    output_off: bool
    detail: str = ""
    time_s: float = 0.0
    start_mm: tuple[float, float, float] | None = None
    guardian: Mapping[str, Any] | None = None
    run: int = 1
    half_width: float | None = None

    @property
    def stopped_early(self) -> bool:
        """The drive stopped at the edge of the view."""
        return self.reason == "view_edge"

    @property
    def clean(self) -> bool:
        """The run ended as planned (or at the view's edge) with the output OFF."""
        return self.reason in CLEAN_REASONS and self.output_off

    @classmethod
    def from_result(cls, frequency_hz: float, result: RunResult, **extra: Any) -> SweepRun:
        """The record of an executor run (its log file hashed)."""
        path = None if result.log_path is None else Path(result.log_path)
        digest = (file_hash(path).removeprefix("sha256:")
                  if path is not None and path.is_file() else None)
        return cls(frequency_hz, "" if path is None else path.name, digest, result.frames,
                   result.reason, result.output_off, result.detail, result.time_s, **extra)

    def to_dict(self) -> dict[str, Any]:
        """The index entry (``start_mm`` and ``guardian`` only when known)."""
        out: dict[str, Any] = {
            "frequency_hz": self.frequency_hz, "log": self.log, "log_sha256": self.log_sha256,
            "frames": self.frames, "reason": self.reason, "output_off": self.output_off,
            "stopped_early": self.stopped_early, "detail": self.detail,
            "time_s": self.time_s, "run": self.run, "half_width": self.half_width}
        if self.start_mm is not None:
            out["start_mm"] = list(self.start_mm)
        if self.guardian is not None:
            out["guardian"] = dict(self.guardian)
        return out


class SweepIndex:
    """``sweep.json``: what the sweep drove and where its logs are, rewritten atomically
    (a temporary file renamed over it) after every run.

    Parameters
    ----------
    out_dir : Path
        The sweep's folder.
    settings : SweepSettings
    armed : bool
    twin : bool
    robot : mapping, optional
        The twin's robot, ``{"path", "content_hash", "name"}``; None on the bench.
    calibration : mapping
        ``{"path", "content_hash"}`` (:func:`calibration_record`).
    sample_time_s : float, optional
        The frame period, s; None: measured from the logs (median frame interval).
    bench : mapping, optional
        ``{"path", "content_hash"}`` of the bench file.
    seed : int, optional
        The twin's seed.
    """

    def __init__(self, out_dir: Path, settings: SweepSettings, *, armed: bool, twin: bool,
                 robot: Mapping[str, Any] | None, calibration: Mapping[str, Any],
                 sample_time_s: float | None = None, bench: Mapping[str, Any] | None = None,
                 seed: int | None = None) -> None:
        self.out_dir = Path(out_dir)
        self.settings = settings
        self.armed, self.twin, self.seed = armed, twin, seed
        self.robot = None if robot is None else dict(robot)
        self.calibration = dict(calibration)
        self.bench = None if bench is None else dict(bench)
        self._sample_time_s = sample_time_s
        self._intervals: list[float] = []
        self.runs: list[SweepRun] = []
        #: Set by :func:`run_sweep` when it went through every frequency.
        self.finished = False

    @property
    def path(self) -> Path:
        """The index file."""
        return self.out_dir / INDEX_NAME

    @property
    def frames(self) -> int:
        """Logged frames of every run."""
        return sum(r.frames for r in self.runs)

    @property
    def output_off(self) -> bool:
        """Every run confirmed the output OFF."""
        return all(r.output_off for r in self.runs)

    @property
    def complete(self) -> bool:
        """The sweep went through every frequency and every run ended cleanly."""
        return self.finished and all(r.clean for r in self.runs)

    @property
    def sample_time_s(self) -> float | None:
        """The frame period: given, or the median frame interval of the logs, s."""
        if self._sample_time_s is not None:
            return self._sample_time_s
        return float(np.median(self._intervals)) if self._intervals else None

    def add(self, run: SweepRun) -> None:
        """Record a run and rewrite the index."""
        self.runs.append(run)
        if self._sample_time_s is None and run.log_sha256 is not None:
            try:
                t = read_log(self.out_dir / run.log)["t"]
                self._intervals += np.diff(t[np.isfinite(t)]).tolist()
            except (OSError, ValueError) as exc:  # the index is written all the same
                log.error("sweep: frame times of %s unreadable: %s", run.log, exc)
        self.write()

    def to_dict(self) -> dict[str, Any]:
        """The index (and the ``--json`` result of ``softdubins sweep``)."""
        return {
            "schema": SWEEP_SCHEMA, "out": str(self.out_dir),
            "frequencies_hz": list(self.settings.frequencies_hz),
            "dwell_s": self.settings.dwell_s, "armed": self.armed, "twin": self.twin,
            "robot": self.robot, "calibration": self.calibration, "bench": self.bench,
            "seed": self.seed, "sample_time_s": self.sample_time_s,
            "settings": self.settings.to_dict(),
            "runs": [r.to_dict() for r in self.runs], "frames": self.frames,
            "output_off": self.output_off, "complete": self.complete,
        }

    def write(self) -> Path:
        """Write the index atomically; returns its path."""
        tmp = self.path.with_name(f".{INDEX_NAME}.tmp")
        data = json.dumps(self.to_dict(), indent=2, allow_nan=False).encode() + b"\n"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, self.path)
        return self.path


def prepare_out_dir(out_dir: str | Path, *, force: bool = False) -> Path:
    """The sweep's folder: created, or existing and empty (any folder with ``force``).

    Raises
    ------
    ValueError
        The path is a file, or a folder that is not empty (it holds an earlier
        sweep, or other files) and ``force`` is false.
    """
    path = Path(out_dir)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{str(path)!r} is a file, not a folder")
    if path.is_dir() and not force and any(path.iterdir()):
        what = ("holds an earlier sweep (sweep.json)" if (path / INDEX_NAME).exists()
                else "is not empty")
        raise ValueError(f"{str(path)!r} {what}")
    path.mkdir(parents=True, exist_ok=True)
    return path


def calibration_record(calibration: Calibration, path: str | Path | None) -> dict[str, Any]:
    """``{"path", "content_hash"}`` of a calibration (path None: made in code)."""
    return {"path": None if path is None else str(path),
            "content_hash": content_hash(calibration.to_dict())}
