"""Command-line commands of the analysis layer: ``plan``, ``critical``, ``verify`` and more.

Handlers import their numerical modules when they run, so that ``softdubins``
starts fast; :func:`register` itself imports nothing heavy.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from analysis.engine_cli import add_engine_options, engine_from_args, open_engine
from hybrid.cli import CommandResult, UsageError, add_command, parse_floats, status

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Register the analysis commands."""
    from analysis import (
        certify_cli,
        figures_cli,
        on_robot_cli,
        optimality_cli,
        simulate_cli,
        study_cli,
    )

    simulate_cli.register(subparsers)
    study_cli.register(subparsers)
    on_robot_cli.register(subparsers)
    figures_cli.register(subparsers)
    optimality_cli.register(subparsers)
    certify_cli.register(subparsers)
    plan = add_command(
        subparsers,
        "plan",
        "plan the shortest (or fastest) modified Dubins path between two poses",
        """
        softdubins plan --start 0,0,0.5236 --goal 10,0,0.7854
        softdubins plan --start 0,0,210 --goal 100,0 --rmin 10 --deg --plot path.png
        softdubins plan --start 0,0,0 --goal 1,0,300 --deg
        softdubins plan --start 0,0,0 --goal 5,5 --family paper --json
        softdubins plan --start 0,0,90 --goal 4,2 --deg --objective time

        The default family is complete: RS+R, RS-R and S+RS+, S+RS-, S-RS+, S-RS- for a
        prescribed heading; RS+, RS-, S+R, S-R and the four S±RS± (at their best goal
        heading) for a free one. --family paper takes the paper's choice: the shorter of
        RS+R and RS-R, or its two-segment rule (RS+ for 0 <= alpha < pi, else RS-).
        --objective time takes the fastest path at the paper's speeds (S+ 0.37, S- 0.41,
        R 0.37 R_min/s), whose family adds S-RS+R, RS+RS- and (free) S-RS+RS-.
        """,
        _plan,
    )
    plan.add_argument("--start", required=True, metavar="X,Y,THETA",
                      help="start pose (world units, heading CCW from +x)")
    plan.add_argument("--goal", required=True, metavar="X,Y[,PHI]",
                      help="goal position, and heading if prescribed (free without PHI)")
    plan.add_argument("--rmin", type=float, default=1.0,
                      help="minimum turning radius, world units (default 1)")
    plan.add_argument("--word", metavar="WORD",
                      help="force this word instead of the best: RS+R, RS-R, S+RS+, "
                           "S+RS-, S-RS+, S-RS-, S-RS+R, RS+RS- (prescribed heading), RS+, "
                           "RS-, S+R, S-R, an S±RS± word or S-RS+RS- (free heading)")
    plan.add_argument("--family", choices=("complete", "paper"), default="complete",
                      help="the words searched: the complete family (the shortest path; "
                           "default) or the paper's choice")
    plan.add_argument("--objective", choices=("length", "time"), default="length",
                      help="shortest (default) or fastest path, each mode at its own speed")
    plan.add_argument("--deg", action="store_true", help="angles in degrees")
    plan.add_argument("--plot", metavar="FILE", help="write a picture of the path")

    critical = add_command(
        subparsers,
        "critical",
        "critical goal headings where the shortest of RS+R / RS-R changes",
        """
        softdubins critical --alpha 0.5236 --d 10
        softdubins critical --alpha 210 --d 10 --deg --json
        """,
        _critical,
    )
    critical.add_argument("--alpha", required=True, type=float,
                          help="start heading in the planning frame")
    critical.add_argument("--d", required=True, type=float, help="distance / R_min")
    critical.add_argument("--deg", action="store_true", help="angles in degrees")
    critical.add_argument("--plot", metavar="FILE", help="write L(beta) of both words")

    increase = add_command(
        subparsers,
        "increase",
        "extra length of two-segment paths over the free-heading optimum L* (paper Fig. 5)",
        """
        softdubins increase
        softdubins increase --d 1,2,5,10,20 --rule best --json
        """,
        _increase,
    )
    increase.add_argument("--d", default="1,2,5,10,20", metavar="D1,D2,...",
                          help="normalised distances d = distance / R_min")
    increase.add_argument("--rule", choices=["paper", "best"], default="paper",
                          help="the paper's RS+/RS- rule, or the best of the four words")
    increase.add_argument("--n-alpha", type=int, default=360, help="alpha grid points")

    verify = add_command(
        subparsers,
        "verify",
        "check the planner (and the paper's RS+R/RS-R) against numerical optimal control",
        """
        softdubins verify --grid small
        softdubins verify --grid default --objective length --out verify/ --json
        softdubins verify --grid random --cases 10000 --seed 1 --json
        softdubins verify --grid small --objective time
        softdubins verify --grid fine --cluster local:4
        """,
        _verify,
    )
    verify.add_argument("--grid", choices=["small", "default", "fine", "random"],
                        default="default",
                        help="small: 4x4 angles, d in {1,5}; default: 12x12, d in "
                             "{1,2,5,10,20}; fine: 24x24, d in {0.5,1,2,5,10,20}; random: "
                             "--cases draws, alpha and beta uniform, d log-uniform on "
                             "[0.05, 50], one free-heading case per 12")
    verify.add_argument("--cases", type=int, default=1000,
                        help="random grid: number of prescribed-heading cases (default 1000)")
    verify.add_argument("--seed", type=int, default=0, help="random grid: seed (default 0)")
    verify.add_argument("--objective", choices=["length", "time"], default="length",
                        help="what 'optimal' means: path length or driving time")
    verify.add_argument("--out", metavar="DIR",
                        help="write report.json, report.md and gap_map.png into DIR")
    add_engine_options(verify, "--processes", "worker processes (default 2)")


