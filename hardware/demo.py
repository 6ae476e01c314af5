"""Running the end-to-end demo: plan, verify, study, tune, export, the twin, then the lab.

Every step (:mod:`hardware.demo_commands`) is a ``softdubins`` command run in this
process through the dispatcher (:func:`hybrid.cli.run_command`) with the argument
list a user would type, so the report can quote the exact commands and this layer
never imports ``analysis``.  The dispatcher hands back each step's result; its
stdout, stderr and log records go to ``logs/NN_<step>.txt``.  A failing step is
recorded and the demo carries on where it can (the twin falls back to the default
controller when tuning failed; a step whose input file an earlier step did not
write is not run and gets an error).  Ctrl-C (and a twin run ended by SIGINT) stops
the demo after the running step's log is written; the steps not run are marked so,
and the report is still written.

It writes ``report.md`` and ``report.html`` (one page linking everything),
``summary.json`` (each step's command, exit code, seconds and parsed result),
``controller.toml`` (the tuned controller), each command's own folder (:data:`GENERATED`;
``lab/`` holds the lab's first day) and ``logs/``.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import platform
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from hardware.demo_commands import Step, demo_steps
from hardware.report import build_report, render_html, render_markdown
from hybrid.kernel_run import prepared

__all__ = ["DemoResult", "StepResult", "check_out_dir", "run_demo", "run_step"]

_LOG = logging.getLogger(__name__)

#: ``dispatch(argv) -> (exit code, result)``, as :func:`hybrid.cli.run_command`.
Dispatcher = Callable[[Sequence[str]], tuple[int, dict[str, Any] | None]]


@dataclass(frozen=True)
class StepResult:
    """What one step did.

    Attributes
    ----------
    step : Step
    exit_code : int
        The command's exit code (None: not run).
    seconds : float
        Wall time, s.
    result : dict or None
        The command's result, as the dispatcher returned it (what ``--json`` prints).
    log : str
        Log file, relative to the demo folder.
    error : str
        The last line of the step's stderr when it failed.
    note : str
        What the demo changed or checked around the command.
    """

    step: Step
    exit_code: int | None
    seconds: float = 0.0
    result: dict[str, Any] | None = None
    log: str = ""
    error: str = ""
    note: str = ""

    @property
    def ok(self) -> bool:
        """The command ran and exited with 0."""
        return self.exit_code == 0

    @property
    def status(self) -> str:
        """``ok``, ``FAILED (exit N)`` or ``not run``."""
        if self.exit_code is None:
            return "not run"
        return "ok" if self.ok else f"FAILED (exit {self.exit_code})"

    def to_dict(self) -> dict[str, Any]:
        """Return the fields (and the command) as a dictionary."""
        return {"name": self.step.name, "command": self.step.command,
                "purpose": self.step.purpose, "status": self.status,
                "exit_code": self.exit_code, "seconds": self.seconds, "log": self.log,
                "error": self.error, "note": self.note, "result": self.result}


@dataclass(frozen=True)
class DemoResult:
    """The whole demo: its steps, the report files and the machine it ran on."""

    out_dir: Path
    quick: bool
    steps: tuple[StepResult, ...]
    seconds: float
    machine: dict[str, Any] = field(default_factory=dict)
    report_md: Path | None = None
    report_html: Path | None = None

    @property
    def ok(self) -> bool:
        """Every step succeeded."""
        return all(s.ok for s in self.steps)

    def to_dict(self) -> dict[str, Any]:
        """Return the summary as a dictionary."""
        return {"out_dir": str(self.out_dir), "quick": self.quick, "ok": self.ok,
                "seconds": self.seconds, "machine": self.machine,
                "report": None if self.report_md is None else str(self.report_md),
                "report_html": None if self.report_html is None else str(self.report_html),
                "steps": [s.to_dict() for s in self.steps]}


def _missing_input(step: Step, done: dict[str, StepResult]) -> str:
    """Why ``step`` cannot run: an input its step did not write ("" if none is missing)."""
    for path, producer in step.needs:
        res = done.get(producer)
        if res is None or not res.ok:
            why = "did not run" if res is None else "failed"
            return f"{path} was not written ({producer} {why})"
        if not Path(path).is_file():
            return f"{path} was not written by {producer}"
    return ""


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.replace("\r", "\n").splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def run_step(step: Step, out: str | Path, index: int, *,
             dispatcher: Dispatcher | None = None) -> StepResult:
    """Run one command in this process, capturing its output into ``out/logs``.

    Parameters
    ----------
    step : Step
    out : str or Path
        The demo folder.
    index : int
        Step number (names the log file).
    dispatcher : callable, optional
        ``dispatch(argv) -> (exit code, result)`` (default :func:`hybrid.cli.run_command`).

    Raises
    ------
    KeyboardInterrupt
        Re-raised after the log is written when the command was interrupted.
    """
    from hybrid.cli import run_command

    dispatch = dispatcher or run_command
    rel = Path("logs") / f"{index:02d}_{step.name}.txt"
    log_path = Path(out) / rel
    log_path.parent.mkdir(parents=True, exist_ok=True)
    stdout, stderr, records = io.StringIO(), io.StringIO(), io.StringIO()
    handler = logging.StreamHandler(records)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    t0 = time.perf_counter()
    code, result = 1, None
    try:
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code, result = _call(dispatch, step.argv, stderr)
    except KeyboardInterrupt:
        code = 130
    finally:
        seconds = time.perf_counter() - t0
        root.removeHandler(handler)
        handler.close()
        log_path.write_text(f"$ {step.command}\n# exit {code}, {seconds:.1f} s\n## stdout\n"
                            f"{stdout.getvalue()}\n## stderr\n{stderr.getvalue()}\n"
                            f"## log records\n{records.getvalue()}", encoding="utf-8")
    if code == 130:
        raise KeyboardInterrupt
    error = "" if code == 0 else _last_line(stderr.getvalue())
    return StepResult(step, code, seconds, result, str(rel), error)


def _call(dispatch: Dispatcher, argv: Sequence[str],
          stderr: io.StringIO) -> tuple[int, dict[str, Any] | None]:
    """Run the dispatcher; an unexpected exception (a bug in a command) becomes exit
    code 1, its traceback and a one-line error recorded in the step's ``stderr``."""
    try:
        return dispatch(list(argv))
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # record it, keep the demo going
        import traceback

        stderr.write(traceback.format_exc())
        stderr.write(f"softdubins {argv[0]}: error: {type(exc).__name__}: {exc}\n")
        return 1, None


