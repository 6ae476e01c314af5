"""A controller tuned for a robot: the robot file's motions as the controller's modes.

:func:`on_robot` puts a controller on a robot file's modes (its motions ``S+``, ``S-``
and ``R`` become the modes, its R_min the controller's) and records that file in the
``[robot]`` table (:class:`hybrid.controller.RobotRecord`), which the content hash
covers.  A controller without the table (every file written before it existed) is for
no robot in particular, and keeps the hash it always had.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Final

from hybrid.controller import Controller, ModeSpec, RobotRecord, planner_modes
from hybrid.robot import Robot
from hybrid.synthesis import SynthesisLayout

__all__ = ["modes_from_robot", "on_robot"]

#: What each mode of a robot must do to be usable: (test on (u1, u2), what it must be).
_USABLE: Final[Mapping[str, tuple[Any, str]]] = MappingProxyType({
    "S+": (lambda u1, u2: u1 > 0.0, "move forward (u1 > 0)"),
    "S-": (lambda u1, u2: u1 < 0.0, "move backward (u1 < 0)"),
    "R": (lambda u1, u2: u1 > 0.0 and u2 < 0.0,
          "turn clockwise moving forward (u1 > 0, u2 < 0)"),
})


def modes_from_robot(robot: Robot) -> dict[str, ModeSpec]:
    """The modes ``S+``, ``S-`` and ``R`` of a robot: its motions of those names.

    Each becomes a :class:`~hybrid.controller.ModeSpec` with the motion's drive frequency
    (Hz), ``u1`` (the robot's R_min per second) and ``u2`` (rad/s, CCW positive).

    Parameters
    ----------
    robot : hybrid.robot.Robot
        A robot (e.g. identified on the bench, :func:`hybrid.robot_file.load_robot`).

    Raises
    ------
    ValueError
        Naming the robot file and the mode, if a motion is missing or does not do
        what its mode must (S+ forward, S- backward, R a forward clockwise arc).
    """
    # A robot built in code has no file: it is named by its name.
    label = f"robot file {robot.source!r}" if robot.source else f"robot {robot.name!r}"
    modes = {}
    for name, (usable, must) in _USABLE.items():
        motion = robot.motions.get(name)
        if motion is None:
            raise ValueError(f"{label} has no usable mode {name}: it has no motion named "
                             f"{name!r} (its motions: {', '.join(robot.motions) or 'none'})")
        if not usable(motion.u1, motion.u2):
            raise ValueError(f"{label} has no usable mode {name}: it must {must}, "
                             f"got u1 = {motion.u1:g} R_min/s, u2 = {motion.u2:g} rad/s")
        modes[name] = ModeSpec(name, motion.u1, motion.u2, motion.frequency_hz)
    return modes


def on_robot(ctrl: Controller, robot: Robot, **changes: Any) -> Controller:
    """``ctrl`` on ``robot``'s modes, recording the robot, in one construction.

    Every mode of ``ctrl`` becomes the robot's mode of that name
    (:func:`modes_from_robot`), ``rmin_mm`` becomes the robot's and ``robot`` its
    :class:`~hybrid.controller.RobotRecord`; the layout, schedule and the rest are kept.

    Parameters
    ----------
    ctrl : hybrid.controller.Controller
        A controller whose modes are among ``S+``, ``S-``, ``R``.
    robot : hybrid.robot.Robot
        The robot it is for.
    **changes
        Other :class:`~hybrid.controller.Controller` fields to set at the same time.

    Raises
    ------
    ValueError
        As :func:`modes_from_robot`, or for a mode of ``ctrl`` that is not one of these.
    """
    modes = modes_from_robot(robot)
    unknown = [n for n in ctrl.modes if n not in modes]
    if unknown:
        raise ValueError(f"controller {ctrl.name!r} has modes {unknown} that a robot file "
                         f"does not give (only {', '.join(modes)})")
    mine = {n: modes[n] for n in ctrl.modes}
    if isinstance(ctrl.layout, SynthesisLayout) and "layout" not in changes:
        from hybrid.synthesis_table import synthesis_layout

        # its table is the planner's on the robot's mode speeds (computed once, cached)
        changes["layout"] = synthesis_layout(
            planner_modes(mine), changes.get("goal_radius", ctrl.goal_radius), ctrl.layout.grid,
            hysteresis=ctrl.layout.hysteresis, spread=ctrl.layout.spread,
            dwell=ctrl.layout.dwell)
    return ctrl.replace(modes=mine, rmin_mm=robot.rmin_mm, robot=RobotRecord.of(robot),
                        **changes)
