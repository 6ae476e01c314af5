"""The ``stability`` and ``tune`` commands (paper §IV-C; schedule tuning).

Kept apart from :mod:`analysis.cli` (which calls :func:`register`); heavy modules
are imported inside the handlers so that ``softdubins`` starts fast.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from analysis.engine_cli import add_engine_options, engine_from_args, open_engine
from hybrid.cli import (
    CommandResult,
    UsageError,
    add_command,
    check_at_least,
    check_at_most,
    status,
)
from hybrid.robot_cli import add_robot_option, robot_from_args

__all__ = ["register"]

STABILITY_EXAMPLES = """
softdubins stability
softdubins stability --layout all --runs 5000 --out results/stability --json
softdubins stability --controller tuned.toml --runs 2000
softdubins stability --runs 5000 --cluster local:2
softdubins stability --runs 5000 --scheduler tcp://10.0.0.5:8786
"""

TUNE_EXAMPLES = """
softdubins tune
softdubins tune --budget 32 --runs 64 --seed 3 --out tuned.toml --json
softdubins tune --workers 2 --held-out-runs 5000 --report results/tune
softdubins tune --robot identified.toml --out tuned.toml
softdubins tune --layout synthesis --out synthesis.toml
softdubins tune --scheduler tcp://10.0.0.5:8786 --budget 256 --held-out-runs 5000

With --robot, the controller's modes (frequencies, velocities) and R_min are the robot
file's motions S+, S-, R, the controller records that file, and the comparison's paper
rows are the paper's schedule on those modes.
"""

#: Runs whose trajectories are recorded per condition for the domain figures.
DOMAIN_RUNS = 1000


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``stability`` and ``tune`` sub-commands."""
    p = add_command(subparsers, "stability",
                    "reach rate against noise type and amplitude, with 95%% CIs (paper IV-C, "
                    "Figs. 8-9)", STABILITY_EXAMPLES, _stability)
    p.add_argument("--layout", help="guard layout with the paper's schedule: paper, rsminus, "
                                    "forward, or all (default: paper, or the controller's)")
    p.add_argument("--controller", metavar="FILE", help="controller TOML file to study")
    add_robot_option(p)
    p.add_argument("--runs", type=int, default=5000, help="runs per condition (default 5000)")
    p.add_argument("--seed", type=int, default=0, help="study seed (default 0)")
    add_engine_options(p)
    p.add_argument("--out", metavar="DIR",
                   help="write fig8/fig9 PNGs and stability.json (every number) here")

    t = add_command(subparsers, "tune",
                    "tune the v_t schedule, hysteresis and guard layout by differential "
                    "evolution", TUNE_EXAMPLES, _tune)
    t.add_argument("--budget", type=int, help="candidate evaluations (default 192)")
    t.add_argument("--seed", type=int, default=0, help="tuning seed (default 0)")
    t.add_argument("--runs", type=int, default=128,
                   help="training runs per noise condition per candidate, split across the "
                        "paper's start and the four quadrant starts (default 128)")
    t.add_argument("--population", type=int, default=16, help="population size (default 16)")
    t.add_argument("--layout", choices=("threshold", "synthesis"), default="threshold",
                   help="threshold: the v_t schedule, hysteresis and layout among paper, "
                        "rsminus, forward; synthesis: the synthesis layout's heading spread, "
                        "hysteresis and dwell (default threshold)")
    add_robot_option(t)
    add_engine_options(t)
    t.add_argument("--held-out-runs", type=int, default=5000,
                   help="runs per noise condition on the held-out seeds (default 5000)")
    t.add_argument("--robustness-runs", type=int, default=2000,
                   help="runs per robustness case and per quadrant start; 0 skips them "
                        "(default 2000)")
    t.add_argument("--verify", metavar="GRID",
                   help="run the planner verification on this grid (small, default, fine) "
                        "and store its summary in the controller's evidence")
    t.add_argument("--out", metavar="FILE", default="tuned.toml",
                   help="controller file to write (default tuned.toml)")
    t.add_argument("--report", metavar="DIR",
                   help="also write tune.json, the before/after table and figures here")
    t.add_argument("--quiet", action="store_true", help="no progress line on stderr")