def _machine() -> dict[str, Any]:
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - platforms without load averages
        load = []
    return {"cores": os.cpu_count(), "load_average_1_5_15": load,
            "python": platform.python_version(), "platform": platform.platform()}


def _export_check(result: StepResult, ctrl: Path, tune: StepResult | None) -> StepResult:
    """Check the exported file with the bench's loader (hash from ``tune``); copy nothing."""
    from hardware.executor import load_checked_controller

    expected = (tune.result or {}).get("content_hash") if tune is not None and tune.ok else None
    try:
        loaded = load_checked_controller(ctrl, expected)
    except (OSError, ValueError) as exc:
        return replace(result, exit_code=result.exit_code or 1, error=str(exc),
                       note="bench loader refused the file")
    compared = "hash matches tune" if expected else "hash not compared (tune failed)"
    return replace(result, note=f"bench loader accepted {ctrl.name} "
                                f"({loaded.content_hash[:19]}...), {compared}")


def _fallback_twin(step: Step) -> Step:
    """The twin step without ``--controller`` (the default paper controller)."""
    i = step.argv.index("--controller")
    return Step(step.name, step.argv[:i] + step.argv[i + 2:],
                step.purpose + " (default controller: tuning failed)")


def run_demo(out_dir: str | Path, *, quick: bool = False,
             progress: Callable[[int, int, StepResult, float], None] | None = None,
             announce: Callable[[int, int, Step], None] | None = None,
             dispatcher: Dispatcher | None = None) -> DemoResult:
    """Run every step into ``out_dir`` and write the report.

    Parameters
    ----------
    out_dir : str or Path
        The demo folder (created; existing files of the same names are replaced).
    quick : bool, optional
        Smaller studies, a four-frequency lab sweep.
    progress : callable, optional
        ``progress(index, total, step_result, elapsed_s)`` after each step.
    announce : callable, optional
        ``announce(index, total, step)`` before each step that runs.
    dispatcher : callable, optional
        ``dispatch(argv) -> (exit code, result)`` (default :func:`hybrid.cli.run_command`).

    Returns
    -------
    DemoResult
        With ``steps`` in order; steps after a Ctrl-C are ``not run``.
    """
    out = Path(out_dir)
    _refresh(out)
    ctrl = out / "controller.toml"
    machine = {**_machine(), "quick": quick}
    steps = demo_steps(out, quick=quick)
    prepared()  # after an install: the kernel compiles in the background from the start
    results: list[StepResult] = []
    t0 = time.perf_counter()
    interrupted = False
    for i, step in enumerate(steps, 1):
        if interrupted:
            results.append(StepResult(step, None, note="interrupted"))
            continue
        by_name = {r.step.name: r for r in results}
        tune = by_name.get("tune")
        if (step.name.startswith("twin") and "--controller" in step.argv
                and (tune is None or not tune.ok or not ctrl.exists())):
            step = _fallback_twin(step)
        missing = _missing_input(step, by_name)
        if step.name == "export" and not ctrl.exists():
            res = StepResult(step, 1, error=f"{ctrl} was not written (tune failed)")
        elif missing:
            res = StepResult(step, 1, error=missing)
        else:
            if announce is not None:
                announce(i, len(steps), step)
            try:
                res = run_step(step, out, i, dispatcher=dispatcher)
            except KeyboardInterrupt:
                interrupted = True
                res = StepResult(step, 130, error="interrupted",
                                 log=f"logs/{i:02d}_{step.name}.txt")
            if step.name == "export" and res.ok:
                res = _export_check(res, ctrl, tune)
        _LOG.info("%s: %s in %.1f s", step.name, res.status, res.seconds)
        results.append(res)
        if progress is not None:
            progress(i, len(steps), res, time.perf_counter() - t0)
    machine["load_average_end"] = _machine()["load_average_1_5_15"]
    return _write_outputs(DemoResult(out, quick, tuple(results), time.perf_counter() - t0,
                                     machine))


