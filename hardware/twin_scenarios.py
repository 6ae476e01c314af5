"""The digital twin's scenarios (paper §V, and bench faults) and the :class:`Faults`
that :func:`hardware.twin.run_twin` injects for the safety tests."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybrid.robot import Kick

__all__ = ["ALL_SCENARIOS", "FAULT_SCENARIOS", "SCENARIOS", "Faults", "TwinScenario"]


@dataclass(frozen=True)
class TwinScenario:
    """A bench rehearsal: start poses, goals and wind, in the controller's R_min units.

    Parameters
    ----------
    name : str
    starts : tuple of (x, y, theta)
        One run per start pose; world frame, R_min units, rad.
    goals : tuple of (x, y)
        Waypoints then destination, R_min units.
    winds : tuple of Kick
        Wind kicks added to the robot's own disturbance.
    max_run_time_s : float
    faults : Faults, optional
        What goes wrong on the bench (camera, instrument, robot) in this rehearsal.
    distractors : tuple, optional
        Objects on the floor, ``(x, y, radius, (b, g, r))`` in R_min units.
    expect : str
        What a correct executor does: ``"reach"`` the goal, or ``"stop"`` with the
        output OFF and a reason of its own.
    goal_headings : tuple of float, optional
        A heading per goal, world frame, rad (NaN: any): poses, for the synthesis
        layout.
    """

    name: str
    starts: tuple[tuple[float, float, float], ...]
    goals: tuple[tuple[float, float], ...]
    winds: tuple[Kick, ...] = ()
    max_run_time_s: float = 150.0
    faults: Faults | None = None
    distractors: tuple[tuple[float, float, float, tuple[int, int, int]], ...] = ()
    expect: str = "reach"
    goal_headings: tuple[float, ...] | None = None

    def bounds(self, margin: float = 8.0) -> tuple[float, float, float, float]:
        """Arena ``(xmin, xmax, ymin, ymax)`` around starts and goals, R_min units."""
        pts = np.array([s[:2] for s in self.starts] + list(self.goals))
        lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
        return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


SCENARIOS: dict[str, TwinScenario] = {
    "quadrants": TwinScenario(
        "quadrants",
        starts=tuple((0.0, 0.0, math.radians(a)) for a in (45.0, 135.0, 225.0, 315.0)),
        goals=((6.0, 0.0),)),
    "maze": TwinScenario(
        "maze", starts=((0.0, 0.0, math.pi / 2),),
        goals=((0.5, 4.0), (4.5, 4.5), (6.0, 0.5))),
    "dock": TwinScenario(
        "dock", starts=((0.0, 0.0, math.radians(90.0)), (0.0, 0.0, math.radians(-150.0))),
        goals=((5.0, 2.0),), goal_headings=(0.0,)),
    "maze-poses": TwinScenario(
        "maze-poses", starts=((0.0, 0.0, math.pi / 2),),
        goals=((0.5, 4.0), (4.5, 4.5), (6.0, 0.5)),
        goal_headings=(0.0, -math.pi / 2, -math.pi / 2)),
    "wind": TwinScenario(
        "wind", starts=((0.0, 0.0, 0.0),), goals=((8.0, 0.0),),
        winds=(Kick(5.0, dx=0.4, dy=1.2, dtheta=2.2), Kick(14.0, dx=0.3, dy=-1.0,
                                                           dtheta=-1.6))),
}


@dataclass(frozen=True)
class Faults:
    """Failures to inject into a twin run (frame numbers count from 0).

    Parameters
    ----------
    camera_stop_frame : int, optional
        The camera stream ends before this frame.
    camera_error_frame : int, optional
        The camera raises ``OSError`` at this frame.
    camera_hang_frame : int, optional
        Reading this frame blocks for ``hang_s`` (a hung camera).
    camera_freeze_frame : int, optional
        From this frame on the camera keeps delivering this frame's image, with
        advancing timestamps (a frozen driver); the robot goes on moving.
    crop_left_px : int, optional
        Every image loses this many columns at the left (a mis-set region of interest).
    mirror : bool, optional
        Every image is mirrored left to right (a camera set to flip its image): same
        size, so only the robot's motion can tell.
    camera_shift : tuple of int, optional
        ``(frame, dx_px, dy_px)``: from this frame on the image content is shifted by
        this many pixels (a bumped camera).
    stuck_frame : int, optional
        From this frame on the robot does not move, whatever the drive (a caught
        tether).
    hang_s : float
    occlude : tuple, optional
        ``(first_frame, last_frame, which)`` with ``which`` in front/back/both.
    instrument_timeout_on : int, optional
        The n-th frequency command (1-based, after set-up) times out.
    instrument_error_on : int, optional
        The instrument reports an error after the n-th frequency command.
    off_fails : int, optional
        This many ``:OUTP1 OFF`` commands time out once the output has been switched
        on, across reconnects (1: a glitch a reconnect survives; a large number: the
        connection is lost with the output ON).
    """

    camera_stop_frame: int | None = None
    camera_error_frame: int | None = None
    camera_hang_frame: int | None = None
    camera_freeze_frame: int | None = None
    crop_left_px: int = 0
    mirror: bool = False
    camera_shift: tuple[int, int, int] | None = None
    stuck_frame: int | None = None
    hang_s: float = 30.0
    occlude: tuple[int, int, str] | None = None
    instrument_timeout_on: int | None = None
    instrument_error_on: int | None = None
    off_fails: int = 0


#: Bench faults rehearsed on the twin (``softdubins twin --scenario NAME``): a correct
#: executor stops ``frozen`` and ``cropped`` with the output OFF and a reason of its own,
#: and pairs the feet in ``distractor`` (a red disc larger than a foot beside the path).
FAULT_SCENARIOS: dict[str, TwinScenario] = {
    "frozen": TwinScenario("frozen", starts=((0.0, 0.0, math.pi / 4),), goals=((6.0, 0.0),),
                           max_run_time_s=60.0, faults=Faults(camera_freeze_frame=45),
                           expect="stop"),
    "cropped": TwinScenario("cropped", starts=((0.0, 0.0, math.pi / 4),),
                            goals=((6.0, 0.0),), max_run_time_s=60.0,
                            faults=Faults(crop_left_px=60), expect="stop"),
    "distractor": TwinScenario("distractor", starts=((0.0, 0.0, 0.0),), goals=((6.0, 0.0),),
                               max_run_time_s=60.0,
                               distractors=((2.0, 0.9, 0.45, (40, 40, 210)),)),
}

#: Every scenario ``softdubins twin`` knows: the paper's, then the bench faults.
ALL_SCENARIOS: dict[str, TwinScenario] = {**SCENARIOS, **FAULT_SCENARIOS}