def _plan(args: argparse.Namespace) -> CommandResult:
    from hybrid.geometry import Pose, check_planning_distance
    from hybrid.planner import plan

    start = parse_floats(args.start, name="--start", counts=(3,), degrees=args.deg)
    goal = parse_floats(args.goal, name="--goal", counts=(2, 3), degrees=args.deg)
    if not (math.isfinite(args.rmin) and args.rmin > 0):
        raise UsageError(f"--rmin must be a finite number > 0, got {args.rmin!r}")
    try:
        check_planning_distance(Pose(*start), goal[0], goal[1], args.rmin)
    except ValueError as exc:
        raise UsageError(f"--goal: {exc}") from None
    if args.word is not None:
        from hybrid.words import parse_word

        try:
            parse_word(args.word)
        except ValueError as exc:
            raise UsageError(f"--word: {exc}") from None
    path = plan(Pose(*start), goal[0], goal[1], goal[2] if len(goal) == 3 else None,
                rmin=args.rmin, word=args.word, family=args.family, objective=args.objective)
    result = {**path.to_dict(), "family": args.family, "objective": args.objective}
    if args.plot:
        from analysis.figures import plot_path, save

        result["plot"] = str(save(plot_path(path, goal=goal), args.plot))
    return CommandResult(result, _plan_text(result, args.deg))


def _plan_text(result: dict[str, Any], degrees: bool) -> str:
    unit = "deg" if degrees else "rad"
    end = result["final_pose"]
    theta = math.degrees(end["theta"]) if degrees else end["theta"]
    lines = [f"word      {result['word']}",
             f"length    {result['length']:.6g}",
             f"duration  {result['duration']:.6g} s"]
    lines += [f"  {s['mode']:<3} length {s['length']:<10.6g} duration {s['duration']:.6g} s"
              for s in result["segments"]]
    lines.append(f"final     x={end['x']:.6g} y={end['y']:.6g} theta={theta:.6g} {unit}")
    if "plot" in result:
        lines.append(f"plot      {result['plot']}")
    return "\n".join(lines)


def _critical(args: argparse.Namespace) -> CommandResult:
    from analysis.landscape import critical_angles

    alpha = math.radians(args.alpha) if args.deg else args.alpha
    if not (math.isfinite(alpha) and math.isfinite(args.d)) or args.d < 0:
        raise UsageError(f"--alpha must be finite and --d finite and >= 0, got "
                         f"{args.alpha!r}, {args.d!r}")
    angles = critical_angles(alpha, args.d)
    result: dict[str, Any] = {"alpha": alpha, "d": args.d, "beta_c": angles}
    if args.plot:
        from analysis.figures import plot_critical, save

        result["plot"] = str(save(plot_critical(alpha, args.d), args.plot))
    shown = [math.degrees(b) if args.deg else b for b in angles]
    text = "beta_c " + ", ".join(f"{b:.6f}" for b in shown) + (" deg" if args.deg else " rad")
    return CommandResult(result, text)


