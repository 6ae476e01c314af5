"""The demo's steps: each one's ``softdubins`` command line, purpose and input files
(:func:`demo_steps`, ending with the :func:`lab_steps`); :mod:`hardware.demo` runs them."""

from __future__ import annotations

import shlex
from dataclasses import dataclass
from pathlib import Path

__all__ = ["LAB_RESPONSE", "LAB_ROBOT", "PLAN_GOAL", "PLAN_START", "Step", "demo_steps",
           "lab_steps"]

#: Start and goal of the demo's planning and export checks (R_min units, deg).
PLAN_START, PLAN_GOAL = "0,0,30", "10,0"

#: The lab twin's hidden robot (``robot --response``: rows of Hz, mm/s, rad/s, linear
#: between rows): S- at 10-20 Hz (-6.5 mm/s), S+ at 30-45 Hz (13 mm/s), R at 50-65 Hz
#: (9 mm/s, -0.36 rad/s: a clockwise arc of radius 25 mm), still at 5, 25 and 70-95 Hz.
LAB_RESPONSE = ("5,0,0;10,-6.5,0;20,-6.5,0;25,0,0;30,13,0;45,13,0;50,9,-0.36;65,9,-0.36;"
                "70,0,0;95,0,0")

#: The rest of the lab robot: R_min 25 mm, twice the twin's default process noise
#: (gauss 0.01 R_min units per frame), one frame of latency, exact arcs.
LAB_ROBOT = ("--rmin-mm", "25", "--response", LAB_RESPONSE, "--noise", "gauss",
             "--amplitude", "0.01", "--latency", "1", "--integrator", "exact",
             "--name", "lab-robot")


@dataclass(frozen=True)
class Step:
    """One command of the demo.

    Parameters
    ----------
    name : str
        Short name (also names the log file).
    argv : tuple of str
        Arguments after ``softdubins``, exactly as a user would type them.
    purpose : str
        One line for the report.
    needs : tuple of (str, str), optional
        Input files and the step that writes each: the step runs only if that step
        succeeded and the file exists.
    """

    name: str
    argv: tuple[str, ...]
    purpose: str
    needs: tuple[tuple[str, str], ...] = ()

    @property
    def command(self) -> str:
        """The shell command a user would type."""
        return shlex.join(("softdubins", *self.argv))


def _budget(quick: bool) -> dict[str, list[str]]:
    """Arguments that set the size of each study, sweep and comparison."""
    if quick:
        return {"stability": ["--runs", "200"],
                "tune": ["--budget", "16", "--population", "8", "--runs", "4",
                         "--held-out-runs", "40", "--robustness-runs", "0"],
                "simulate": ["--runs", "100"],
                "optimality": ["--starts", "30", "--seed", "0"],
                "sweep": ["--frequencies", "15,35,55,80", "--dwell", "10", "--max-runs", "1"],
                "compare": ["--starts", "20", "--runs", "5"]}
    # Sized by what the compiled kernel buys: the paper's 5000 runs per noise condition,
    # 2000 held-out runs (a Wilson interval 0.9 % wide at a reach rate of 0.99).
    return {"stability": ["--layout", "all", "--runs", "5000"],
            "tune": ["--budget", "40", "--population", "8", "--runs", "32",
                     "--held-out-runs", "2000", "--robustness-runs", "200"],
            "simulate": ["--runs", "1000"],
            "optimality": ["--starts", "300", "--seed", "0"],
            "sweep": ["--frequencies", "5:95:5"],
            "compare": ["--starts", "100", "--runs", "20"]}


