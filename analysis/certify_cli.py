"""The ``certify`` command: worst-case reach of a guard-set law under bounded noise.

Kept apart from :mod:`analysis.cli` (which calls :func:`register`); the handler imports
the numerical modules when it runs.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

from hybrid.cli import CommandResult, UsageError, add_command, check_at_least, check_at_most

__all__ = ["register"]

EXAMPLES = """
softdubins certify --layout rsminus --bound 0
softdubins certify --controller tuned.toml --bound 0.005 --check 2000 --json
softdubins certify --layout rsminus --bound 0.005 --synthesize --export certified.toml --out cert
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``certify`` sub-command."""
    p = add_command(subparsers, "certify",
                    "certify worst-case reach of a guard-set law under noise bounded by "
                    "--bound on x, y and theta each sample: the region of (r, v) from which "
                    "every admissible disturbance reaches the goal within the horizon",
                    EXAMPLES, _certify)
    law = p.add_mutually_exclusive_group()
    law.add_argument("--controller", metavar="FILE", help="controller TOML file to certify")
    law.add_argument("--layout", help="layout on the paper's modes and schedule: paper, "
                                      "rsminus or forward (default: paper)")
    p.add_argument("--bound", type=float, required=True,
                   help="noise bound a per sample on each of x, y (R_min) and theta (rad)")
    p.add_argument("--s0", type=float, default=10.0,
                   help="the schedule's reference: distance when the goal was set (R_min, "
                        "default 10)")
    p.add_argument("--horizon", type=float, default=120.0,
                   help="time bound T of the guarantee, s (default 120)")
    p.add_argument("--start-radius", type=float, default=12.0,
                   help="start set: goal radius < r <= this, every v (R_min, default 12)")
    p.add_argument("--dr", type=float, default=0.1, help="cell size in r, R_min (default 0.1)")
    p.add_argument("--n-v", type=int, default=180, help="cells in v (default 180: 2 deg)")
    p.add_argument("--integrator", choices=("euler", "exact"), default="euler",
                   help="the plant's kinematic step (default euler, as the simulator)")
    p.add_argument("--synthesize", action="store_true",
                   help="synthesise a law cell by cell on the same grid that certifies more, "
                        "and certify it")
    p.add_argument("--check", type=int, default=0, metavar="RUNS",
                   help="simulate RUNS starts from certified cells under random and "
                        "adversarial disturbances within the bound (default 0)")
    p.add_argument("--export", metavar="FILE",
                   help="write the controller (the synthesised one with --synthesize) with "
                        "the certificate in its evidence")
    p.add_argument("--out", metavar="DIR",
                   help="write certificate.json, cells.csv (one row per cell) and "
                        "certificate.png here")


def _certify(args: argparse.Namespace) -> CommandResult:
    from analysis.certify import CertifyGrid, certify, synthesize
    from analysis.certify_check import DISTURBANCES, check_certified
    from hybrid.controller import paper_controller
    from hybrid.controller_file import load_controller
    from hybrid.guards import LAYOUTS

    check_at_least(("--n-v", args.n_v, 8), ("--check", args.check, 0))
    check_at_most(("--n-v", args.n_v, 100_000), ("--check", args.check, 1_000_000))
    if args.layout is not None and args.layout not in LAYOUTS:
        raise UsageError(f"--layout must be one of {', '.join(LAYOUTS)}, got {args.layout!r}")
    ctrl = (load_controller(args.controller) if args.controller
            else paper_controller(layout=args.layout or "paper"))
    try:
        grid = CertifyGrid(start_radius=args.start_radius, dr=args.dr, n_v=args.n_v)
        options = {"s0": args.s0, "horizon": args.horizon, "grid": grid,
                   "integrator": args.integrator}
        if args.synthesize:
            ctrl, cert = synthesize(ctrl, args.bound, **options)
        else:
            cert = certify(ctrl, args.bound, **options)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    result = cert.to_dict()
    if args.check:
        result["check"] = [check_certified(cert, args.check, kind, seed=i)
                           for i, kind in enumerate(DISTURBANCES[1:])]
    if args.export:
        result["exported"] = _export(cert, Path(args.export))
    if args.out:
        result["files"] = _write(Path(args.out), cert, result)
    return CommandResult(result, _text(result))


def _export(cert: Any, path: Path) -> dict[str, str]:
    from analysis.evidence import export_controller

    ctrl = cert.controller
    evidence = tuple(e for e in ctrl.evidence if e["metric"] != "certified_share")
    saved, digest = export_controller(ctrl.replace(evidence=(*evidence, cert.evidence())), path)
    return {"path": str(saved), "content_hash": digest}


def _write(out: Path, cert: Any, result: dict[str, Any]) -> list[str]:
    from analysis.figures import save
    from analysis.study_figures import plot_certificate

    out.mkdir(parents=True, exist_ok=True)
    summary = out / "certificate.json"
    summary.write_text(json.dumps(result, indent=2, allow_nan=False))
    table = out / "cells.csv"
    rows = cert.table()
    with table.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return [str(summary), str(table), str(save(plot_certificate(cert), out / "certificate.png"))]


def _text(result: dict[str, Any]) -> str:
    c, g, cells = result["controller"], result["grid"], result["cells"]
    start = result["start_set"]
    lines = [f"{c['name']} (layout {c['layout']}): noise bounded by {result['bound']:g} on x, y "
             f"and theta per sample, s0 {result['s0']:g} R_min, horizon {result['horizon']:g} s",
             f"certified share of the start set ({start['r_min']:g} < r <= {start['r_max']:g} "
             f"R_min, every v): {result['certified_share']:.4f}",
             f"cells: {cells['certified']} certified, {cells['uncertain']} uncertain, "
             f"{cells['failing']} failing (noise-free witness) of {g['cells']} "
             f"({g['n_r']} x {g['n_v']}, dr {g['dr']:g} R_min, dv {g['dv_deg']:g} deg) in "
             f"{result['wall_s']:.1f} s"]
    if result["reasons"]:
        lines.append("not certified because: " + ", ".join(
            f"{k} {n}" for k, n in result["reasons"].items()))
    if result["worst_time_bound_s"] is not None:
        lines.append(f"every certified start reaches within {result['worst_time_bound_s']:.1f} s")
    for row in result.get("check", []):
        lines.append(f"check, {row['disturbance']} disturbance: {row['reached']}/{row['runs']} "
                     f"certified starts reached")
    if "exported" in result:
        lines.append(f"controller with the certificate: {result['exported']['path']}")
    lines += [f"wrote {f}" for f in result.get("files", [])]
    return "\n".join(lines)