def _stability(args: argparse.Namespace) -> CommandResult:
    from analysis.stability import PAPER_SCENARIO, run_stability
    from hybrid.controller import LAYOUT_NAMES as LAYOUTS
    from hybrid.controller import paper_controller
    from hybrid.controller_file import load_controller
    from hybrid.simulate import MAX_RUNS

    check_at_least(("--runs", args.runs, 1), ("--seed", args.seed, 0))
    check_at_most(("--runs", args.runs, MAX_RUNS))
    engine = engine_from_args(args)
    names = list(LAYOUTS) if args.layout == "all" else [args.layout]
    if args.layout not in (None, "all") and args.layout not in LAYOUTS:
        raise UsageError(f"--layout must be one of {', '.join(LAYOUTS)} or all, "
                         f"got {args.layout!r}")
    if args.controller:
        base = load_controller(args.controller)
        ctrls = [base if n is None else base.replace(layout=n) for n in names]
    else:
        ctrls = [paper_controller(layout=n or "paper") for n in names]
    record = min(DOMAIN_RUNS, args.runs) if args.out else 0
    robot = robot_from_args(args)
    with open_engine(engine) as workers:
        studies = [run_stability(c, robot=robot, runs=args.runs, seed=args.seed,
                                 record_runs=record, workers=workers) for c in ctrls]
    results = [_study_summary(s) for s in studies]
    result: dict[str, Any] = results[0] if len(results) == 1 else {"studies": results}
    if args.out:
        result["files"] = _write_study(Path(args.out), studies, PAPER_SCENARIO.goal)
    return CommandResult(result, _stability_text(studies))


def _study_summary(study: Any) -> dict[str, Any]:
    robot = {k: study.robot[k] for k in ("path", "content_hash", "name")}
    return {"layout": study.layout, "controller": study.controller,
            "controller_hash": study.controller_hash, "robot": robot,
            "assumptions": study.assumptions(),
            "rates": [{"noise": r.noise, "amplitude": r.amplitude, **r.summary()}
                      for r in study.rows]}


def _write_study(out: Path, studies: list[Any], goal: tuple[float, float]) -> list[str]:
    from analysis.figures import save
    from analysis.study_figures import plot_reach_rates, plot_trajectory_domains

    out.mkdir(parents=True, exist_ok=True)
    files = []
    for study in studies:
        tag = study.layout if len(studies) > 1 else study.controller
        doms = {(d.condition.noise, d.condition.amplitude): d for d in study.domains}
        for fig_name, keys in (("fig8", (("gauss", 0.01), ("uniform", 0.01))),
                               ("fig9ab", (("gauss", 0.02), ("gauss", 0.03)))):
            panels = [doms[k] for k in keys if k in doms]
            if panels:
                fig = plot_trajectory_domains(panels, goal=goal, goal_radius=study.goal_radius,
                                              suptitle=f"{study.controller} (layout "
                                                       f"{study.layout})")
                files.append(str(save(fig, out / f"{fig_name}_{tag}.png")))
    files.append(str(save(plot_reach_rates(studies, labels=[
        s.layout if len(studies) > 1 else s.controller for s in studies]), out / "fig9c.png")))
    path = out / "stability.json"
    path.write_text(json.dumps({"studies": [s.to_dict() for s in studies]}, allow_nan=False))
    files.append(str(path))
    return files


