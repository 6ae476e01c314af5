"""The ``optimality`` command: a feedback law's closed-loop time over the optimal time.

Kept apart from :mod:`analysis.cli` (which calls :func:`register`); the handler imports
the numerical modules when it runs.
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path
from typing import Any

from analysis.engine_cli import add_engine_options, engine_from_args, open_engine
from hybrid.cli import CommandResult, UsageError, add_command, check_at_least
from hybrid.robot_cli import add_robot_option, robot_from_args

__all__ = ["register"]

EXAMPLES = """
softdubins optimality --layout rsminus --starts 300 --seed 0
softdubins optimality --controller tuned.toml --starts 100 --amplitude 0.02 --runs 200 --json
softdubins optimality --layout paper --starts 300 --out optimality --cluster local:2
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``optimality`` sub-command."""
    p = add_command(subparsers, "optimality",
                    "closed-loop time over the time of the fastest path to the goal disc, "
                    "from random starts (noise-free and under noise), by start region",
                    EXAMPLES, _optimality)
    law = p.add_mutually_exclusive_group()
    law.add_argument("--controller", metavar="FILE", help="controller TOML file to study")
    law.add_argument("--layout", help="layout on the paper's modes: paper, rsminus, forward (the "
                                      "paper's schedule) or synthesis (default: paper)")
    add_robot_option(p)
    p.add_argument("--starts", type=int, default=300,
                   help="random starts, goal 1.5-15 R_min away, heading uniform (default 300)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts and noise (default 0)")
    p.add_argument("--amplitude", type=float, default=0.0,
                   help="noise amplitude of the noisy study (R_min, rad per sample; the "
                        "robot's noise kind, else Gaussian); with --runs")
    p.add_argument("--runs", type=int, default=0, help="noisy runs per start (default 0: none)")
    p.add_argument("--worst", type=int, default=10, help="worst starts listed (default 10)")
    p.add_argument("--pose", action="store_true",
                   help="goals with a heading too, uniform (the synthesis layout): reached "
                        "within the controller's heading tolerance, against the fastest path "
                        "to the exact pose")
    add_engine_options(p)
    p.add_argument("--out", metavar="DIR",
                   help="write optimality.json (every start) and optimality.png here")


def _optimality(args: argparse.Namespace) -> CommandResult:
    from analysis.optimality import run_optimality
    from hybrid.controller import LAYOUT_NAMES as LAYOUTS
    from hybrid.controller import paper_controller
    from hybrid.controller_file import load_controller

    check_at_least(("--starts", args.starts, 1), ("--seed", args.seed, 0),
                   ("--runs", args.runs, 0), ("--worst", args.worst, 0))
    if (args.amplitude > 0) != (args.runs > 0):
        raise UsageError(f"a noisy study needs both --amplitude > 0 and --runs > 0, got "
                         f"--amplitude {args.amplitude:g} and --runs {args.runs}")
    if args.layout is not None and args.layout not in LAYOUTS:
        raise UsageError(f"--layout must be one of {', '.join(LAYOUTS)}, got {args.layout!r}")
    ctrl = (load_controller(args.controller) if args.controller
            else paper_controller(layout=args.layout or "paper"))
    if args.pose and ctrl.heading_problem:
        raise UsageError(f"--pose: {ctrl.heading_problem}")
    with open_engine(engine_from_args(args)) as workers:
        study = run_optimality(ctrl, starts=args.starts, seed=args.seed,
                               robot=robot_from_args(args), amplitude=args.amplitude,
                               runs=args.runs, pose=args.pose, workers=workers)
    law = (f"--controller {shlex.quote(args.controller)}" if args.controller
           else f"--layout {args.layout}" if args.layout else "")
    result = study.to_dict(worst=args.worst, law=law)
    if args.out:
        result["files"] = _write(Path(args.out), study, result, law)
    return CommandResult(result, _text(result))


def _write(out: Path, study: Any, result: dict[str, Any], law: str) -> list[str]:
    from analysis.figures import save
    from analysis.study_figures import plot_optimality

    out.mkdir(parents=True, exist_ok=True)
    starts = [study.start_record(i, law) for i in range(study.d.size)]
    path = out / "optimality.json"
    path.write_text(json.dumps({**result, "all_starts": starts}, allow_nan=False))
    return [str(path), str(save(plot_optimality(study), out / "optimality.png"))]


def _ratios(row: dict[str, Any]) -> str:
    r = row["ratio"]
    cells = [("-" if r[k] is None else f"{r[k]:.3f}") for k in ("median", "p90", "max")]
    return " · ".join(cells)


def _ratio_of(start: dict[str, Any]) -> str:
    return "not reached" if start["ratio"] is None else f"ratio {start['ratio']:.3f}"


def _text(result: dict[str, Any]) -> str:
    cfg = result["config"]
    lines = [f"{cfg['controller']} (layout {cfg['layout']}): {result['starts']} starts, goal "
             f"radius {cfg['goal_radius']} R_min, dt {cfg['dt']:.4f} s, noise-free",
             f"reach {result['reach_rate']:.3f}; time / optimal: median · p90 · max "
             f"{_ratios(result)}"]
    if "noisy" in result:
        n = result["noisy"]
        lines.append(f"under {cfg['noise']} {cfg['amplitude']:g} ({cfg['runs_per_start']} runs "
                     f"per start): mean reach {n['mean_reach_rate']:.4f}; mean time / optimal "
                     f"{_ratios(n)}")
    lines.append("| region | starts | reach | time / optimal: median · p90 · max |")
    lines.append("|---|---|---|---|")
    lines += [f"| {tag} | {row['starts']} | {row['reach_rate']:.3f} | {_ratios(row)} |"
              for tag, row in result["by_region"].items()]
    if result["worst"]:
        lines.append("worst starts (replay with the command):")
        lines += [f"  d {w['d']:.2f}, v {w['v_deg']:.1f} deg ({w['region']}): "
                  f"{_ratio_of(w)} (optimal {w['optimal_s']:.1f} s)   {w['replay']}"
                  for w in result["worst"]]
    return "\n".join(lines)