def _increase(args: argparse.Namespace) -> CommandResult:
    from analysis.landscape import MAX_ALPHA_POINTS, increase_summary
    from hybrid.geometry import MAX_PLANNING_DISTANCE as MAX_DISTANCE

    ds = parse_floats(args.d, name="--d", counts=range(1, 100), angle_index=None)
    if any(not 0 < d <= MAX_DISTANCE for d in ds):
        raise UsageError(f"--d must be > 0 and <= {MAX_DISTANCE:g} (beyond it the lengths' "
                         f"arithmetic loses every digit), got {args.d!r}")
    if not 8 <= args.n_alpha <= MAX_ALPHA_POINTS:
        raise UsageError(f"--n-alpha must be in [8, {MAX_ALPHA_POINTS:,}] (the supremum is "
                         f"exact; a finer grid adds nothing), got {args.n_alpha:,}")
    rows = increase_summary(ds, n_alpha=args.n_alpha, rule=args.rule)
    names = ("d", "sup increase", "at alpha", "grid max", "at alpha", "max rel", "mean",
             "no path")
    widths = (6, 13, 10, 9, 9, 8, 8, 8)
    header = " ".join(f"{n:>{w}}" for n, w in zip(names, widths, strict=True))
    lines = [f"rule: {args.rule}; lengths in R_min over the shortest path; sup over all "
             f"alpha ('->' a limit from below, not reached); grid: {args.n_alpha} alpha; "
             "'no path': share of alpha where the rule's word cannot reach the goal", header]
    lines += [f"{r['d']:6g} {r['sup_increase']:13.4f} "
              f"{('->' if not r['sup_attained'] else '') + format(r['sup_alpha'], '.4f'):>10} "
              f"{r['max_increase']:9.4f} {r['argmax_alpha']:9.4f} "
              f"{r['relative_max']:8.2%} {r['mean_increase']:8.4f} {r['infeasible_fraction']:8.1%}"
              for r in rows]
    return CommandResult({"rule": args.rule, "n_alpha": args.n_alpha, "rows": rows},
                         "\n".join(lines))


def _verify(args: argparse.Namespace) -> CommandResult:
    import os

    # One thread per worker: the solvers' linear algebra gains nothing from threads
    # on these small problems, and the workers already use every core.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from analysis.verify import RandomGrid, Settings, format_claims, run_verification

    engine = engine_from_args(args, "--processes")
    if args.cases < 1 or args.seed < 0:
        raise UsageError(f"--cases must be >= 1 and --seed >= 0, got {args.cases} and "
                         f"{args.seed}")
    grid = RandomGrid(args.cases, args.seed) if args.grid == "random" else args.grid
    with open_engine(engine) as workers:
        report = run_verification(grid, Settings(objective=args.objective),
                                  processes=workers, progress=_progress_line())
    status("")
    summary = _finite(report.summary())
    if args.out:
        from pathlib import Path

        from analysis.figures import save
        from analysis.study_figures import plot_verification_gap

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.json").write_text(json.dumps(_finite(report.to_dict()), indent=2))
        (out / "report.md").write_text(report.to_markdown())
        save(plot_verification_gap(report), out / "gap_map.png")
    text = "\n".join([f"{report.headline()}; {report.grid} grid, objective {args.objective}",
                      *report.facts(), *format_claims(report)])
    if report.recheck_failures:
        return CommandResult(summary, text, 1, f"{len(report.recheck_failures)} claimed "
                             "sequences do not reach their goal when integrated")
    return CommandResult(summary, text)


def _progress_line() -> Any:
    """A progress callback writing ``verify: done/total`` to stderr."""
    tty = sys.stderr.isatty()
    step = {"next": 0.0}

    def progress(done: int, total: int) -> None:
        if tty:
            status(f"\rverify: {done}/{total} cases", end="")
        elif done / total >= step["next"] or done == total:
            status(f"verify: {done}/{total} cases")
            step["next"] += 0.1

    return progress


def _finite(value: Any) -> Any:
    """Replace non-finite floats by None, recursively, so the JSON stays standard."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