def _stability_text(studies: list[Any]) -> str:
    a = studies[0].assumptions()
    lines = [f"start {a['start']}, goal {a['goal']}, goal radius {a['goal_radius']}, time limit "
             f"{a['time_limit']:.1f} s, dt {a['sample_time']:.5f} s, {a['integrator']} step",
             f"noise: {a['noise_model']}; CI: {a['ci']}"]
    for s in studies:
        lines.append(f"{s.controller} (layout {s.layout}):")
        lines += [f"  {r.noise:<8} a={r.amplitude:<5g} reach {r.reach_rate:.4f} "
                  f"[{r.ci[0]:.4f}, {r.ci[1]:.4f}]  runs {r.runs}  mean time "
                  f"{r.mean_time:.1f} s  switches {r.mean_switches:.1f}" for r in s.rows]
    return "\n".join(lines)


def _progress_line(quiet: bool) -> Callable[[Any], None] | None:
    if quiet:
        return None

    def show(p: Any) -> None:
        status(f"\rtune: generation {p.generation}, {p.evaluations}/{p.budget} evaluations, "
               f"best J {p.best_objective:.6f} (train reach {p.best_reach_rate:.4f}, "
               f"{p.best.layout}), {p.elapsed:.0f} s", end="")

    return show


def _tune(args: argparse.Namespace) -> CommandResult:
    from analysis.tuning import DEFAULT_BUDGET

    budget = DEFAULT_BUDGET if args.budget is None else args.budget
    check_at_least(("--budget", budget, args.population), ("--runs", args.runs, 1),
                   ("--population", args.population, 5), ("--seed", args.seed, 0),
                   ("--held-out-runs", args.held_out_runs, 1),
                   ("--robustness-runs", args.robustness_runs, 0))
    from hybrid.simulate import MAX_RUNS

    check_at_most(("--runs", args.runs, MAX_RUNS), ("--held-out-runs", args.held_out_runs,
                  MAX_RUNS), ("--robustness-runs", args.robustness_runs, MAX_RUNS))
    engine = engine_from_args(args)
    start = time.perf_counter()
    robot = _tune_robot(args)
    with open_engine(engine) as workers:
        return _tune_on(args, budget, robot, workers, start)


def _tune_on(args: argparse.Namespace, budget: int, robot: Any, workers: Any,
             start: float) -> CommandResult:
    """The tuning, held-out comparison and export of ``tune`` on an open engine."""
    from analysis.comparison import compare
    from analysis.evidence import export_controller, tuned_controller, verification_evidence
    from analysis.robustness import ROBUSTNESS_CASES
    from analysis.tuning import tune
    from analysis.tuning_space import QUADRANT_SCENARIOS, SearchSpace, SynthesisSpace, paper_base
    from hybrid.controller_file import load_controller

    synthesis = args.layout == "synthesis"
    result = tune(budget=budget, seed=args.seed, runs=args.runs, population=args.population,
                  space=SynthesisSpace() if synthesis else SearchSpace(),
                  robot=robot, workers=workers, progress=_progress_line(args.quiet))
    if not args.quiet:
        status("")
    # The paper's schedule under the rsminus layout separates the layout's effect from
    # the schedule's.
    skip_robustness = args.robustness_runs == 0  # the noise study only (quick checks)
    paper = paper_base("paper", robot)
    laws = [("paper", paper), ("paper-rsminus", paper_base("rsminus", robot))]
    if synthesis:
        laws.append(("synthesis", paper_base("synthesis", robot)))
    comparison = compare([*laws, ("tuned", result.best.controller)],
                         runs=args.held_out_runs, robustness_runs=max(1, args.robustness_runs),
                         seed=args.seed, robot=robot, workers=workers,
                         cases=() if skip_robustness else ROBUSTNESS_CASES,
                         quadrants=() if skip_robustness else QUADRANT_SCENARIOS)
    verification = verification_evidence(args.verify, workers) if args.verify else None
    source = (f"softdubins tune --budget {budget} --seed {args.seed} --runs {args.runs} "
              f"--held-out-runs {args.held_out_runs}"
              + (" --layout synthesis" if synthesis else "")
              + (f" --robot {args.robot}" if robot is not None else ""))
    ctrl = tuned_controller(result, comparison, source=source, verification=verification)
    path, digest = export_controller(ctrl, args.out)
    loaded = load_controller(path)
    if loaded.content_hash != digest:
        raise RuntimeError(f"{path}: reloaded controller differs from the exported one")
    seconds = time.perf_counter() - start
    out = {"parameters": result.best.candidate.to_dict(),
           "parameters_text": result.best.candidate.describe(), "controller": str(path),
           "content_hash": digest, "table": comparison.table(),
           "held_out_objective": dict(zip(comparison.names, comparison.objectives,
                                          strict=True)),
           "train": {"tuned": result.best.to_dict(), "paper": result.paper.to_dict()},
           "evaluations": result.evaluations, "tuning_seconds": result.seconds,
           "total_seconds": seconds, "workers": result.workers,
           "robot": None if robot is None else robot.record(),
           "modes": {n: m.to_dict() for n, m in ctrl.modes.items()}, "rmin_mm": ctrl.rmin_mm,
           "paper_rows": _paper_rows(robot, paper), "verification": ctrl.evidence[-1]}
    if args.report:
        out["files"] = _write_tune_report(Path(args.report), result, comparison)
    return CommandResult(out, _tune_text(out, comparison))


