"""The paper's figures regenerated from the toolkit's own computations.

:func:`make_figures` writes one PNG per figure (paper Figs. 2, 3(a)–(b), 3(c)–(j),
3(k)–(l), 5(a), 5(b), 7(b), 8, 9(a)–(b), 9(c) and a digital-twin version of
Fig. 10), each with the assumptions it used printed under its axes, and returns
what it wrote.  The computations are the planner's closed forms
(:mod:`hybrid.planner`), the landscape (:mod:`analysis.landscape`), the threshold
schedules (:mod:`hybrid.schedules`) and the Monte Carlo study
(:mod:`analysis.stability`); the plotting is :mod:`analysis.figures` and
:mod:`analysis.study_figures`.

Figure 10 needs bench runs.  This layer does not import the hardware layer, so it
asks the hardware layer's commands through the dispatcher
(:func:`hybrid.cli.run_command`), exactly as a user would: the scenario names are
the choices of ``softdubins twin --scenario``; missing scenarios are run with
``softdubins twin``; the executor logs (existing ones in ``twin_logs``, e.g. a demo
folder's ``twin/``, and those just written) are read with ``softdubins runlog``,
the hardware layer's one reader of its log format.  If those commands are not
installed, the figure is skipped with a note.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis.figures import (
    add_caption,
    plot_critical,
    plot_free_heading_optimum,
    plot_increase_map,
    plot_path_grid,
    plot_threshold_schedules,
    plot_two_segment_increase,
    save,
)
from analysis.parallel import Workers
from analysis.study_figures import plot_reach_rates, plot_trajectory_domains, plot_twin_runs
from hybrid.checks import check_int
from hybrid.controller import Controller, paper_controller
from hybrid.geometry import Pose
from hybrid.planner import plan
from hybrid.schedules import PAPER_SCHEDULE

__all__ = ["FigureFile", "FiguresResult", "make_figures"]

_LOG = logging.getLogger(__name__)

_MODEL = ("model: R_min = 1, world frame x right / y up, θ CCW; modes S+ u1 = 0.37, "
          "S- u1 = -0.41, R u1 = 0.37 with yaw rate -0.37 rad/s (clockwise), paper eq. 16-18")


@dataclass(frozen=True)
class FigureFile:
    """One figure written.

    Attributes
    ----------
    name : str
        File stem (e.g. ``"fig8_domains"``).
    paper : str
        The paper figure it corresponds to.
    path : str
        The PNG.
    assumptions : str
        The caption printed on the figure.
    """

    name: str
    paper: str
    path: str
    assumptions: str

    def to_dict(self) -> dict[str, str]:
        """Return the fields as a dictionary."""
        return {"name": self.name, "paper": self.paper, "path": self.path,
                "assumptions": self.assumptions}


@dataclass(frozen=True)
class FiguresResult:
    """Every figure written, what was skipped, and the time taken (s)."""

    out_dir: str
    files: tuple[FigureFile, ...]
    skipped: tuple[str, ...] = field(default=())
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Return ``{"out_dir", "files", "skipped", "seconds"}``."""
        return {"out_dir": self.out_dir, "files": [f.to_dict() for f in self.files],
                "skipped": list(self.skipped), "seconds": self.seconds}


class _Writer:
    """Saves captioned figures into a folder and remembers them."""

    def __init__(self, out: Path, progress: Callable[[FigureFile], None] | None) -> None:
        self.out = out
        self.files: list[FigureFile] = []
        self.progress = progress

    def __call__(self, fig: Any, name: str, paper: str, assumptions: str) -> None:
        add_caption(fig, f"{paper}. {assumptions}")
        path = save(fig, self.out / f"{name}.png")
        item = FigureFile(name, paper, str(path), assumptions)
        self.files.append(item)
        _LOG.info("wrote %s (%s)", path, paper)
        if self.progress is not None:
            self.progress(item)


def _planning_path(alpha: float, beta: float, d: float, word: str) -> Any:
    """The path of ``word`` in the planning frame: start (0, 0, α), goal (d, 0, β)."""
    return plan(Pose(0.0, 0.0, alpha), d, 0.0, beta, word=word)