#: What the demo writes into its folder (removed before a new demo in the same folder).
GENERATED = ("plan", "verify", "stability", "tune", "export", "twin", "lab", "figures",
             "logs")


#: Marks a folder as written by the demo (so a later demo may replace its contents).
MARKER = ".softdubins-demo"


def check_out_dir(out_dir: str | Path) -> Path:
    """The demo folder, if the demo may write it: new, empty, or an earlier demo's.

    Raises
    ------
    ValueError
        ``out_dir`` is a file, or a non-empty folder the demo did not write.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out_dir {str(out)!r} is a file, not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise ValueError(f"out_dir {str(out)!r} is not empty and was not written by the demo; "
                         "choose a new folder")
    return out


def _refresh(out: Path) -> None:
    """Create the folder, or empty one an earlier demo wrote, so that the report never
    links a stale file (:func:`check_out_dir` first: a foreign folder is not touched)."""
    check_out_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    for name in GENERATED:
        shutil.rmtree(out / name, ignore_errors=True)
    for name in ("controller.toml", "report.md", "report.html", "summary.json"):
        (out / name).unlink(missing_ok=True)
    (out / MARKER).write_text("written by softdubins demo\n", encoding="utf-8")


def _write_outputs(demo: DemoResult) -> DemoResult:
    out = demo.out_dir
    md, html = out / "report.md", out / "report.html"
    done = replace(demo, report_md=md, report_html=html)
    summary = done.to_dict()
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str),
                                      encoding="utf-8")
    blocks = build_report(summary, out)
    md.write_text(render_markdown(blocks), encoding="utf-8")
    html.write_text(render_html(blocks, title="softdubins demo"), encoding="utf-8")
    return done
