"""One frequency of a sweep: :class:`SweepExecutor`, an open-loop schedule in place of the
controller, with every guarantee of :class:`hardware.executor_core.ExecutorCore` (output
OFF on every ending).  Frame time counts from the run's first frame:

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

Every row's ``frequency_hz`` is the swept frequency, ``output_on`` the output's state
after the frame's command and ``mode`` the phase.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hardware.camera import Frame
from hardware.executor_core import ExecutorCore
from hardware.sweep_plan import SAME_RTOL, SweepSettings
from hardware.tracker import Detection
from hybrid.controller import ModeSpec

__all__ = ["SweepExecutor"]


@dataclass
class _SweepFrequency:
    frequency_hz: float
    settings: SweepSettings


@dataclass
class SweepExecutor(ExecutorCore, _SweepFrequency):
    """One frequency of a sweep: OFF, ON at the frequency, OFF, through the executor's
    safety machinery (see the module docstring).

    Parameters
    ----------
    frequency_hz : float
        The frequency of this run, one of ``settings.frequencies_hz``, Hz.
    settings : SweepSettings
    generator : DG822
        Not yet connected; its configuration must allow exactly ``frequency_hz``.
    calibration : Calibration
        Pixel → world mm; its ``image_size`` is the view whose border stops the drive.
    config : ExecutorConfig
        The safety settings (timeouts, jump margins, filter, ``arm``); its
        ``goals_mm`` and motion-check settings are not used.
    camera, tracker, log_path, clock, on_frame, guardian
        As :class:`~hardware.executor_core.ExecutorCore`.
    """

    _tail_from: float | None = field(default=None, init=False, repr=False)
    _edge: str = field(default="", init=False, repr=False)
    _over: bool = field(default=False, init=False, repr=False)

    def __post_init__(self) -> None:
        if not any(math.isclose(self.frequency_hz, f, rel_tol=SAME_RTOL)
                   for f in self.settings.frequencies_hz):
            raise ValueError(f"frequency_hz {self.frequency_hz!r} is not one of the sweep's "
                             f"{list(self.settings.frequencies_hz)}")
        super().__post_init__()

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

    def _motion_modes(self) -> tuple[tuple[ModeSpec, ...], float]:
        # A jump is bounded by the fastest mode's speed, u1 × rmin_mm, and yaw rate: one mode
        # of unit speed with rmin_mm = max_speed_mm_s.  No mode is ever commanded.
        s = self.settings
        return (ModeSpec("reach", 1.0, s.max_yaw_rate_rad_s, 1.0),), s.max_speed_mm_s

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
        return self._frame_row(frame, det, t_in, pose_mm,
                               "; ".join(p for p in (command, *notes) if p))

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