def _fig2(write: _Writer) -> None:
    alpha, beta, d = math.pi / 6, math.pi / 4, 4.0
    paths = [_planning_path(alpha, beta, d, w) for w in ("RS+R", "RS-R")]
    titles = [f"({c}) {p.word}: L = {p.length:.3f}, T = {p.duration:.1f} s"
              for c, p in zip("cd", paths, strict=True)]
    fig = plot_path_grid(paths, goals=[(d, 0.0, beta)] * 2, titles=titles,
                         suptitle="Modified Dubins paths between the same poses")
    write(fig, "fig2_modified_dubins", "Paper Fig. 2(c)-(d)",
          f"Planning frame: start (0, 0, α = π/6), goal (d, 0, β = π/4), d = {d:g}; closed "
          f"forms of eq. 6-14 with eq. 10 corrected (Δθ = atan2(cos α − cos β, d + sin β − "
          f"sin α)); {_MODEL}.")


def _fig3(write: _Writer) -> None:
    for tag, alpha in (("a", math.pi / 6), ("b", 7 * math.pi / 6)):
        write(plot_critical(alpha, 10.0), f"fig3{tag}_critical", f"Paper Fig. 3({tag})",
              f"L_RS+R and L_RS-R against β for α = {alpha:.4f} rad, d = 10 (closed forms, "
              "1000 β points); vertical lines: critical angles β_c where the shorter word "
              f"changes (bisection on the word label); {_MODEL}.")
    paths, goals, titles = [], [], []
    letters = iter("cdefghij")
    for alpha, beta, label in ((math.pi / 6, math.pi / 4, "π/6, π/4"),
                               (math.pi / 6, 5 * math.pi / 4, "π/6, 5π/4"),
                               (7 * math.pi / 6, math.pi / 4, "7π/6, π/4"),
                               (7 * math.pi / 6, 5 * math.pi / 4, "7π/6, 5π/4")):
        pair = [_planning_path(alpha, beta, 10.0, w) for w in ("RS+R", "RS-R")]
        best = min(pair, key=lambda p: (round(p.length, 9), p.duration))
        for p in pair:
            mark = " (chosen)" if p is best else ""
            paths.append(p)
            goals.append((10.0, 0.0, beta))
            titles.append(f"({next(letters)}) (α, β) = ({label}): {p.word} "
                          f"L = {p.length:.3f}{mark}")
    fig = plot_path_grid(paths, goals=goals, titles=titles, ncols=4,
                         suptitle="Both prescribed-heading words, d = 10")
    write(fig, "fig3c-j_paths", "Paper Fig. 3(c)-(j)",
          "Planning frame, d = 10; 'chosen': the shorter word, the faster one on a tie "
          f"(lengths within 1e-9); {_MODEL}.")
    ds = (5.0, 10.0, 15.0, 20.0)
    write(plot_free_heading_optimum(ds), "fig3k-l_free_heading", "Paper Fig. 3(k)-(l)",
          f"L*(α, d) = min over β of min(L_RS+R, L_RS-R) and its β*, d in {ds}, 180 α points; "
          f"β* is ambiguous where several β reach L*; {_MODEL}.")


def _fig5(write: _Writer) -> None:
    ds = [0.5 * k for k in range(1, 41)]
    write(plot_increase_map(ds), "fig5a_increase_map", "Paper Fig. 5(a)",
          "Length of the paper's two-segment rule (RS+ for 0 ≤ α < π, else RS-) minus L*, "
          "over α (360 points) and d = 0.5..20 (step 0.5); L* over β of the three-segment "
          f"words; {_MODEL}.")
    write(plot_two_segment_increase((1.0, 2.0, 5.0, 10.0, 20.0)), "fig5b_increase",
          "Paper Fig. 5(b)",
          "Left: the paper's rule; right: the best of RS+, RS-, S+R, S-R; 360 α points; gaps "
          f"where the word has no path (goal inside the start turning circle); {_MODEL}.")


def _fig7(write: _Writer, controller: Controller | None) -> None:
    schedules: list[tuple[str, Any]] = [("paper, eq. 19 (0.1 far; 0.2·(1 - s/s0)^(ln2/ln10))",
                                        PAPER_SCHEDULE)]
    extra = ""
    if controller is not None and controller.schedule != PAPER_SCHEDULE:
        schedules.append((f"controller {controller.name!r}", controller.schedule))
        extra = f"; controller {controller.name!r}: {controller.schedule.to_dict()}"
    write(plot_threshold_schedules(schedules), "fig7b_threshold", "Paper Fig. 7(b)",
          "Threshold v_t (rad) against s/s0 = remaining distance / distance at the start of the "
          f"leg; the paper's two branches meet at s/s0 = 0.9 (0.2·0.1^(ln2/ln10) = 0.1){extra}.")