def demo_steps(out: str | Path, *, quick: bool = False,
               controller: str | Path | None = None) -> list[Step]:
    """The demo's commands, in order.

    Parameters
    ----------
    out : str or Path
        The demo folder (as the user gave it; commands quote it unchanged).
    quick : bool, optional
        Smaller studies.
    controller : str or Path, optional
        Controller file for the export check and the twin (default ``out/controller.toml``,
        written by the tune step).
    """
    from hardware.twin_scenarios import SCENARIOS

    o = Path(out)
    ctrl = str(controller or o / "controller.toml")
    b = _budget(quick)
    steps = [
        Step("plan", ("plan", "--start", PLAN_START, "--goal", PLAN_GOAL, "--deg", "--plot",
                      str(o / "plan" / "path.png"), "--json"),
             "shortest path for a free final heading (paper §III)"),
        Step("verify", ("verify", "--grid", "small", "--out", str(o / "verify"), "--json"),
             "closed-form words against numerical optimal control (small grid)"),
        Step("stability", ("stability", *b["stability"], "--out", str(o / "stability"),
                           "--json"),
             "reach rate of the paper's controller against noise (paper §IV-C, Figs. 8-9)"),
        Step("tune", ("tune", *b["tune"], "--out", ctrl, "--report", str(o / "tune"),
                      "--quiet", "--json"),
             "tune the v_t schedule and layout; export the winner as a controller file"),
        Step("export", ("simulate", "--start", PLAN_START, "--deg", "--goal", PLAN_GOAL,
                        "--controller", ctrl, *b["simulate"], "--plot",
                        str(o / "export" / "closed_loop.png"), "--json"),
             "the exported file loads (hash checked) and drives the simulator"),
    ]
    steps += [Step(f"optimality-{name}", ("optimality", *law, *b["optimality"], "--out",
                                          str(o / "optimality" / name), "--json"),
                   f"closed-loop time over the fastest path's, {what}", needs=needs)
              for name, law, what, needs in (
                  ("paper", ("--layout", "paper"), "the paper's law", ()),
                  ("tuned", ("--controller", ctrl), "the tuned threshold law",
                   ((ctrl, "tune"),) if controller is None else ()),
                  ("synthesis", ("--layout", "synthesis"), "the synthesis layout", ()))]
    steps += [Step(f"twin-{s}", ("twin", "--scenario", s, "--controller", ctrl, "--out",
                                 str(o / "twin"), "--json"),
                   f"executor on the digital twin, scenario {s!r} (paper §V)")
              for s, scenario in SCENARIOS.items() if scenario.goal_headings is None]
    steps += [Step(f"twin-{s}", ("twin", "--scenario", s, "--layout", "synthesis", "--out",
                                 str(o / "twin"), "--json"),
                   f"executor on the digital twin, scenario {s!r}: a goal pose, with the "
                   f"synthesis layout (a threshold law steers to points only)")
              for s, scenario in SCENARIOS.items() if scenario.goal_headings is not None]
    steps += lab_steps(o, quick=quick, controller=ctrl,
                       controller_step=None if controller else "tune")
    if not quick:
        steps.append(Step("figures", ("figures", "--runs", "1000", "--twin-logs",
                                      str(o / "twin"), "--out", str(o / "figures"), "--json"),
                          "the paper's figures (paper's controller; Fig. 10 from the twin "
                          "logs above)"))
    return steps


def lab_steps(out: str | Path, *, quick: bool = False, controller: str | Path,
              controller_step: str | None = "tune") -> list[Step]:
    """The lab's first day: a new robot swept, identified, tuned for, compared and twinned.

    Parameters
    ----------
    out : str or Path
        The demo folder; everything is written under ``out/lab``.
    quick : bool, optional
        Fewer frequencies, shorter dwell, fewer comparison runs.
    controller : str or Path
        The controller tuned for the paper's robot (compared with the lab's).
    controller_step : str or None, optional
        The step that writes ``controller`` (None: an existing file, not checked).
    """
    lab = Path(out) / "lab"
    b = _budget(quick)
    true, sweep = str(lab / "true-robot.toml"), str(lab / "sweep")
    ident, ctrl = str(lab / "identified.toml"), str(lab / "controller.toml")
    theirs = ((str(controller), controller_step),) if controller_step else ()
    return [
        Step("lab-robot", ("robot", "--out", true, *LAB_ROBOT, "--json"),
             "the lab twin's hidden robot: other speeds, R_min 25 mm (the paper's 30), "
             "more noise, one frame of latency"),
        Step("lab-sweep", ("sweep", "--twin", true, *b["sweep"], "--out", sweep, "--arm",
                           "--force", "--json"),
             "sweep the drive frequency on the lab twin, one logged run each",
             needs=((true, "lab-robot"),)),
        Step("lab-identify", ("identify", sweep, "--out", ident, "--plot",
                              str(lab / "response.png"), "--force", "--json"),
             "identify the robot from the sweep logs: modes, R_min, noise, latency",
             needs=((str(lab / "sweep" / "sweep.json"), "lab-sweep"),)),
        Step("lab-tune", ("tune", "--robot", ident, "--out", ctrl, *b["tune"], "--quiet",
                          "--json"),
             "tune a controller on the identified robot file",
             needs=((ident, "lab-identify"),)),
        # --goal-radius-mm: one stopping distance (the paper's 0.25 R_min) for both
        Step("lab-compare", ("compare", str(controller), ctrl, "--robot", true, *b["compare"],
                             "--seed", "1", "--goal-radius-mm", "7.5", "--json"),
             "the controllers tuned for the paper's and for the identified robot, both on "
             "the true robot (held-out seed, the same goal radius in mm)",
             needs=(*theirs, (ctrl, "lab-tune"), (true, "lab-robot"))),
        Step("lab-twin", ("twin", "--scenario", "quadrants", "--controller", ctrl, "--robot",
                          true, "--any-robot", "--out", str(lab / "twin"), "--json"),
             "executor on the lab twin with the lab's controller (--any-robot: it was tuned "
             "for the identified file, not the hidden true robot)",
             needs=((ctrl, "lab-tune"), (true, "lab-robot"))),
    ]
