"""Frequency sweeps: drive a list of frequencies, one executor run each, and index the logs.

``softdubins sweep`` drives the robot at each frequency of a list for a dwell time and
logs every frame, so that the logs can become a robot file (``identify``).  Each
frequency is one run of :class:`SweepExecutor`: the executor's own safety machinery
(:class:`hardware.executor.ExecutorCore` — checks before anything is driven, frame
checks, the watchdog, SIGINT/SIGTERM, one CSV row per frame in the executor's log
format, the guardian's heartbeat, output OFF on every ending) with an open-loop
schedule in place of the controller.  Frame time counts from the run's first frame:

1. ``LEAD`` — ``off_before_s`` with the output OFF (the frequency already set), so
   that the start of the motion can be seen (identification counts the frames from
   the command to the motion);
2. ``DRIVE`` — ``dwell_s`` with the output ON at the frequency (a dry run logs
   ``(dry run)`` and never switches it on);
3. ``TAIL`` — ``off_after_s`` with the output OFF; then the run ends (``"done"``).

The drive stops early — output OFF at once, then ``off_after_s`` of OFF frames,
reason ``"view_edge"`` — when a tracked foot comes within ``edge_margin_px`` of the
border of the calibrated image (its ``image_size``), before the robot leaves the view.
Without a good pose the output is OFF (mode ``SAFE``, as the controller's) and back ON
when the robot is seen again; a run without a good pose for ``lost_timeout_s`` ends
as any run does.

Pose checks: the controller's executor also checks that the robot moves as the
commanded modes predict; a sweep drives frequencies whose response is what it
measures, so that comparison is off.  The pose-jump bound stays, from a configured
maximum speed: a pose may move at most ``jump_speed_factor × max_speed_mm_s`` and
turn at most ``jump_speed_factor × max_yaw_rate_rad_s`` per second since the last
good pose, plus the bench's ``jump_margin_mm`` and ``jump_margin_rad``.  The frame
checks (size, format, frozen content) are the executor's.  The generator of a run
allows exactly that run's frequency, and nothing else can be set.

An armed sweep drives a frequency again (the robot put back first) while its speed or
yaw rate, estimated from all its runs so far, has a relative 95 % half-width above
:attr:`SweepSettings.precision` (the noise pooled over the sweep's runs, as
``identify`` pools it), up to :attr:`SweepSettings.max_runs` runs: a slow mode
needs more driving than a fast one for the same relative precision, and cannot get it
from one longer run once the view's edge stops it.

Every row's ``frequency_hz`` is the swept frequency, ``output_on`` the output's state
after the frame's command and ``mode`` the phase.  Each run's log is
``sweep-<f>Hz.csv``, ``sweep-<f>Hz-run2.csv``, ... (:meth:`SweepSettings.log_name`) in
the output folder;
``sweep.json`` (:class:`SweepIndex`, schema :data:`SWEEP_SCHEMA`) lists the runs with
the SHA-256 of their logs and is rewritten atomically after every run, so an
interrupted sweep keeps what it recorded.  The sweep stops after a run that did not
end cleanly (``"done"`` or ``"view_edge"`` with OFF confirmed).

Between frequencies the robot is put back: on the bench by the operator (the caller's
``before`` callback), on the twin (:class:`TwinRig`) at the centre of the view with a
random heading, as an operator would.  The twin's robot moves by
:meth:`hybrid.robot.Robot.motion_at` at whatever the instrument is set to; the pose
at frame k reflects the drive state set after frame k-1.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from hardware.bench import Bench
from hardware.calibration import Calibration, scale_calibration
from hardware.camera import Frame, FrameSource, SyntheticSource
from hardware.executor import ExecutorConfig, ExecutorCore, RunResult
from hardware.generator import DG822, SIM_RESOURCE, sim_backend
from hardware.guardian import Guardian, start_guardian
from hardware.identify import measure_response
from hardware.identify_data import load_logs
from hardware.plausibility import MotionCheck
from hardware.render import RenderNoise, RobotRenderer
from hardware.runlog import pose_cells, read_log
from hardware.tracker import Detection, Tracker
from hardware.twin import InstrumentProbe, instrument_backend
from hybrid.checks import check_int, check_number, content_hash, file_hash
from hybrid.controller import DEFAULT_SAMPLE_TIME, ModeSpec
from hybrid.plant import Plant
from hybrid.robot import Robot

__all__ = [
    "CLEAN_REASONS",
    "INDEX_NAME",
    "MAX_FREQUENCIES",
    "SWEEP_SCHEMA",
    "BenchRig",
    "SweepExecutor",
    "SweepIndex",
    "SweepRun",
    "SweepSettings",
    "TwinRig",
    "calibration_record",
    "check_frequencies",
    "parse_frequencies",
    "prepare_out_dir",
    "run_sweep",
    "twin_calibration",
]

log = logging.getLogger(__name__)

SWEEP_SCHEMA: Final = "softdubins-sweep/1"
#: The index file in a sweep's folder.
INDEX_NAME: Final = "sweep.json"
#: Most frequencies one sweep drives.
MAX_FREQUENCIES: Final = 200
#: Run endings after which the sweep goes on (with the output confirmed OFF).
CLEAN_REASONS: Final = ("done", "view_edge")
#: Frequencies closer than this (relative) are the same frequency (as a robot's motions).
_SAME_RTOL: Final = 1e-6
#: ExecutorConfig needs a goal; a sweep has none and its executor never reads it.
_NO_GOAL: Final = ((0.0, 0.0),)
#: The twin's view: this many of the robot's R_min across, mm per R_min.
_TWIN_VIEW_RMIN: Final = 16.0


# ------------------------------------------------------------------ frequencies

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
        if any(math.isclose(f, g, rel_tol=_SAME_RTOL) for g in freqs[:i]):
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
        for name, bounds in (("dwell_s", (0.0, 3600.0)), ("off_before_s", (0.0, 60.0)),
                             ("off_after_s", (0.0, 60.0)), ("max_speed_mm_s", (0.0, 1e4)),
                             ("max_yaw_rate_rad_s", (0.0, 10.0))):
            object.__setattr__(self, name, check_number(name, getattr(self, name), bounds,
                                                        low_open=True))
        object.__setattr__(self, "edge_margin_px",
                           check_number("edge_margin_px", self.edge_margin_px, (0.0, 1e4)))
        object.__setattr__(self, "precision",
                           check_number("precision", self.precision, (0.0, 1.0)))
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
        return {"dwell_s": self.dwell_s, "off_before_s": self.off_before_s,
                "off_after_s": self.off_after_s, "edge_margin_px": self.edge_margin_px,
                "max_speed_mm_s": self.max_speed_mm_s,
                "max_yaw_rate_rad_s": self.max_yaw_rate_rad_s, "precision": self.precision,
                "max_runs": self.max_runs}


# --------------------------------------------------------------------- executor

@dataclass
class SweepExecutor(ExecutorCore):
    """One frequency of a sweep: OFF, ON at the frequency, OFF, through the executor's
    safety machinery (see the module docstring).

    Parameters
    ----------
    frequency_hz : float
        The frequency of this run, one of ``settings.frequencies_hz``, Hz.
    settings : SweepSettings
    camera : FrameSource
        Not yet opened; the executor opens and closes it.
    generator : DG822
        Not yet connected; its configuration must allow exactly ``frequency_hz``.
    calibration : Calibration
        Pixel → world mm; its ``image_size`` is the view whose border stops the drive.
    config : ExecutorConfig
        The safety settings (timeouts, jump margins, filter, ``arm``); its
        ``goals_mm`` and motion-check settings are not used.
    tracker : Tracker, optional
        Defaults to a :class:`Tracker` with the default colours.
    log_path : str or Path, optional
        CSV log file.
    clock : callable, optional
        Wall clock for latencies and the watchdog, s.
    on_frame : callable, optional
        ``on_frame(row)`` after each logged frame.
    guardian : Guardian, optional
        A started guardian: a heartbeat every frame (see :class:`~hardware.executor.Executor`).
    """

    frequency_hz: float
    settings: SweepSettings
    camera: FrameSource
    generator: DG822
    calibration: Calibration
    config: ExecutorConfig
    tracker: Tracker | None = None
    log_path: str | Path | None = None
    clock: Callable[[], float] = time.monotonic
    on_frame: Callable[[dict[str, Any]], None] | None = None
    guardian: Guardian | None = None
    _tail_from: float | None = field(default=None, init=False, repr=False)
    _edge: str = field(default="", init=False, repr=False)
    _over: bool = field(default=False, init=False, repr=False)

    def __post_init__(self) -> None:
        if not any(math.isclose(self.frequency_hz, f, rel_tol=_SAME_RTOL)
                   for f in self.settings.frequencies_hz):
            raise ValueError(f"frequency_hz {self.frequency_hz!r} is not one of the sweep's "
                             f"{list(self.settings.frequencies_hz)}")
        if self.tracker is None:
            self.tracker = Tracker(self.calibration)

    # ---------------------------------------------------------------- hooks

    def _check_drive(self) -> None:
        allowed = self.generator.config.frequencies_hz
        if len(allowed) != 1 or not math.isclose(allowed[0], self.frequency_hz, rel_tol=1e-12,
                                                 abs_tol=0.0):
            self._check_failed(f"generator frequencies {list(allowed)} are not exactly this "
                               f"sweep run's {self.frequency_hz:g} Hz")
        if self.settings.run_s > self.config.max_run_time_s:
            self._check_failed(f"a run lasts {self.settings.run_s:g} s, longer than "
                               f"max_run_time_s {self.config.max_run_time_s:g} s")
        width, height = self.calibration.image_size
        if 2 * self.settings.edge_margin_px >= min(width, height):
            self._check_failed(f"edge_margin_px {self.settings.edge_margin_px:g} leaves no "
                               f"view in the {width}x{height} px image")

    def _new_motion_check(self) -> MotionCheck:
        # MotionCheck bounds a jump by its fastest mode's speed, u1 × rmin_mm, and yaw rate:
        # one mode of unit speed with rmin_mm = max_speed_mm_s bounds it by the sweep's
        # maximum speed.  No mode is ever commanded (command(None) on every frame), so the
        # comparison with the motion the modes predict never runs.
        cfg, s = self.config, self.settings
        reach = ModeSpec("reach", 1.0, s.max_yaw_rate_rad_s, 1.0)
        return MotionCheck((reach,), s.max_speed_mm_s, cfg.jump_speed_factor,
                           cfg.jump_margin_mm, cfg.jump_margin_rad, cfg.motion_window_s,
                           cfg.motion_timeout_s, cfg.motion_fraction)

    def _begin(self, pose_mm: NDArray[np.float64]) -> None:
        del pose_mm  # open loop
        self._tail_from, self._edge, self._over = None, "", False

    def _finished(self) -> tuple[str, str] | None:
        if not self._over:
            return None
        return ("view_edge", self._edge) if self._edge else ("done", "")

    def _step(self, frame: Frame, det: Detection, t_in: float) -> dict[str, Any]:
        st, s = self._state, self.settings
        assert st.motion_check is not None
        pose_mm, refusal = self._good_pose(frame, det)
        notes = []
        if self._tail_from is None:
            edge = self._near_edge(det)
            if edge is not None:
                self._tail_from, self._edge = frame.timestamp, edge
                notes.append(f"view edge: {edge}")
            elif frame.timestamp - st.t_start >= s.off_before_s + s.dwell_s:
                self._tail_from = frame.timestamp
        if self._tail_from is not None:
            phase, hz = "TAIL", None
            self._over = frame.timestamp - self._tail_from >= s.off_after_s
        elif frame.timestamp - st.t_start < s.off_before_s:
            phase, hz = "LEAD", None
        elif pose_mm is None:
            phase, hz = "SAFE", None
        else:
            phase, hz = "DRIVE", self.frequency_hz
        command = self._send(hz)
        st.mode = phase
        st.motion_check.command(None)  # open loop: nothing predicts the motion
        if refusal is not None:
            notes.append(f"REFUSED {refusal.reason}: {refusal.detail}")
        return self._row(frame, det, t_in, pose_mm, "; ".join(p for p in (command, *notes) if p))

    # ---------------------------------------------------------------- helpers

    def _near_edge(self, det: Detection) -> str | None:
        """Why the tracked robot is at the border of the view, or None."""
        if not det.quality:
            return None
        width, height = self.calibration.image_size
        margin = self.settings.edge_margin_px
        for name, px in (("front", det.front_px), ("back", det.back_px)):
            if px is None:
                continue
            u, v = px
            if min(u, v, width - 1 - u, height - 1 - v) < margin:
                return (f"the {name} foot at ({u:.0f}, {v:.0f}) px is within {margin:g} px "
                        f"of the border of the {width}x{height} px view")
        return None

    def _row(self, frame: Frame, det: Detection, t_in: float,
             pose_mm: NDArray[np.float64] | None, command: str) -> dict[str, Any]:
        st = self._state
        return {
            "frame_id": frame.frame_id, "t": frame.timestamp, "wall_time": time.time(),
            "latency_ms": 1000.0 * (self.clock() - t_in),
            **pose_cells(det.pose_mm, pose_mm),
            "mode": st.mode, "command": command,
            "frequency_hz": self.generator.frequency_hz, "output_on": int(st.output_on),
            "quality": int(det.quality), "search": det.search,
            "foot_distance_mm": det.foot_distance_mm,
        }


# ------------------------------------------------------------------------ index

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
        What ended the run (:attr:`hardware.executor.RunResult.reason`, or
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


# ------------------------------------------------------------------------- rigs

@dataclass
class _Rig:
    """What drives one frequency: the executor run, with its guardian when armed.

    Parameters
    ----------
    settings : SweepSettings
    bench : Bench
        Drive signal (amplitude, offset, limit), tracker and executor settings.
    arm : bool
        Drive the output (False: dry runs).
    guardian : bool
        When armed, watch each run with a guardian process (started before the
        executor connects, as ``deploy --arm``).
    on_frame : callable, optional
        ``on_frame(row)`` after every logged frame.
    stop_requested : callable, optional
        Checked once the guardian is up, right before the run: true skips the run.
    """

    settings: SweepSettings
    bench: Bench
    arm: bool = False
    guardian: bool = True
    on_frame: Callable[[dict[str, Any]], None] | None = None
    stop_requested: Callable[[], bool] | None = None

    def __post_init__(self) -> None:
        self.bench.generator_config(self.settings.frequencies_hz)  # every frequency allowed

    def _execute(self, hz: float, camera: FrameSource, generator: DG822,
                 calibration: Calibration, log_path: Path, backend: str,
                 **extra: Any) -> SweepRun | None:
        config = ExecutorConfig(goals_mm=_NO_GOAL, arm=self.arm, **self.bench.executor_settings())
        record = log_path.with_suffix(".guardian.log")
        guardian = (start_guardian(generator.resource_name, backend, record)
                    if self.arm and self.guardian else None)
        guardian_off = True
        try:
            if self.stop_requested is not None and self.stop_requested():
                return None
            executor = SweepExecutor(hz, self.settings, camera, generator, calibration, config,
                                     tracker=Tracker(calibration, self.bench.tracker_config()),
                                     log_path=log_path, on_frame=self.on_frame,
                                     guardian=guardian)
            result = executor.run()
        finally:  # released if OFF was confirmed, else it takes over now
            if guardian is not None:
                guardian_off = guardian.finish(generator.confirmed_off)
        if guardian is not None:
            extra["guardian"] = {"record": record.name, "output_off": guardian_off}
        return SweepRun.from_result(hz, result, **extra)


@dataclass
class BenchRig(_Rig):
    """The real bench (or its simulated DG822): a new camera source per frequency.

    Parameters
    ----------
    calibration : Calibration
    camera : callable
        Returns a new, unopened frame source.
    """

    calibration: Calibration = field(kw_only=True)
    camera: Callable[[], FrameSource] = field(kw_only=True)

    def __call__(self, index: int, hz: float, log_path: Path) -> SweepRun | None:
        """Drive frequency ``hz`` (number ``index`` of the sweep), logging to ``log_path``."""
        del index
        bench = self.bench
        backend = sim_backend() if bench.simulated else bench.backend
        generator = DG822(bench.generator_config((hz,)),
                          SIM_RESOURCE if bench.simulated else bench.resource, backend=backend)
        return self._execute(hz, self.camera(), generator, self.calibration, log_path, backend)


def twin_calibration(robot: Robot, image_size: tuple[int, int] = (960, 720),
                     view_mm: float | None = None) -> Calibration:
    """The twin's top-down camera: ``view_mm`` across (default 16 of the robot's R_min),
    the world origin at the centre of the image."""
    width, height = image_size
    across = _TWIN_VIEW_RMIN * robot.rmin_mm if view_mm is None else view_mm
    return scale_calibration(across / width, image_size, origin_px=(width / 2, height / 2))


@dataclass
class TwinRig(_Rig):
    """The digital twin: before each frequency the robot is put back at the centre of the
    view with a random heading (from ``seed``), as an operator would.

    Parameters
    ----------
    robot : Robot
        What the robot does at each frequency (:meth:`~hybrid.robot.Robot.motion_at`).
    calibration : Calibration, optional
        Default :func:`twin_calibration`.
    sample_time_s : float
        The frame period, s.
    seed : int
        Headings, the robot's process noise (seed + k for frequency k) and image noise.
    instrument : str, optional
        Resource of a running :mod:`hardware.emulator`; the in-process simulated DG822
        by default (no guardian can watch that one: ``guardian`` is then off).
    render_noise : RenderNoise, optional
    """

    robot: Robot = field(kw_only=True)
    calibration: Calibration | None = None
    sample_time_s: float = DEFAULT_SAMPLE_TIME
    seed: int = 0
    instrument: str | None = None
    render_noise: RenderNoise = field(default_factory=RenderNoise)
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.robot, Robot):
            raise TypeError(f"robot must be a Robot, got {type(self.robot).__name__}")
        if self.calibration is None:
            self.calibration = twin_calibration(self.robot)
        check_number("sample_time_s", self.sample_time_s, (1e-4, 10.0))
        self._rng = np.random.default_rng(self.seed)
        if self.instrument is None:
            self.guardian = False

    @property
    def centre_mm(self) -> tuple[float, float]:
        """The centre of the view, world frame, mm."""
        assert self.calibration is not None
        width, height = self.calibration.image_size
        x, y = self.calibration.pixel_to_world([width / 2, height / 2])
        return float(x), float(y)

    def __call__(self, index: int, hz: float, log_path: Path) -> SweepRun | None:
        """Put the robot back, then drive frequency ``hz`` (number ``index``)."""
        assert self.calibration is not None
        robot, cal, dt = self.robot, self.calibration, self.sample_time_s
        x, y = self.centre_mm
        start = (x, y, float(self._rng.uniform(-math.pi, math.pi)))
        plant = Plant(robot, [x / robot.rmin_mm, y / robot.rmin_mm, start[2]], dt,
                      seed=self.seed + index)
        resource, backend = instrument_backend(self.instrument)
        generator = DG822(self.bench.generator_config((hz,)), resource, backend=backend)
        with InstrumentProbe(self.instrument) as probe:
            def pose_at(t: float, k: int) -> NDArray[np.float64]:
                del t
                if k > 0:  # the drive set after frame k-1 moves the robot to frame k
                    on, set_hz = probe.state()
                    plant.step(on, set_hz)
                return plant.pose_mm

            camera = SyntheticSource(RobotRenderer(cal, noise=self.render_noise), pose_at,
                                     dt=dt, seed=self.seed + index)
            return self._execute(hz, camera, generator, cal, log_path, backend, start_mm=start)


# ------------------------------------------------------------------------ sweep

def run_sweep(index: SweepIndex, rig: Callable[[int, float, Path], SweepRun | None], *,
              before: Callable[[int, float, int], bool] | None = None,
              after: Callable[[int, SweepRun], bool] | None = None) -> SweepIndex:
    """Drive every frequency of ``index.settings`` in order, each until its estimate
    meets the precision target or for ``max_runs`` runs.

    The index is written first (no runs yet) and after every run.  The sweep stops
    after a run that did not end cleanly (:attr:`SweepRun.clean`), when ``before``
    returns false, when ``after`` returns true, or when the rig skips a run.

    Parameters
    ----------
    index : SweepIndex
        Where the logs go and what is recorded (its folder prepared by
        :func:`prepare_out_dir`).
    rig : callable
        ``rig(n, hz, log_path)`` drives run number n (counted over the whole sweep,
        from 0) at frequency ``hz``: a :class:`BenchRig` or a :class:`TwinRig`.
    before : callable, optional
        ``before(n, hz, run)`` before run number n, the ``run``-th of ``hz`` (the
        operator puts the robot back); false ends the sweep.
    after : callable, optional
        ``after(n, record)`` once run number n is recorded; true ends the sweep.

    Returns
    -------
    SweepIndex
        The same index, with its runs.
    """
    index.write()
    settings = index.settings
    n = 0
    for hz in settings.frequencies_hz:
        for repeat in range(1, settings.max_runs + 1):
            if before is not None and not before(n, hz, repeat):
                log.info("sweep: ended before %g Hz", hz)
                return index
            run = _drive(index, rig, n, hz, repeat)
            if run is None:
                return index
            if (after is not None and after(n, run)) or not run.clean:
                return index
            n += 1
            if run.half_width is None or run.half_width <= settings.precision:
                break
    index.finished = True
    index.write()
    return index


def _drive(index: SweepIndex, rig: Callable[[int, float, Path], SweepRun | None], n: int,
           hz: float, repeat: int) -> SweepRun | None:
    """Run number n, the ``repeat``-th of ``hz``: driven, measured (armed, clean) and
    recorded; None when the rig skipped it."""
    settings = index.settings
    run = rig(n, hz, index.out_dir / settings.log_name(hz, repeat))
    if run is None:
        log.info("sweep: ended before %g Hz was driven", hz)
        return None
    run = replace(run, run=repeat)
    if index.armed and run.clean and settings.precision > 0:
        run = replace(run, half_width=_half_width(index, run))
    index.add(run)
    log.info("sweep: %g Hz run %d %s (%d frames, output %s, half-width %s)", hz, repeat,
             run.reason, run.frames, "OFF" if run.output_off else "NOT CONFIRMED OFF",
             "-" if run.half_width is None else f"{100 * run.half_width:.1f} %")
    return run


def _half_width(index: SweepIndex, run: SweepRun) -> float | None:
    """The relative 95 % half-width of ``run``'s frequency from its runs so far (``run``
    not yet in the index), the noise pooled over every clean run of the sweep as
    :func:`hardware.identify.identify` pools it; None when it does not move or cannot
    be measured."""
    logs = [r.log for r in (*index.runs, run) if r.log and r.clean]
    try:
        response = measure_response(load_logs(index.out_dir / name for name in logs))
        return response[run.frequency_hz].relative_half_width()
    except (OSError, ValueError) as exc:
        log.info("sweep: %g Hz not measured after run %d: %s", run.frequency_hz,
                    run.run, exc)
        return None