def _study_caption(study: Any, runs: int) -> str:
    a = study.assumptions()
    return (f"Controller {study.controller!r} (layout {study.layout}); start "
            f"({a['start'][0]:g}, {a['start'][1]:g}, {a['start'][2]:.4f} rad), goal "
            f"({a['goal'][0]:g}, {a['goal'][1]:g}), goal radius {a['goal_radius']:g} R_min, time "
            f"limit {a['time_limit']:.0f} s, Δt = {a['sample_time']:.4f} s, {a['integrator']} "
            f"step (eq. 20), {runs} runs per condition (domains from the first "
            f"{min(runs, 1000)}), noise {a['noise_model']}; reach rates with {a['ci']}; "
            f"seeds {a['seeds']}.")


def _fig8_9(write: _Writer, controller: Controller, runs: int, seed: int,
            workers: Workers) -> None:
    from analysis.stability import PAPER_SCENARIO, run_stability

    study = run_stability(controller, runs=runs, seed=seed, record_runs=min(runs, 1000),
                          workers=workers)
    doms = {(d.condition.noise, d.condition.amplitude): d for d in study.domains}
    caption = _study_caption(study, runs)
    goal = PAPER_SCENARIO.goal
    for name, paper, keys in (("fig8_domains", "Paper Fig. 8(a)-(b)",
                               (("gauss", 0.01), ("uniform", 0.01))),
                              ("fig9ab_domains", "Paper Fig. 9(a)-(b)",
                               (("gauss", 0.02), ("gauss", 0.03)))):
        panels = [doms[k] for k in keys if k in doms]
        fig = plot_trajectory_domains(panels, goal=goal, goal_radius=study.goal_radius,
                                      suptitle="Trajectory domains (grey: cells visited by "
                                               "runs that reach, 0.1 R_min)")
        fig.set_size_inches(11.0, 3.8)  # the panels are wide: less empty space
        write(fig, name, paper, caption)
    write(plot_reach_rates([study], labels=[study.controller]), "fig9c_rates",
          "Paper Fig. 9(c)", caption)


#: Columns of the executor logs that Fig. 10 draws (world frame, mm, rad, s).
_FIG10_COLUMNS = ("t", "x_mm", "y_mm", "theta", "v", "v_t")


def _dispatch(argv: list[str]) -> tuple[int, dict[str, Any] | None]:
    """Run a command through the dispatcher; its printed output goes to the debug log."""
    from hybrid.cli import run_command

    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        code, result = run_command(argv)
    _LOG.debug("softdubins %s: exit %d\n%s", " ".join(argv), code, sink.getvalue())
    return code, result


def _read_logs(paths: list[Path]) -> list[dict[str, Any]]:
    """Fig. 10's columns of executor logs, as arrays, plus ``"goals_mm"`` (in the order
    pursued), read by ``softdubins runlog``.

    Raises
    ------
    ValueError
        A file is not an executor log, or it has no rows.
    """
    if not paths:
        return []
    code, result = _dispatch(["runlog", *map(str, paths), "--columns", ",".join(_FIG10_COLUMNS)])
    if code != 0 or result is None:
        raise ValueError(f"cannot read the executor logs {', '.join(map(str, paths))} "
                         f"('softdubins runlog' exit {code})")
    runs = []
    for entry in result["logs"]:
        if not entry["frames"]:
            raise ValueError(f"executor log {entry['path']!r} has no rows")
        run = {c: np.array(entry["columns"][c], dtype=float) for c in _FIG10_COLUMNS}
        run["goals_mm"] = np.array(entry["goals_mm"], dtype=float).reshape(-1, 2)
        runs.append(run)
    return runs


#: The twin scenarios of paper §V that the figures show (the twin also rehearses bench
#: faults, which are not the paper's).
PAPER_SCENARIOS = ("quadrants", "maze", "wind")


def _twin_logs(folder: Path, controller_file: str | None
               ) -> tuple[dict[str, list[Path]], list[str], str]:
    """Logs of each scenario in ``folder``; runs ``softdubins twin`` for missing ones.

    Returns the logs (scenarios in the twin's order), the scenarios that were run
    here, and why none could be run.
    """
    from hybrid.cli import command_choices

    choices = command_choices("twin", "--scenario")
    if not choices:
        return {}, [], "the 'twin' command is not available (hardware layer not installed)"
    scenarios = [s for s in PAPER_SCENARIOS if s in choices]
    logs = {s: sorted(folder.glob(f"{s}_*.csv")) for s in scenarios}
    ran = []
    for scenario in (s for s in scenarios if not logs[s]):
        argv = ["twin", "--scenario", scenario, "--out", str(folder)]
        if controller_file:
            argv += ["--controller", controller_file]
        code, _ = _dispatch(argv)
        _LOG.info("softdubins %s: exit %d", " ".join(argv), code)
        logs[scenario] = sorted(folder.glob(f"{scenario}_*.csv"))
        ran.append(scenario)
    return logs, ran, ""


