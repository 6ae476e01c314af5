"""The ``robot`` command: write a robot file (the plant, apart from the controller).

Also holds :func:`add_robot_option` and :func:`robot_from_args`, the ``--robot FILE``
option that ``simulate``, ``stability``, ``tune`` and ``twin`` share.  Heavy modules
are imported inside the handlers, so building the parser stays light.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from hybrid.cli import CommandResult, UsageError, add_command

__all__ = ["DEFAULT_NOISE", "add_robot_option", "register", "robot_from_args"]

#: Process noise of the command line's default robot: the paper's smallest Gaussian level.
DEFAULT_NOISE = ("gauss", 0.01)

EXAMPLES = """
softdubins robot --out nominal.toml
softdubins robot --out slow.toml --speed-scale 0.8
softdubins robot --controller tuned.toml --out late.toml --latency 2 --noise uniform
softdubins robot --out wide.toml --rmin-scale 1.2 --integrator exact --json
softdubins robot --out lab.toml --rmin-mm 25 --response "5,0,0;10,-6.5,0;20,-6.5,0;25,0,0"

--response gives what the robot does at any drive frequency: rows of frequency (Hz),
speed along the heading (mm/s, + forward) and yaw rate (rad/s, CCW +), in increasing
frequency, linear between rows, standing still outside them; the robot then has no
named motions (a file from 'softdubins identify' has both).
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``robot`` sub-command."""
    p = add_command(subparsers, "robot",
                    "Write a robot file: what the robot does, apart from the controller",
                    EXAMPLES, _robot)
    p.add_argument("--controller", metavar="FILE",
                   help="start from this controller's nominal robot (default: the paper's)")
    p.add_argument("--out", required=True, metavar="FILE", help="robot TOML file to write")
    p.add_argument("--speed-scale", type=float, default=1.0, metavar="K",
                   help="every velocity and yaw rate times K (same radii; default 1)")
    p.add_argument("--rmin-scale", type=float, default=1.0, metavar="K",
                   help="every turning radius times K (yaw rates / K; default 1)")
    p.add_argument("--noise", choices=["none", "gauss", "uniform"], default=DEFAULT_NOISE[0],
                   help=f"process noise per sample (default {DEFAULT_NOISE[0]})")
    p.add_argument("--amplitude", type=float, default=DEFAULT_NOISE[1],
                   help="noise amplitude a, R_min units on x, y and rad on theta "
                        f"(default {DEFAULT_NOISE[1]})")
    p.add_argument("--latency", type=int, default=0, metavar="N",
                   help="samples between a command and the motion it selects (default 0)")
    p.add_argument("--integrator", choices=["euler", "exact"], default="euler",
                   help="eq. (20) Euler step or exact arcs (default euler)")
    p.add_argument("--name", help="the robot's name (default: derived from the controller)")
    p.add_argument("--response", metavar="F,SPEED,YAW;...",
                   help="the response table instead of the controller's modes: rows of Hz, "
                        "mm/s, rad/s (see below)")
    p.add_argument("--rmin-mm", type=float, metavar="MM",
                   help="with --response: the robot's length unit R_min, mm (default: the "
                        "controller's)")


def add_robot_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--robot FILE`` to a command that moves a robot."""
    parser.add_argument("--robot", metavar="FILE",
                        help="robot TOML file (softdubins robot): what the robot really does; "
                             "default: the controller's nominal robot")


def robot_from_args(args: argparse.Namespace) -> Any:
    """The robot of ``--robot`` (a loaded :class:`hybrid.robot.Robot`), or None."""
    if not getattr(args, "robot", None):
        return None
    from hybrid.robot_file import load_robot

    return load_robot(args.robot)


def _with_response(robot: Any, text: str, rmin_mm: float | None) -> Any:
    """``robot`` moving by the response rows of ``--response`` (no named motions)."""
    from hybrid.cli import parse_floats
    from hybrid.robot import ResponseRow

    rows = [parse_floats(part, name="--response", counts=(3,), angle_index=None)
            for part in text.split(";") if part.strip()]
    if not rows:
        raise UsageError("--response needs at least one row F,SPEED,YAW")
    try:
        table = tuple(ResponseRow(hz, speed, yaw) for hz, speed, yaw in rows)
        return robot.replace(motions={}, response=table,
                             rmin_mm=robot.rmin_mm if rmin_mm is None else rmin_mm,
                             name=f"{robot.name}-response",
                             description="moves by a response table")
    except ValueError as exc:
        raise UsageError(f"--response: {exc}") from None


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"{name} must be a finite number > 0, got {value}")
    return value


def _robot(args: argparse.Namespace) -> CommandResult:
    from hybrid.controller import paper_controller
    from hybrid.controller_file import load_controller
    from hybrid.robot import nominal_robot
    from hybrid.robot_file import save_robot

    speed = _positive("--speed-scale", args.speed_scale)
    rmin = _positive("--rmin-scale", args.rmin_scale)
    if args.latency < 0:
        raise UsageError(f"--latency must be >= 0, got {args.latency}")
    if not (math.isfinite(args.amplitude) and args.amplitude >= 0):
        raise UsageError(f"--amplitude must be a finite number >= 0, got {args.amplitude}")
    ctrl = load_controller(args.controller) if args.controller else paper_controller()
    robot = nominal_robot(ctrl, noise=args.noise, amplitude=args.amplitude,
                          latency_frames=args.latency, integrator=args.integrator)
    if args.response is not None:
        robot = _with_response(robot, args.response, args.rmin_mm)
    elif args.rmin_mm is not None:
        raise UsageError("--rmin-mm needs --response (a scaled robot: --rmin-scale)")
    if speed != 1.0 or rmin != 1.0:
        robot = robot.scaled(speed=speed, rmin=rmin)
    changed = [f"speed x{speed:g}"] * (speed != 1.0) + [f"R_min x{rmin:g}"] * (rmin != 1.0)
    if changed or args.name:
        suffix = "".join(f"-{c.replace(' ', '')}" for c in changed)
        robot = robot.replace(name=args.name or robot.name + suffix,
                              description=", ".join([robot.description, *changed]))
    path = save_robot(robot, args.out)
    out = {"path": str(path), "name": robot.name, "content_hash": robot.content_hash,
           "robot": robot.content()}
    parts = [f"{n} {m.frequency_hz:g} Hz (u1 {m.u1:g}/s, u2 {m.u2:g} rad/s)"
             for n, m in robot.motions.items()]
    if robot.response:
        rows = robot.response
        parts.append(f"response at {len(rows)} frequencies, {rows[0].frequency_hz:g}-"
                     f"{rows[-1].frequency_hz:g} Hz")
    motions = ", ".join(parts)
    text = (f"robot {path} ({robot.content_hash})\n"
            f"  {motions}\n"
            f"  noise {robot.noise} {robot.amplitude:g}, latency {robot.latency_frames} "
            f"sample(s), {robot.integrator} step, R_min {robot.rmin_mm:g} mm")
    return CommandResult(out, text)
