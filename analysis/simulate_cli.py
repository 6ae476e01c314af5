"""The ``simulate`` command: Monte Carlo of the closed loop (paper §IV-C, Fig. 8–9).

Kept apart from :mod:`analysis.cli` so that the command's options and text live
with one concept; :func:`register` is called from there.  Heavy modules are
imported inside the handler.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from hybrid.cli import (
    LAYOUT_CHOICES,
    CommandResult,
    UsageError,
    add_command,
    parse_floats,
    status,
)
from hybrid.robot_cli import DEFAULT_NOISE, add_robot_option, robot_from_args

__all__ = ["JSON_KEYS", "register"]

#: Keys of ``simulate --json``.
JSON_KEYS = ("runs", "reach_rate", "reach_rate_ci", "mean_time", "mean_switches", "layout",
             "goal_radius", "time_limit", "robot")


#: Runs whose trajectories are kept for ``--plot`` (the swept region).
PLOT_RUNS = 400

EXAMPLES = """
softdubins simulate --start 0,0,0.5236 --goal 10,0
softdubins simulate --start 0,0,0.5236 --goal 10,0 --runs 5000 --amplitude 0.02 --json
softdubins simulate --start 0,0,-45 --deg --goal 10,0 --layout rsminus --plot fig8.png
softdubins simulate --start 0,0,0 --goal 10,0 --waypoints "3,3;6,-3" --noise uniform
softdubins simulate --start 0,0,0.5236 --goal 10,0 --controller ctrl.toml --seed 7
softdubins simulate --start 0,0,30 --deg --goal 10,0 --robot slow.toml --runs 2000 --json
softdubins simulate --start 0,0,120 --deg --goal 6,2,-90 --layout synthesis
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` sub-command."""
    p = add_command(subparsers, "simulate",
                    "Monte Carlo of the sampled-data closed loop under state noise", EXAMPLES,
                    _simulate)
    p.add_argument("--start", required=True, metavar="X,Y,THETA",
                   help="start pose, R_min units, heading CCW from +x (rad, or deg with --deg)")
    p.add_argument("--goal", required=True, metavar="X,Y[,PHI]",
                   help="goal position, R_min units; PHI: a goal heading (rad, or deg with "
                        "--deg) to arrive at within the controller's heading tolerance (the "
                        "synthesis layout)")
    p.add_argument("--waypoints", metavar="X,Y[,PHI];...",
                   help="intermediate goals visited first, in order (s0 reset at each)")
    p.add_argument("--layout", choices=LAYOUT_CHOICES,
                   help="guard layout: paper (Table III literally), rsminus (back toward "
                        "goal -> S-), forward (no reversing); default: the controller's, or paper")
    p.add_argument("--controller", metavar="FILE", help="controller TOML file to use")
    add_robot_option(p)
    p.add_argument("--noise", choices=["none", "gauss", "uniform"],
                   help="process noise per step: a*N(0,1) or a*U[-1,1] (default: the robot's; "
                        f"{DEFAULT_NOISE[0]} without --robot)")
    p.add_argument("--amplitude", type=float,
                   help="noise amplitude a, R_min units and rad (default: the robot's; "
                        f"{DEFAULT_NOISE[1]} without --robot; 0: noise-free)")
    p.add_argument("--runs", type=int, default=1000, help="number of runs (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--goal-radius", type=float,
                   help="reach radius, R_min units (default: the controller's, 0.25)")
    p.add_argument("--time-limit", type=float,
                   help="seconds (default 4 x (mission length / slowest speed + one full turn))")
    p.add_argument("--integrator", choices=["euler", "exact"],
                   help="eq. (20) Euler step or exact arcs (default: the robot's; euler)")
    p.add_argument("--deg", action="store_true", help="start and goal headings in degrees")
    p.add_argument("--plot", metavar="FILE",
                   help="draw nominal, typical noisy and swept region (paper Fig. 8)")


def _waypoints(text: str | None, degrees: bool) -> list[list[float]] | None:
    """``"x,y[,phi];..."``: waypoints, a heading (rad, or deg) to pass some of them at."""
    if not text:
        return None
    return [parse_floats(part, name="--waypoints", counts=(2, 3), degrees=degrees)
            for part in text.split(";") if part.strip()]


def _controller(args: argparse.Namespace) -> Any:
    from hybrid.controller import paper_controller
    from hybrid.controller_file import load_controller

    changes: dict[str, Any] = {}
    if args.layout:
        changes["layout"] = args.layout
    if args.goal_radius is not None:
        if not (math.isfinite(args.goal_radius) and args.goal_radius > 0):
            raise UsageError(f"--goal-radius must be a finite number > 0, got {args.goal_radius}")
        changes["goal_radius"] = args.goal_radius
    if args.controller:
        base = load_controller(args.controller)
        return base.replace(**changes) if changes else base
    return paper_controller(**changes)


def _check(args: argparse.Namespace) -> None:
    from hybrid.stream import MAX_STREAMED_RUNS

    if not 1 <= args.runs <= MAX_STREAMED_RUNS:
        raise UsageError(f"--runs must be in [1, {MAX_STREAMED_RUNS:.0e}], got {args.runs}")
    if args.amplitude is not None and not (math.isfinite(args.amplitude)
                                           and args.amplitude >= 0):
        raise UsageError(f"--amplitude must be a finite number >= 0, got {args.amplitude}")
    if args.time_limit is not None and not (math.isfinite(args.time_limit)
                                            and args.time_limit > 0):
        raise UsageError(f"--time-limit must be a finite number > 0, got {args.time_limit}")


def _robot(args: argparse.Namespace, ctrl: Any) -> Any:
    """The robot of the run: ``--robot`` (or the default nominal robot) with the
    ``--noise``, ``--amplitude`` and ``--integrator`` given on the command line."""
    from hybrid.robot import nominal_robot

    robot = robot_from_args(args)
    if robot is None:
        robot = nominal_robot(ctrl, noise=DEFAULT_NOISE[0], amplitude=DEFAULT_NOISE[1])
    changes: dict[str, Any] = {}
    if args.noise is not None:
        changes["noise"] = args.noise
    if args.amplitude is not None:
        changes["amplitude"] = args.amplitude
    if args.integrator is not None:
        changes["integrator"] = args.integrator
    return robot.replace(**changes) if changes else robot


def _check_scale(args: argparse.Namespace, ctrl: Any, points: dict[str, list[float]],
                 angles: dict[str, list[float]]) -> None:
    """Coordinates, headings (rad) and a time limit the simulator can represent, or one
    usage line."""
    from hybrid.simulate import MAX_COORDINATE, MAX_HEADING, MAX_SAMPLES

    for name, values in points.items():
        if any(abs(v) > MAX_COORDINATE for v in values):
            raise UsageError(f"{name} coordinates must be within ±{MAX_COORDINATE:.0e} R_min, "
                             f"got {','.join(f'{v:g}' for v in values)}")
    for name, values in angles.items():
        if any(abs(v) > MAX_HEADING for v in values):
            raise UsageError(f"{name} headings must be within ±{MAX_HEADING:.0e} rad, got "
                             f"{','.join(f'{v:g}' for v in values)}")
    if args.time_limit is not None and args.time_limit / ctrl.sample_time > MAX_SAMPLES:
        raise UsageError(f"--time-limit must be at most {MAX_SAMPLES:.0e} samples "
                         f"({MAX_SAMPLES * ctrl.sample_time:.3g} s), got {args.time_limit:g}")


def _simulate(args: argparse.Namespace) -> CommandResult:
    from hybrid.simulate import Campaign, simulate
    from hybrid.stream import DEFAULT_CHUNK_RUNS, simulate_streamed

    _check(args)
    start = parse_floats(args.start, name="--start", counts=(3,), degrees=args.deg)
    goal = parse_floats(args.goal, name="--goal", counts=(2, 3), degrees=args.deg)
    waypoints = _waypoints(args.waypoints, args.deg)
    ctrl = _controller(args)
    _check_scale(args, ctrl, {"--start": start[:2], "--goal": goal[:2],
                              **{"--waypoints": [v for w in waypoints or [] for v in w[:2]]}},
                 {"--start": start[2:], "--goal": goal[2:],
                  "--waypoints": [v for w in waypoints or [] for v in w[2:]]})
    robot = _robot(args, ctrl)
    common: dict[str, Any] = {"waypoints": waypoints, "time_limit": args.time_limit}
    record: dict[str, Any] = {"record_every": 3, "record_runs": PLOT_RUNS} if args.plot else {}
    result = simulate_streamed(ctrl, robot, Campaign(start, goal, runs=args.runs,
                                                     seed=args.seed, **common, **record),
                               progress=_progress if args.runs > DEFAULT_CHUNK_RUNS else None)
    summary = result.to_dict()
    out = {key: summary[key] for key in JSON_KEYS}
    lines = _text(out, result)
    if args.plot:
        from analysis.figures import save
        from analysis.study_figures import plot_closed_loop

        calm = robot.replace(noise="none", amplitude=0.0)
        nominal = simulate(ctrl, calm, Campaign(start, goal, record_every=1, record_runs=1,
                                                **common))
        path = save(plot_closed_loop(nominal, result.first, goal=goal[:2],
                                     waypoints=[w[:2] for w in waypoints or []] or None),
                    args.plot)
        lines.append(f"plot          {path}")
    return CommandResult(out, "\n".join(lines))


def _progress(done: int, runs: int) -> None:
    """``simulate: done/runs runs`` on stderr after each chunk of a long campaign."""
    status(f"\rsimulate: {done}/{runs} runs", end="\n" if done == runs else "")


def _text(out: dict[str, Any], result: Any) -> list[str]:
    lo, hi = out["reach_rate_ci"]
    cfg = result.config

    def num(x: float | None, unit: str = "") -> str:
        return "n/a" if x is None else f"{x:.4g}{unit}"

    heading = cfg.get("goal_heading")
    pose = ([f"goal heading  {math.degrees(heading):.4g} deg (reached within "
             f"{math.degrees(cfg['heading_tolerance']):.4g} deg)"]
            if isinstance(heading, float) else [])
    return [
        f"runs          {out['runs']}  ({cfg['noise']} noise, amplitude {cfg['amplitude']:g}, "
        f"{cfg['integrator']} step, dt {cfg['dt']:.4g} s, seed {cfg['seed']})",
        f"reach rate    {out['reach_rate']:.4f}  (95% CI {lo:.4f}-{hi:.4f})",
        f"mean time     {num(out['mean_time'], ' s')}  (runs that reach)",
        f"mean switches {num(out['mean_switches'])}",
        f"robot         {out['robot']['name']}"
        + (f"  ({out['robot']['path']})" if out['robot']['path'] else "  (nominal)"),
        f"layout        {out['layout']}",
        f"goal radius   {out['goal_radius']:g} R_min",
        *pose,
        f"time limit    {out['time_limit']:.4g} s",
    ]
