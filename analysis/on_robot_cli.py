"""The ``compare`` command: controllers on one robot, in mm and s (:mod:`analysis.on_robot`)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from hybrid.cli import CommandResult, UsageError, add_command, check_at_least

__all__ = ["register"]

EXAMPLES = """
softdubins compare paper.toml tuned-on-robot.toml --robot robot.toml
softdubins compare tuned.toml lab.toml --robot robot.toml --starts 200 --runs 20 --seed 7 --json

Every controller runs from the same random starts (goal at the origin, start 1.5-15 of
the robot's R_min away, any heading) to the same goal under the robot's own noise, the
same noise for the same run; each stops at its own goal radius.  The first controller is
the reference of the paired time ratio.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``compare`` sub-command."""
    p = add_command(subparsers, "compare",
                    "compare controllers on one robot file: reach rate and time to the goal "
                    "from the same starts under the same noise", EXAMPLES, _compare)
    p.add_argument("controllers", nargs="+", metavar="CONTROLLER",
                   help="controller files ('paper' for the paper's controller)")
    p.add_argument("--robot", required=True, metavar="FILE",
                   help="the robot file they run on (what the robot really does)")
    p.add_argument("--starts", type=int, default=100, help="random starts (default 100)")
    p.add_argument("--runs", type=int, default=20, help="noisy runs per start (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts and the noise")
    p.add_argument("--time-limit", type=float, default=180.0, metavar="S",
                   help="time limit of every run, s (default 180)")
    p.add_argument("--goal-radius-mm", type=float, metavar="MM",
                   help="every controller stops within this distance of the goal, mm "
                        "(default: each its own goal radius, which differ in mm when their "
                        "R_min do)")


def _compare(args: argparse.Namespace) -> CommandResult:
    from analysis.on_robot import compare_on_robot
    from hybrid.controller import paper_controller
    from hybrid.controller_file import load_controller
    from hybrid.robot_file import load_robot

    check_at_least(("--starts", args.starts, 1), ("--runs", args.runs, 1),
                   ("--seed", args.seed, 0))
    if not (math.isfinite(args.time_limit) and 0 < args.time_limit <= 1e5):
        raise UsageError(f"--time-limit must be in (0, 100000] s, got {args.time_limit}")
    radius = args.goal_radius_mm
    if radius is not None and not (math.isfinite(radius) and radius > 0):
        raise UsageError(f"--goal-radius-mm must be a finite number > 0, got {radius}")
    robot = load_robot(args.robot)
    stems = [given if given == "paper" else Path(given).stem for given in args.controllers]
    controllers = []
    for given, stem in zip(args.controllers, stems, strict=True):
        ctrl = paper_controller() if given == "paper" else load_controller(given)
        if radius is not None:
            ctrl = ctrl.replace(goal_radius=radius / ctrl.rmin_mm)
        # a row is named by its file's stem, by its path where two stems are the same
        controllers.append((stem if stems.count(stem) == 1 else given, ctrl))
    res = compare_on_robot(controllers, robot, starts=args.starts, runs=args.runs,
                           seed=args.seed, time_limit_s=args.time_limit)
    data = res.to_dict()
    return CommandResult(data, _text(data))


def _text(data: dict[str, Any]) -> str:
    robot = data["robot"]
    lines = [f"on robot {robot['name']!r} ({robot['path']}): {data['starts']} starts x "
             f"{data['runs_per_start']} runs, time limit {data['time_limit_s']:g} s, seed "
             f"{data['seed']}",
             "  controller            reach [95 % CI]            mean s  median s  goal r mm"]
    for row in data["rows"]:
        lo, hi = row["reach_ci"]
        lines.append(f"  {row['name']:<20}  {row['reach_rate']:.4f} [{lo:.4f}, {hi:.4f}]  "
                     f"{row['mean_time_s']:7.1f}  {row['median_time_s']:8.1f}  "
                     f"{row['goal_radius_mm']:9.2f}")
    for key, ratio in data["paired_time_ratio"].items():
        lines.append(f"  paired time ratio {key}: {ratio:.3f} (runs both reach)")
    return "\n".join(lines)
