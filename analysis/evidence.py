"""The tuned controller and its evidence: what the controller file records about itself.

:func:`tuned_controller` builds, once, the controller that :func:`analysis.tuning.tune`
found, carrying as evidence its training and held-out objectives, its held-out reach
rates (:class:`analysis.comparison.Comparison`) with confidence intervals, runs and
seeds, the tuning settings, the :func:`package_versions` and the planner
:func:`verification_evidence`.  :func:`export_controller` writes it to a controller
file (:func:`hybrid.controller_file.save_controller`).
"""

from __future__ import annotations

import math
import platform
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

from analysis.parallel import Workers
from analysis.stability import RateRow, Scenario, study_robot
from hybrid.controller import Controller
from hybrid.controller_file import save_controller

if TYPE_CHECKING:
    from analysis.comparison import Comparison
    from analysis.tuning import TuningResult

__all__ = [
    "export_controller",
    "package_versions",
    "tuned_controller",
    "verification_evidence",
]


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages the result depends on."""
    out = {"python": platform.python_version()}
    for name in ("numpy", "scipy", "softdubins"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def verification_evidence(grid: str | None = "small", workers: Workers = 1) -> dict[str, Any]:
    """Evidence record of the planner verification (:mod:`analysis.verify`), if available.

    Returns a record with ``value`` = the restricted maximum relative error when the
    verification ran, or ``value`` = -1 and a note saying why it did not.
    """
    if grid is None:
        return {"metric": "verification", "value": -1.0, "note": "verification not run "
                "(disabled)"}
    try:
        from analysis.verify import run_verification
    except ImportError as exc:
        return {"metric": "verification", "value": -1.0,
                "note": f"verification not run: analysis.verify unavailable ({exc})"}
    report = run_verification(grid, processes=workers)
    summary = report.summary()
    return {"metric": "verification_restricted_max_rel_err",
            "value": float(summary["restricted_max_rel_err"]),
            "source": f"analysis.verify.run_verification({grid!r})",
            "note": "closed-form planner words against numerical optimal control",
            "conditions": {"grid": grid, "cases": float(summary["cases"]),
                           "unrestricted_not_optimal": float(len(
                               summary["unrestricted_not_optimal"])),
                           "free_heading_not_optimal": float(len(
                               summary["free_heading_not_optimal"])),
                           "seconds": float(summary["seconds"])}}


def tuned_controller(result: TuningResult, comparison: Comparison | None = None, *,
                     source: str = "", verification: dict[str, Any] | None = None) -> Controller:
    """The winning controller, carrying its evidence.

    Evidence: held-out reach rates of the tuned controller for every noise condition
    and robustness case (with CIs, runs, seeds), the training and held-out
    objectives, the tuning settings, package versions and the verification record.

    Parameters
    ----------
    result : TuningResult
        From :func:`analysis.tuning.tune`; the controller is ``result.best.controller``.
    comparison : Comparison, optional
        Held-out comparison with a controller labelled ``"tuned"``.
    source : str, optional
        The command that produced it (default: the function names).
    verification : dict, optional
        A :func:`verification_evidence` record (default: "not run").
    """
    index = comparison.names.index("tuned") if comparison is not None else -1
    scen = result.spec.scenario
    robot = study_robot(result.best.controller, result.spec.robot)
    versions = package_versions()
    evidence: list[dict[str, Any]] = [{
        "metric": "tuning_objective_train", "value": result.best.objective,
        "source": source or "analysis.tuning.tune",
        "note": "J = (1-R) + (T + 1e-3*S/(1+S)) / (2*C*n), lexicographic in reach rate R, "
                "then mean time T/time_limit, then switches S; lower is better",
        "conditions": {"budget": float(result.budget), "evaluations": float(result.evaluations),
                       "seed": float(result.seed), "runs": float(result.spec.runs),
                       "seconds": result.seconds, "workers": float(result.workers),
                       "paper_objective_train": result.paper.objective,
                       "train_reach_rate": result.best.reach_rate,
                       "paper_train_reach_rate": result.paper.reach_rate,
                       "train_seeds": ",".join(str(s) for s in result.spec.seeds),
                       "train_runs_per_start": float(result.spec.runs),
                       "train_starts": _starts_text(result.spec.scenarios),
                       "train_goal": ",".join(f"{v:g}" for v in scen.goal),
                       "train_integrator": robot.integrator,
                       "train_time_limit": scen.limit,
                       "train_conditions": ",".join(c.label for c in result.spec.conditions),
                       **versions}}]
    if comparison is not None:
        others = {f"objective_{n}": j for n, j in zip(comparison.names, comparison.objectives,
                                                       strict=True) if n != "tuned"}
        evidence.append({"metric": "tuning_objective_held_out",
                         "value": comparison.objectives[index],
                         "note": "same J on the held-out seeds", "conditions": others})
        study = comparison.stability[index]
        for row in study.rows:
            evidence.append(_rate_evidence(row, source, {
                "role": "held_out", "integrator": robot.integrator,
                "start": list(scen.start), "goal": list(scen.goal),
                "time_limit": scen.limit}))
        for case, row in zip(comparison.cases, comparison.robustness[index], strict=True):
            evidence.append(_rate_evidence(row, source, {
                "role": "robustness", "case": case.name, "kind": case.kind,
                "case_value": case.value}))
        if comparison.quadrants:
            for q, row in zip(comparison.quadrant_scenarios, comparison.quadrants[index],
                              strict=True):
                evidence.append(_rate_evidence(row, source, {
                    "role": "quadrant", "start": list(q.start), "goal": list(q.goal),
                    "time_limit": q.limit, "integrator": robot.integrator}))
    evidence.append(verification or verification_evidence(None))
    return result.best.controller.replace(name="tuned", description=(
        f"Tuned by differential evolution ({result.evaluations} evaluations, seed "
        f"{result.seed}): {result.best.candidate.describe()}."), evidence=tuple(evidence))


def _starts_text(scenarios: Sequence[Scenario]) -> str:
    """Starts as ``"x,y,theta_deg;..."`` (R_min units, degrees CCW)."""
    return ";".join(f"{s.start[0]:g},{s.start[1]:g},{math.degrees(s.start[2]):g}"
                    for s in scenarios)


def _rate_evidence(row: RateRow, source: str, extra: dict[str, Any]) -> dict[str, Any]:
    return {"metric": "reach_rate", "value": row.reach_rate, "ci": list(row.ci),
            "runs": row.runs, "source": source or "analysis.comparison.compare",
            "conditions": {"noise": row.noise, "amplitude": row.amplitude,
                           "seed": str(row.seed), **extra}}


def export_controller(ctrl: Controller, path: str | Path) -> tuple[Path, str]:
    """Save via :func:`hybrid.controller_file.save_controller`; returns (path, content hash)."""
    return save_controller(ctrl, path), ctrl.content_hash