#: Panel letters of paper Fig. 10: four quadrant runs, maze, wind, then v(t).
_FIG10_PANELS = {"quadrants": "abcd", "maze": "e", "wind": "g"}


def _fig10(write: _Writer, folder: Path, controller_file: str | None,
           goal_radius_mm: float) -> str:
    logs, ran, why = _twin_logs(folder, controller_file)
    if why:
        return f"Fig. 10: {why}"
    runs = []
    for scenario, paths in logs.items():
        for k, data in enumerate(_read_logs(paths)):
            letters = _FIG10_PANELS.get(scenario, "")
            panel = letters[k] if k < len(letters) else "-"
            data["title"] = (f"({panel}) {scenario}, start heading "
                             f"{math.degrees(data['theta'][0]):.0f}°"
                             if scenario == "quadrants" else f"({panel}) {scenario}")
            data["scenario"] = scenario
            runs.append(data)
    if not runs:
        return f"Fig. 10: no twin logs in {folder}"
    deviation = [i for i, r in enumerate(runs) if r["scenario"] != "quadrants"][::-1]
    fig = plot_twin_runs(runs, goal_radius_mm=goal_radius_mm, deviation=deviation,
                         suptitle="Digital twin: executor on a simulated robot, camera and DG822")
    name = controller_file or "the twin's default (paper modes and schedule, rsminus layout)"
    source = (f"runs made here with controller {name}" if ran else
              "logs read as found (controller: the one that wrote them)")
    if ran and len(ran) < len(logs):
        source = f"{', '.join(ran)} run here with controller {name}; other logs read as found"
    write(fig, "fig10_twin", "Paper Fig. 10 (digital twin)",
          f"Tracked poses from the executor's frame logs in {folder}: {source}. World frame, mm; "
          "camera at 15 fps through the HSV tracker; goal radius drawn "
          f"{goal_radius_mm:g} mm; twin motion noise per frame σ = 0.004 R_min (x, y), 0.01 rad; "
          "scenario 'wind': two kicks. Grey band in the v(t) panels: |v| ≤ v_t.")
    return ""


def make_figures(out_dir: str | Path, *, runs: int = 1000, seed: int = 0, workers: Workers = 2,
                 controller: Controller | None = None, controller_file: str | None = None,
                 twin_logs: str | Path | None = None,
                 progress: Callable[[FigureFile], None] | None = None) -> FiguresResult:
    """Write the paper's figures into ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        Folder for the PNGs (created).
    runs : int, optional
        Monte Carlo runs per noise condition for Figs. 8-9 (paper: 5000).
    seed : int, optional
        Study seed of Figs. 8-9.
    workers : int, Engine or Map, optional
        Processes of the study, or where else to run it (:data:`analysis.parallel.Workers`).
    controller : Controller, optional
        Controller of Figs. 7(b)-9 (default: the paper's).
    controller_file : str, optional
        Its file, passed to ``softdubins twin`` for Fig. 10 (default: the twin's default).
    twin_logs : str or Path, optional
        Folder with executor logs ``<scenario>_<k>.csv``; missing scenarios are run into
        it (default ``out_dir/twin``).
    progress : callable, optional
        Called with each :class:`FigureFile` as it is written.
    """
    check_int("runs", runs, 1)
    t0 = time.perf_counter()
    out = Path(out_dir)
    write = _Writer(out, progress)
    ctrl = controller or paper_controller()
    _fig2(write)
    _fig3(write)
    _fig5(write)
    _fig7(write, controller)
    _fig8_9(write, ctrl, runs, seed, workers)
    twin_ctrl = controller or paper_controller(layout="rsminus")
    note = _fig10(write, Path(twin_logs) if twin_logs else out / "twin", controller_file,
                  twin_ctrl.goal_radius * twin_ctrl.rmin_mm)
    return FiguresResult(str(out), tuple(write.files), (note,) if note else (),
                         time.perf_counter() - t0)
