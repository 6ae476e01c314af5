"""The executor's safety machinery, whatever decides the drive: :class:`ExecutorCore`.

A run first checks, with nothing driven yet, that what it will drive is allowed; the
log opens; the generator connects (model check, high-impedance load read back, limits
set, output OFF); the camera opens and the robot is tracked with good quality in a
first frame.  Then, per frame: track → raw pose (mm) → filtered pose → the subclass's
decision → a frequency command when it changes.  At the end the output is switched
OFF and the port closed, whatever ended the run — the goal, the end of the camera
stream, a camera failure, tracking lost for longer than ``lost_timeout_s``, an
instrument error or timeout, the maximum run time, an exception, Ctrl-C (SIGINT) or
SIGTERM (try/finally plus signal handlers).  A watchdog thread also switches the
output off if no frame arrives for ``frame_timeout_s`` of wall time (a camera that
hangs).

Every frame and pose is checked before it is used (:mod:`hardware.plausibility`); a
failed check ends the run with the output OFF and a reason of its own, the offending
frame logged as a row and saved as an image beside the log.  Every frame is appended to
a CSV log (:mod:`hardware.runlog`: whole rows, readable after ``kill -9`` or a full
disk), and the last row says why the run ended and whether the output was read back OFF.

Without ``arm=True`` the run is a *dry run*: the instrument is set up and checked,
commands are computed and logged, but the output is never switched on.
"""

from __future__ import annotations

import logging
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from hardware.calibration import Calibration
from hardware.camera import Frame, FrameSource
from hardware.executor_config import ExecutorConfig, RunResult
from hardware.generator import DG822
from hardware.generator_session import GeneratorError
from hardware.guardian import Guardian, GuardianLost
from hardware.plausibility import FrameCheck, MotionCheck, Refusal
from hardware.run_signals import Signalled, signals_raise
from hardware.runlog import END_MODE, LogError, pose_cells, save_image
from hardware.runlog import CsvLog as _CsvLog
from hardware.tracker import Detection, Tracker
from hybrid.controller import ModeSpec
from hybrid.geometry import wrap_pi
from hybrid.loop import LoopState

__all__ = ["ExecutorCore"]

log = logging.getLogger(__name__)


