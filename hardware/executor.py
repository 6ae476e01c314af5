"""The bench executor: camera → tracker → pose → controller → generator, safely.

:class:`Executor` runs a validated :class:`hybrid.controller.Controller` (a file is
loaded with :func:`load_checked_controller`, which refuses malformed, tampered or
unexpected files) through the safety machinery of
:class:`hardware.executor_core.ExecutorCore`.  Before anything is driven, the
generator's allowed frequencies must be exactly the controller's mode frequencies.  Per
frame: track → raw pose (mm) → filtered pose → normalised pose →
:func:`hybrid.loop.control_step` (the closed-loop step the simulator runs too: guards,
DONE/SAFE, waypoints and s0, switch count) → a frequency command when the mode changes
(output ON while a drive mode is selected, OFF for SAFE).  DONE moves on to the next
waypoint, or ends the run at the last one.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hardware.calibration import normalise_pose
from hardware.camera import Frame
from hardware.executor_core import ExecutorCore
from hardware.tracker import Detection
from hybrid.controller import Controller, ModeSpec
from hybrid.controller_file import load_controller
from hybrid.loop import LoopState, Mission, control_step

__all__ = ["Executor", "load_checked_controller"]


def load_checked_controller(path: str | Path, expected_hash: str | None = None) -> Controller:
    """Load a controller file, refusing invalid, tampered or unexpected ones.

    Raises
    ------
    ValueError
        Malformed, out-of-range, hash mismatch, or a hash other than ``expected_hash``.
    """
    ctrl = load_controller(path)
    if expected_hash is not None and ctrl.content_hash != expected_hash:
        raise ValueError(f"controller {str(path)!r} has hash {ctrl.content_hash}, expected "
                         f"{expected_hash}")
    return ctrl


@dataclass
class _ControllerField:
    controller: Controller


@dataclass
class Executor(ExecutorCore, _ControllerField):
    """Runs a controller on a camera and a generator (or the digital twin's).

    Parameters
    ----------
    controller : Controller
        The validated controller (see :func:`load_checked_controller`).
    camera, generator, calibration, config, tracker, log_path, clock, on_frame, guardian
        As :class:`~hardware.executor_core.ExecutorCore`.
    """

    def __post_init__(self) -> None:
        if not isinstance(self.controller, Controller):
            raise TypeError(
                f"controller must be a Controller, got {type(self.controller).__name__}")
        super().__post_init__()
        self.warm_up()

    def warm_up(self) -> None:
        """One decision on a made-up pose, so that whatever the law loads on first use
        (the synthesis layout's compiled choice: about 0.6 s) is loaded before the
        first frame, not during it.  (A goal heading the law cannot steer is left to
        the drive check, which ends the run before anything is driven.)"""
        if self.config.goal_headings is not None and not self.controller.steers_headings:
            return
        pose = np.zeros((1, 3))
        mission = self._mission
        loop = LoopState.start(mission, pose + np.array([[-1.0, 0.0, 0.0]]))
        control_step(self.controller, mission, loop, pose)

    def _check_drive(self) -> None:
        ctrl, cfg = self.controller, self.config
        if cfg.expected_hash is not None and ctrl.content_hash != cfg.expected_hash:
            self._check_failed(f"controller hash {ctrl.content_hash} != expected "
                               f"{cfg.expected_hash}")
        if cfg.goal_headings is not None and ctrl.heading_problem is not None:
            self._check_failed(f"a goal heading: {ctrl.heading_problem}")
        wanted = sorted(ctrl.modes[m].frequency_hz for m in ctrl.mode_names)
        allowed = sorted(self.generator.config.frequencies_hz)
        if len(wanted) != len(allowed) or not np.allclose(wanted, allowed, rtol=1e-12, atol=0):
            self._check_failed(f"generator frequencies {allowed} differ from the "
                               f"controller's mode frequencies {wanted}")

    def _motion_modes(self) -> tuple[tuple[ModeSpec, ...], float]:
        return self._modes, self.controller.rmin_mm

    def _begin(self, pose_mm: NDArray[np.float64]) -> None:
        self._state.loop = LoopState.start(self._mission, self._normalised(pose_mm)[None, :])

    def _controller_hash(self) -> str:
        return self.controller.content_hash

    @functools.cached_property
    def _mission(self) -> Mission:
        """The goals in the controller's normalised frame (R_min units)."""
        headings = self.config.goal_headings
        return Mission(np.asarray(self.config.goals_mm) / self.controller.rmin_mm,
                       None if headings is None else np.asarray(headings))

    @functools.cached_property
    def _modes(self) -> tuple[ModeSpec, ...]:
        """The drive mode of each actuated mode code."""
        return tuple(self.controller.modes.values())

    @functools.cached_property
    def _frequencies(self) -> tuple[float, ...]:
        """Drive frequency of each actuated mode code, Hz."""
        return tuple(m.frequency_hz for m in self.controller.modes.values())

    def _normalised(self, pose_mm: NDArray[np.float64]) -> NDArray[np.float64]:
        return normalise_pose(pose_mm, self.controller.rmin_mm)

    def _step(self, frame: Frame, det: Detection, t_in: float) -> dict[str, Any]:
        st = self._state
        assert st.loop is not None and st.motion_check is not None
        pose_mm, refusal = self._good_pose(frame, det)
        pose = self._normalised(pose_mm) if pose_mm is not None else np.full(3, np.nan)
        decision = control_step(self.controller, self._mission, st.loop, pose[None, :])
        code = int(decision.code[0])
        st.reached = bool(decision.finished[0])
        off = code >= self.controller.automaton.done_code  # DONE and SAFE: output OFF
        command = self._send(None if off else self._frequencies[code])
        st.mode = self.controller.automaton.names[code]
        st.motion_check.command(self._modes[code] if not off and st.output_on else None)
        if refusal is not None:
            command = f"{command}; REFUSED {refusal.reason}: {refusal.detail}".lstrip("; ")
        index = int(st.loop.index[0])
        goal, obs = self.config.goals_mm[index], decision.observation
        return self._frame_row(frame, det, t_in, pose_mm, command, goal_index=index,
                               goal_x_mm=goal[0], goal_y_mm=goal[1], s=float(obs.s[0]),
                               s_ratio=float(obs.s_ratio[0]), v=float(obs.v[0]),
                               v_t=float(decision.threshold[0]) if obs.valid[0] else math.nan)
