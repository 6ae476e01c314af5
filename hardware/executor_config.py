"""The settings of one executor run (:class:`ExecutorConfig`) and how it ended
(:class:`RunResult`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybrid.checks import check_number
from hybrid.geometry import check_finite, check_positive

__all__ = ["ExecutorConfig", "RunResult"]


@dataclass(frozen=True)
class ExecutorConfig:
    """Settings of one run.

    Parameters
    ----------
    goals_mm : sequence of (x, y)
        Waypoints then the destination, world frame, mm.
    goal_headings : sequence of float, optional
        A heading per goal, world frame, rad (NaN: any; None: no goal has one); needs a
        controller that steers headings (the synthesis layout).
    arm : bool
        Drive the output; ``False`` is a dry run (output never enabled).
    max_run_time_s : float
        End the run after this long (frame time), s.
    lost_timeout_s : float
        End the run if tracking stays bad this long (frame time), s.
    frame_timeout_s : float
        Watchdog: switch the output off if no frame arrives for this long (wall
        time), s.
    frozen_timeout_s : float
        End the run if the frames' content stays identical this long (frame time), s.
    filter_alpha : float
        Exponential smoothing weight of the newest pose in (0, 1] (1: no filter).
    jump_speed_factor : float
        A pose may move at most this many times the fastest mode's speed since the
        last good pose (plus ``jump_margin_mm`` and ``jump_margin_rad``).
    jump_margin_mm, jump_margin_rad : float
        Tracking noise allowed on top of the robot's reach, mm and rad.
    motion_window_s : float
        Sliding window over which the robot's motion with the output ON is compared
        with what the commanded modes predict, s (frame time).
    motion_timeout_s : float
        End the run if the robot keeps not moving as predicted for longer than this, s
        (a gust passes; a stuck robot or a mirrored view does not).
    motion_fraction : float
        Least share of the predicted displacement and turn that must be observed.
    expected_hash : str, optional
        Refuse a controller whose content hash differs.
    fsync : bool
        Also ``os.fsync`` the log after each row (survives power loss; slower).
    """

    goals_mm: tuple[tuple[float, float], ...]
    arm: bool = False
    max_run_time_s: float = 300.0
    lost_timeout_s: float = 1.0
    frame_timeout_s: float = 2.0
    frozen_timeout_s: float = 0.5
    filter_alpha: float = 1.0
    jump_speed_factor: float = 3.0
    jump_margin_mm: float = 10.0
    jump_margin_rad: float = 0.5
    motion_window_s: float = 1.0
    motion_timeout_s: float = 3.0
    motion_fraction: float = 0.3
    expected_hash: str | None = None
    fsync: bool = False
    goal_headings: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        goals = check_finite("goals_mm", self.goals_mm)
        if goals.ndim != 2 or goals.shape[1] != 2 or len(goals) < 1:
            raise ValueError(f"goals_mm must be a list of (x, y) pairs, got shape {goals.shape}")
        object.__setattr__(self, "goals_mm", tuple((float(x), float(y)) for x, y in goals))
        if self.goal_headings is not None:
            headings = np.asarray(self.goal_headings, dtype=float).reshape(-1)
            if headings.shape != (len(goals),) or np.isinf(headings).any():
                raise ValueError(f"goal_headings must be one heading (rad, or NaN) per goal, "
                                 f"{len(goals)} of them, got {self.goal_headings!r}")
            object.__setattr__(self, "goal_headings", tuple(headings.tolist())
                               if np.isfinite(headings).any() else None)
        for name in ("max_run_time_s", "lost_timeout_s", "frame_timeout_s",
                     "frozen_timeout_s", "jump_speed_factor", "jump_margin_mm",
                     "jump_margin_rad", "motion_window_s", "motion_timeout_s"):
            check_positive(name, getattr(self, name))
        check_number("filter_alpha", self.filter_alpha, (0.0, 1.0), low_open=True)
        check_number("motion_fraction", self.motion_fraction, (0.0, 1.0))


@dataclass(frozen=True)
class RunResult:
    """How a run ended.

    Attributes
    ----------
    reason : str
        ``"done"``, ``"camera_stopped"``, ``"camera_error"``, ``"camera_timeout"``,
        ``"camera_frozen"``, ``"frame_geometry"``, ``"pose_jump"``,
        ``"motion_implausible"``, ``"tracking_lost"``, ``"instrument_error"``,
        ``"guardian_lost"``,
        ``"log_error"``, ``"max_time"``, ``"SIGINT"``, ``"SIGTERM"``, ``"check_failed"``,
        ``"internal_error"`` (an unexpected exception; ``detail`` names it).
    reached : bool
        The destination was reached.
    frames : int
        Frames processed and logged in the armed loop.
    time_s : float
        Frame time from the first to the last frame, s.
    armed : bool
        Whether the output could be driven (False: dry run).
    output_off : bool
        Whether the output was confirmed OFF at the end.
    log_path : str or None
    detail : str
        Error text, if any.
    controller_hash : str
    """

    reason: str
    reached: bool
    frames: int
    time_s: float
    armed: bool
    output_off: bool
    log_path: str | None
    detail: str = ""
    controller_hash: str = ""

    def to_dict(self) -> dict[str, Any]:
        """Return the fields as a dictionary."""
        return dataclasses.asdict(self)