class _Stop(Exception):  # noqa: N818 - internal control flow, not an error
    """Internal: ends the armed loop with a reason."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(reason)
        self.reason = reason
        self.detail = detail


@dataclass
class _State:
    loop: LoopState | None = None
    mode: str = ""
    output_on: bool = False
    filtered: NDArray[np.float64] | None = None
    last_good_t: float = math.nan
    t_start: float = math.nan
    t_last: float = math.nan
    frames: int = 0
    last_frame_id: int = -1
    reached: bool = False
    frame_check: FrameCheck | None = None
    motion_check: MotionCheck | None = None


@dataclass
class ExecutorCore:
    """What every run guarantees, whatever decides the drive.

    A subclass — a dataclass whose own leading fields come from a dataclass base listed
    after this one, so that they come first — decides what to drive, through hooks:

    * :meth:`_check_drive` — before anything is connected: what it will drive is
      allowed (:meth:`_check_failed` refuses the run);
    * :meth:`_motion_modes` — what the pose checks of the run bound the motion by;
    * :meth:`_begin` — with the first good pose;
    * :meth:`_step` — per frame: check the pose, decide, drive (:meth:`_send`), and
      return the log row (:meth:`_frame_row`);
    * :meth:`_finished` — whether the run is over, and why (default: ``"done"`` once
      the destination is reached).

    :class:`hardware.executor.Executor` decides with a controller;
    :class:`hardware.sweep_executor.SweepExecutor` drives an open-loop schedule through
    the same machinery.

    Parameters
    ----------
    camera : FrameSource
        Not yet opened; the executor opens and closes it.
    generator : DG822
        Not yet connected; the executor connects and shuts it down.
    calibration : Calibration
        Pixel → world mm.
    config : ExecutorConfig
    tracker : Tracker, optional
        Defaults to a :class:`Tracker` with the default colours.
    log_path : str or Path, optional
        CSV log file (none when omitted).
    clock : callable, optional
        Wall clock for latencies and the watchdog, s.
    on_frame : callable, optional
        ``on_frame(row)`` after each logged frame (the twin uses it for truth).
    guardian : Guardian, optional
        A started :class:`~hardware.guardian.Guardian`: it gets a heartbeat every
        frame, and the run ends (``"guardian_lost"``, output OFF) when it is gone.
    """

    camera: FrameSource
    generator: DG822
    calibration: Calibration
    config: ExecutorConfig
    tracker: Tracker | None = None
    log_path: str | Path | None = None
    clock: Callable[[], float] = time.monotonic
    on_frame: Callable[[dict[str, Any]], None] | None = None
    guardian: Guardian | None = None
    _state: _State = field(init=False, repr=False, compare=False)
    _pending_stop: _Stop | None = field(init=False, repr=False, compare=False)
    _last_frame_wall: float = field(init=False, repr=False, compare=False)
    _watchdog_fired: threading.Event = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.tracker is None:
            self.tracker = Tracker(self.calibration)

    def _check_drive(self) -> None:
        """Refuse the run (:meth:`_check_failed`) unless what it drives is allowed."""
        raise NotImplementedError

    def _motion_modes(self) -> tuple[tuple[ModeSpec, ...], float]:
        """The modes that bound a pose's jump and predict the motion, and R_min in mm."""
        raise NotImplementedError

    def _begin(self, pose_mm: NDArray[np.float64]) -> None:
        """Start deciding from the first good pose (world frame, mm and rad)."""
        raise NotImplementedError

    def _step(self, frame: Frame, det: Detection, t_in: float) -> dict[str, Any]:
        """Check the pose of one frame, decide and drive; the log row of the frame."""
        raise NotImplementedError

    def _finished(self) -> tuple[str, str] | None:
        """``(reason, detail)`` once the run is over (after the frame just logged)."""
        return ("done", "") if self._state.reached else None

    def _controller_hash(self) -> str:
        """The content hash reported in :attr:`RunResult.controller_hash`."""
        return ""

    def _check_failed(self, detail: str) -> NoReturn:
        """Refuse the run before anything is driven (reason ``"check_failed"``)."""
        raise _Stop("check_failed", detail)

    def _send(self, hz: float | None) -> str:
        """Drive ``hz`` (Hz; None: output OFF); the command text.  A failure ends the run
        (``"instrument_error"``) once the present frame is logged."""
        try:
            return self._drive(hz)
        except _Stop as stop:
            self._pending_stop = stop
            return f"FAILED: {stop.detail}"

    def _frame_row(self, frame: Frame, det: Detection, t_in: float,
                   pose_mm: NDArray[np.float64] | None, command: str,
                   **cells: Any) -> dict[str, Any]:
        """The log row of a frame (``cells``: the decision's own columns, if any)."""
        st = self._state
        return {
            "frame_id": frame.frame_id, "t": frame.timestamp, "wall_time": time.time(),
            "latency_ms": 1000.0 * (self.clock() - t_in),
            **pose_cells(det.pose_mm, pose_mm), **cells,
            "mode": st.mode, "command": command,
            "frequency_hz": self.generator.frequency_hz, "output_on": int(st.output_on),
            "quality": int(det.quality), "search": det.search,
            "foot_distance_mm": det.foot_distance_mm,
        }

    def run(self) -> RunResult:
        """Check, arm, run until something ends the run, and make the output safe.

        Returns
        -------
        RunResult
            Whatever ended the run — signals (SIGINT, SIGTERM), failed checks, device
            errors, an unexpected exception (reason ``"internal_error"``) — it ends with
            a result, after the output is switched off and the end row is logged.
        """
        cfg = self.config
        self._pending_stop, self._last_frame_wall = None, 0.0
        self._watchdog_fired = threading.Event()
        modes, rmin_mm = self._motion_modes()
        self._state = _State(
            frame_check=FrameCheck(self.calibration.image_size, cfg.frozen_timeout_s),
            motion_check=MotionCheck(modes, rmin_mm, cfg.jump_speed_factor, cfg.jump_margin_mm,
                                     cfg.jump_margin_rad, cfg.motion_window_s,
                                     cfg.motion_timeout_s, cfg.motion_fraction))
        logfile = _CsvLog(None if self.log_path is None else Path(self.log_path), cfg.fsync)
        reason, detail = "done", ""
        with signals_raise() as shield:
            try:
                self._check_drive()
                try:
                    logfile.open()
                except OSError as exc:
                    raise _Stop("check_failed", f"log: {exc}") from None
                try:
                    self.generator.connect()
                except GeneratorError as exc:
                    raise _Stop("check_failed", f"generator: {exc}") from None
                try:
                    self.camera.open()
                except (OSError, RuntimeError) as exc:
                    raise _Stop("check_failed", f"camera: {exc}") from None
                first = self._first_frame(logfile)
                log.info("checks passed; %s", "ARMED" if cfg.arm else "dry run")
                with self._watchdog():
                    self._loop(first, logfile)
            except _Stop as stop:
                reason, detail = stop.reason, stop.detail
            except Signalled as sig:
                reason = "camera_timeout" if self._watchdog_fired.is_set() else sig.name
            except KeyboardInterrupt:
                reason = "camera_timeout" if self._watchdog_fired.is_set() else "SIGINT"
            except LogError as exc:
                reason, detail = "log_error", str(exc)
            except Exception as exc:
                log.exception("executor: unexpected error")
                reason, detail = "internal_error", f"{type(exc).__name__}: {exc}"
            finally:
                shield.set()  # from here on, signals are recorded, not raised
                self.generator.shutdown()
                self._close_camera()
                self._log_end(logfile, reason)
        output_off = self.generator.confirmed_off
        st = self._state
        result = RunResult(reason=reason, reached=st.reached, frames=st.frames,
                           time_s=0.0 if math.isnan(st.t_start) else st.t_last - st.t_start,
                           armed=cfg.arm, output_off=output_off,
                           log_path=None if self.log_path is None else str(self.log_path),
                           detail=detail, controller_hash=self._controller_hash())
        log.info("run ended: %s", result.to_dict())
        return result

    def _close_camera(self) -> None:
        try:
            self.camera.close()
        except Exception as exc:  # the result must still be returned
            log.error("closing the camera failed: %s", exc)

    def _log_end(self, logfile: _CsvLog, reason: str) -> None:
        """Log the end of the run as a row of its own, then close the log."""
        off = self.generator.confirmed_off
        st = self._state
        row = {"frame_id": st.last_frame_id, "t": st.t_last, "wall_time": time.time(),
               "mode": END_MODE, "output_on": 0 if off else 1,
               "frequency_hz": self.generator.frequency_hz,
               "command": f"END {reason}: OUTPUT OFF " + ("confirmed" if off
                                                         else "NOT CONFIRMED")}
        try:
            logfile.write(row)
        except LogError as exc:
            log.error("the end of the run could not be logged: %s", exc)
        finally:
            logfile.close()

    def _first_frame(self, logfile: _CsvLog) -> tuple[Frame, Detection, float]:
        frame = self._read(logfile)
        t_in = self.clock()
        assert self.tracker is not None
        det = self.tracker.track(frame.image)
        if not det.quality or det.pose_mm is None:
            raise _Stop("check_failed", "the robot is not tracked in the first frame")
        return frame, det, t_in

    def _loop(self, first: tuple[Frame, Detection, float], logfile: _CsvLog) -> None:
        frame, det, t_in = first
        st, cfg = self._state, self.config
        st.t_start = frame.timestamp
        st.last_good_t = frame.timestamp
        assert det.pose_mm is not None  # checked by _first_frame
        self._begin(det.pose_mm)
        while True:
            self._last_frame_wall = t_in
            self._pending_stop = None
            row = self._step(frame, det, t_in)
            logfile.write(row)
            st.frames += 1  # frames counts logged rows
            if self._pending_stop is not None:
                raise self._pending_stop
            if self.on_frame is not None:
                self.on_frame(row)
            if self.guardian is not None:
                try:
                    self.guardian.heartbeat()
                except GuardianLost as exc:
                    raise _Stop("guardian_lost", str(exc)) from None
            end = self._finished()
            if end is not None:
                raise _Stop(*end)
            if frame.timestamp - st.t_start > cfg.max_run_time_s:
                raise _Stop("max_time")
            if frame.timestamp - st.last_good_t > cfg.lost_timeout_s:
                raise _Stop("tracking_lost", f"no good pose for {cfg.lost_timeout_s} s")
            frame = self._read(logfile)
            if self._watchdog_fired.is_set():  # the frame came too late: the output is off
                raise _Stop("camera_timeout", f"no frame for {cfg.frame_timeout_s} s")
            t_in = self.clock()  # latency: from the frame in hand to the command sent
            assert self.tracker is not None
            det = self.tracker.track(frame.image)

    def _read(self, logfile: _CsvLog | None = None) -> Frame:
        """The next frame, checked against the calibration; a refused one is logged."""
        try:
            frame = self.camera.read()
        except OSError as exc:
            raise _Stop("camera_error", str(exc)) from None
        if frame is None:
            raise _Stop("camera_stopped", "the camera stream ended")
        st = self._state
        assert st.frame_check is not None
        refusal = st.frame_check.check(frame.image, frame.timestamp, frame.frame_id)
        if refusal is not None:
            self._refuse(frame, refusal, logfile)
        return frame

    def _refuse(self, frame: Frame, refusal: Refusal, logfile: _CsvLog | None) -> None:
        """End the run on a refused frame: save its image beside the log, log a row."""
        detail = refusal.detail
        if self.log_path is not None:
            path = Path(self.log_path)
            image_path = path.with_name(f"{path.stem}-frame{frame.frame_id}.png")
            if save_image(image_path, frame.image):
                detail += f"; image {image_path}"
        if logfile is not None:
            self._state.last_frame_id = frame.frame_id
            self._state.frames += 1  # frames counts logged rows
            logfile.write({"frame_id": frame.frame_id, "t": frame.timestamp,
                           "wall_time": time.time(), "mode": self._state.mode,
                           "output_on": int(self._state.output_on),
                           "frequency_hz": self.generator.frequency_hz,
                           "command": f"REFUSED {refusal.reason}: {detail}"})
        raise _Stop(refusal.reason, detail)

    def _good_pose(self, frame: Frame, det: Detection
                   ) -> tuple[NDArray[np.float64] | None, Refusal | None]:
        """The filtered pose of a frame (world frame, mm and rad), or None when it is
        lost or refused; and the refusal of the pose checks, if any (the run then ends
        once the frame is logged: drive nothing on it)."""
        st = self._state
        assert st.motion_check is not None
        st.t_last, st.last_frame_id = frame.timestamp, frame.frame_id
        raw = det.pose_mm if det.quality and det.pose_mm is not None else None
        if raw is not None and not np.all(np.isfinite(raw)):
            raw = None  # a pose the calibration cannot map is a lost pose
        refusal = None if raw is None else st.motion_check.check(frame.timestamp, raw)
        if refusal is not None:  # drive nothing on this pose (SAFE), then stop
            self._pending_stop = _Stop(refusal.reason, refusal.detail)
            raw = None
        if raw is not None:
            st.last_good_t = frame.timestamp
            st.filtered = self._filter(raw)
        return (st.filtered if raw is not None else None), refusal

    def _filter(self, raw: NDArray[np.float64]) -> NDArray[np.float64]:
        prev, a = self._state.filtered, self.config.filter_alpha
        if prev is None or a >= 1.0:
            return raw.copy()
        out = prev + a * (raw - prev)
        out[2] = prev[2] + a * float(wrap_pi(raw[2] - prev[2]))
        return out

    def _drive(self, hz: float | None) -> str:
        """Drive the frequency ``hz`` (Hz; None: output OFF); the command text.

        Raises
        ------
        _Stop
            ``"instrument_error"`` when the generator fails.
        """
        st, gen, cfg = self._state, self.generator, self.config
        try:
            if hz is None:
                if st.output_on:
                    gen.disable_output()
                    st.output_on = False
                    return "OUTPUT OFF"
                return ""
            parts = []
            if gen.frequency_hz is None or not math.isclose(gen.frequency_hz, hz):
                gen.set_frequency(hz)
                parts.append(f"FREQ {hz:g}")
            if not st.output_on:
                if cfg.arm:
                    gen.enable_output()
                    st.output_on = True
                    parts.append("OUTPUT ON")
                else:
                    parts.append("(dry run)")
            return " ".join(parts)
        except GeneratorError as exc:
            raise _Stop("instrument_error", str(exc)) from None

    @contextmanager
    def _watchdog(self) -> Iterator[None]:
        stop = threading.Event()
        self._watchdog_fired.clear()
        self._last_frame_wall = self.clock()
        main_id = (threading.main_thread().ident
                   if threading.current_thread() is threading.main_thread() else None)

        def watch() -> None:
            limit = self.config.frame_timeout_s
            while not stop.wait(min(0.05, limit / 4)):
                if self.clock() - self._last_frame_wall > limit:
                    log.error("watchdog: no frame for %.3g s, output OFF", limit)
                    self._watchdog_fired.set()
                    self.generator.emergency_off()
                    self._state.output_on = False
                    if main_id is not None:  # interrupts a blocking read, too
                        signal.pthread_kill(main_id, signal.SIGINT)
                    return

        thread = threading.Thread(target=watch, name="executor-watchdog", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join(timeout=1.0)

