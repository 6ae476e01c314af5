"""The ``identify`` command: a robot file from sweep logs (see :mod:`hardware.identify`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hybrid.cli import CommandResult, UsageError, add_command

__all__ = ["register"]

EXAMPLES = """
softdubins identify sweep/ --out robot.toml
softdubins identify sweep/ sweep-again/ --out robot.toml --plot response.png --json
softdubins identify deploy-20261217-101500.csv sweep/ --out robot.toml --force

Logs of one calibration only (a sweep folder's index says which); every frequency needs
30 tracked frames with the output on; the robot must show the modes S+, S- and R.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``identify`` sub-command."""
    p = add_command(subparsers, "identify",
                    "identify the robot from sweep logs: speed, slip and yaw rate per "
                    "frequency, modes, R_min, noise, latency -> a robot file",
                    EXAMPLES, _identify)
    p.add_argument("logs", nargs="+", metavar="DIR|LOG",
                   help="sweep folders (with sweep.json) or executor CSV logs")
    p.add_argument("--out", required=True, metavar="FILE", help="robot TOML file to write")
    p.add_argument("--plot", metavar="FILE",
                   help="also plot speed and yaw rate against frequency (PNG, PDF, SVG)")
    p.add_argument("--name", default="identified", help="the robot's name (default identified)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")


def _identify(args: argparse.Namespace) -> CommandResult:
    from hardware.identify import identify
    from hardware.identify_data import load_logs
    from hybrid.robot_file import save_robot

    out = Path(args.out)
    if out.exists() and not args.force:
        raise UsageError(f"--out {str(out)!r} exists; give --force to overwrite it")
    try:
        result = identify(load_logs(args.logs))
        robot = result.robot(args.name)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    save_robot(robot, out)
    data = {**result.to_dict(), "robot_file": str(out), "content_hash": robot.content_hash}
    if args.plot:
        from hardware.figures import plot_response, save

        data["plot"] = str(save(plot_response(result), args.plot))
    return CommandResult(data, _text(data))


#: A chosen mode whose speed or yaw rate is less precise than this (relative 95 %
#: half-width) gets a note.
LOOSE = 0.05


def _text(data: dict[str, Any]) -> str:
    lines = ["  freq Hz  class  speed mm/s [95 %]        slip mm/s   yaw rad/s [95 %]"]
    for row in data["response"]:
        lo, hi = row["speed_mm_s_ci"]
        ylo, yhi = row["yaw_rate_rad_s_ci"]
        lines.append(f"  {row['frequency_hz']:7.2f}  {row['class']:<5}  "
                     f"{row['speed_mm_s']:7.2f} [{lo:6.2f}, {hi:6.2f}]  "
                     f"{row['slip_mm_s']:8.2f}   {row['yaw_rate_rad_s']:7.3f} "
                     f"[{ylo:6.3f}, {yhi:6.3f}]")
    modes = ", ".join(f"{m} {v['frequency_hz']:g} Hz (u1 {v['u1']:.3f}, u2 {v['u2']:.3f})"
                      for m, v in data["modes"].items())
    noise = data["noise"]
    lo, hi = data["rmin_mm_ci"]
    lines += [f"modes: {modes}",
              f"R_min {data['rmin_mm']:.2f} mm [{lo:.2f}, {hi:.2f}]; latency "
              f"{data['latency_frames']} frame(s); noise {noise['kind']} amplitude "
              f"{noise['amplitude']:.4f} (excess kurtosis {noise['excess_kurtosis']:.2f} ± "
              f"{noise['excess_kurtosis_se']:.2f}"
              f"{'' if noise['kind_certain'] else ': the kind is uncertain'})",
              f"wrote {data['robot_file']} ({data['content_hash']})"]
    for mode, v in data["modes"].items():
        if v["half_width"] is not None and v["half_width"] > LOOSE:
            lines.append(f"note: {mode} is known to ±{100 * v['half_width']:.1f} % only "
                         f"({v['runs']} run(s) at {v['frequency_hz']:g} Hz): sweep "
                         f"{v['frequency_hz']:g} Hz again and identify all the folders "
                         "together")
    if "plot" in data:
        lines.append(f"plot {data['plot']}")
    return "\n".join(lines)
