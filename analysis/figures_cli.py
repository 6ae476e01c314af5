"""The ``figures`` command: the paper's figures from the toolkit's own computations.

Kept apart from :mod:`analysis.cli` (which calls :func:`register`); the handler
imports the numerical modules when it runs.
"""

from __future__ import annotations

import argparse
from typing import Any

from analysis.engine_cli import add_engine_options, engine_from_args, open_engine
from hybrid.cli import CommandResult, add_command, check_at_least, status

__all__ = ["register"]

EXAMPLES = """
softdubins figures
softdubins figures --out paper_figs --runs 5000
softdubins figures --out paper_figs --runs 5000 --cluster local:4
softdubins figures --out figs --controller tuned.toml --twin-logs out/demo/twin --json
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``figures`` sub-command."""
    p = add_command(subparsers, "figures",
                    "regenerate the paper's Figs. 2-3, 5, 7(b), 8, 9 and a digital-twin Fig. 10 "
                    "as PNG", EXAMPLES, _figures)
    p.add_argument("--out", default="figures", metavar="DIR",
                   help="folder for the PNGs (default: figures)")
    p.add_argument("--runs", type=int, default=5000,
                   help="Monte Carlo runs per noise condition for Figs. 8-9 (default 5000, "
                        "as the paper)")
    p.add_argument("--seed", type=int, default=0, help="study seed of Figs. 8-9 (default 0)")
    add_engine_options(p)
    p.add_argument("--controller", metavar="FILE",
                   help="controller file for Figs. 7(b)-10 (default: the paper's)")
    p.add_argument("--twin-logs", metavar="DIR",
                   help="folder of executor logs <scenario>_<k>.csv to draw Fig. 10 from; "
                        "scenarios without logs are run into it with 'softdubins twin' "
                        "(default: DIR/twin)")


def _figures(args: argparse.Namespace) -> CommandResult:
    from analysis.paper_figures import make_figures
    from hybrid.controller_file import load_controller

    check_at_least(("--runs", args.runs, 1), ("--seed", args.seed, 0))
    engine = engine_from_args(args)
    ctrl = load_controller(args.controller) if args.controller else None

    def show(item: Any) -> None:
        status(f"figures: {item.path}  ({item.paper})")

    with open_engine(engine) as workers:
        result = make_figures(args.out, runs=args.runs, seed=args.seed, workers=workers,
                              controller=ctrl, controller_file=args.controller,
                              twin_logs=args.twin_logs, progress=show)
    lines = [f"{f.path}  {f.paper}" for f in result.files]
    lines += [f"skipped: {note}" for note in result.skipped]
    lines.append(f"{len(result.files)} figures in {result.seconds:.0f} s")
    return CommandResult(result.to_dict(), "\n".join(lines))