def _tune_robot(args: argparse.Namespace) -> Any:
    """The robot of ``--robot``, refused (usage error) without usable modes S+, S-, R."""
    from hybrid.robot_modes import modes_from_robot

    robot = robot_from_args(args)
    if robot is not None:
        try:
            modes_from_robot(robot)
        except ValueError as exc:
            raise UsageError(f"--robot: {exc}") from None
    return robot


def _modes_text(ctrl: Any) -> str:
    """``S- 14 Hz, S+ 38 Hz, R 62 Hz, R_min 24 mm`` (modes by frequency)."""
    modes = sorted(ctrl.modes.values(), key=lambda m: m.frequency_hz)
    return ", ".join([*(f"{m.name} {m.frequency_hz:g} Hz" for m in modes),
                      f"R_min {ctrl.rmin_mm:g} mm"])


def _paper_rows(robot: Any, paper: Any) -> str:
    """What the comparison's paper rows are (``paper``: the paper's controller on them)."""
    if robot is None:
        return f"the paper's controller ({_modes_text(paper)})"
    return (f"the paper's schedule and layouts on the modes of robot file {robot.source} "
            f"({_modes_text(paper)}), not the paper's placeholder frequencies")


def _write_tune_report(out: Path, result: Any, comparison: Any) -> list[str]:
    from analysis.figures import save
    from analysis.study_figures import plot_before_after, plot_reach_rates

    out.mkdir(parents=True, exist_ok=True)
    files = [str(save(plot_before_after(comparison), out / "before_after.png")),
             str(save(plot_reach_rates(list(comparison.stability), labels=list(comparison.names)),
                      out / "rates_held_out.png"))]
    path = out / "tune.json"
    path.write_text(json.dumps({"tuning": result.to_dict(), "comparison": comparison.to_dict()},
                               allow_nan=False))
    (out / "before_after.md").write_text(comparison.to_markdown() + "\n")
    return [*files, str(path), str(out / "before_after.md")]


def _tune_text(out: dict[str, Any], comparison: Any) -> str:
    lines = [f"tuned: {out['parameters_text']}",
             f"{out['evaluations']} evaluations, tuning {out['tuning_seconds']:.0f} s, total "
             f"{out['total_seconds']:.0f} s on {out['workers']} worker(s)",
             f"controller {out['controller']} ({out['content_hash']})",
             *([f"tuned for robot {out['robot']['name']!r} ({out['robot']['path']}, "
                f"{out['robot']['content_hash']})"] if out["robot"] else []),
             f"paper rows: {out['paper_rows']}",
             "held-out reach rates:", comparison.to_markdown()]
    return "\n".join(lines)
