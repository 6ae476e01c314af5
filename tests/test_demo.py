"""The end-to-end demo: what it writes, and how it handles failing and interrupted steps.

The fast tests run the demo's orchestration in this process with a dispatcher that
answers the expensive commands with stand-in results (a failing verify, an
unexpected stability result, a real controller file for tune, a small frame log for
the twin) and runs the real ``plan`` and ``simulate``.  The slow test runs ``softdubins demo
--quick`` as a user would, in a subprocess, and checks every file it wrote.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest

from hardware.demo import check_out_dir, demo_steps, run_demo
from hardware.runlog import CsvLog, read_log
from hardware.twin import SCENARIOS
from hybrid.cli import run_command
from hybrid.controller import load_controller, paper_controller, save_controller

LINK = re.compile(r"\]\(([^)\s]+)\)")

Reply = tuple[int, dict[str, Any] | None]


def _option(argv: Sequence[str], name: str) -> str:
    return argv[list(argv).index(name) + 1]


def _fake_twin(argv: Sequence[str]) -> Reply:
    scenario, out = _option(argv, "--scenario"), Path(_option(argv, "--out"))
    log = CsvLog(out / f"{scenario}_0.csv", fsync=False)
    log.open()
    for k in range(5):
        log.write({"frame_id": k, "t": k / 15, "x_mm": 10.0 * k, "y_mm": 0.0, "theta": 0.0,
                   "v": 0.0, "v_t": 0.1, "goal_index": 0, "goal_x_mm": 180.0, "goal_y_mm": 0.0,
                   "mode": "S+"})
    log.close()
    return 0, {"scenario": scenario, "reached": True, "time": 0.3, "frames": 5,
               "max_tracking_error_mm": 0.1, "reasons": ["done"], "output_off": True,
               "controller_given": "--controller" in argv}


def _dispatcher(calls: list[list[str]], *, fail: Sequence[str] = (),
                interrupt: str | None = None) -> Callable[[Sequence[str]], Reply]:
    """Real plan/simulate, stand-ins for the rest; ``fail``: commands that exit 1."""

    def dispatch(argv: Sequence[str]) -> Reply:
        calls.append(list(argv))
        command = argv[0]
        if command == interrupt:
            raise KeyboardInterrupt
        if command in fail:
            print("noise before the error", file=sys.stderr)
            print(f"softdubins {command}: error: stand-in failure", file=sys.stderr)
            return 1, None
        if command in ("plan", "simulate"):
            return run_command([*argv, "--runs", "20"] if command == "simulate" else list(argv))
        if command == "tune":
            path = save_controller(paper_controller(layout="rsminus", name="stand-in"),
                                   _option(argv, "--out"))
            return 0, {"content_hash": load_controller(path).content_hash}
        if command == "twin":
            return _fake_twin(argv)
        return 0, {"unexpected": "shape"}  # verify, stability

    return dispatch


def _links(report: Path) -> list[str]:
    return LINK.findall(report.read_text(encoding="utf-8"))


def test_failed_step_is_marked_and_the_demo_goes_on(tmp_path):
    calls: list[list[str]] = []
    out = tmp_path / "demo"
    result = run_demo(out, quick=True, progress=None, dispatcher=_dispatcher(calls,
                                                                              fail=("verify",)))
    assert [c[0] for c in calls] == ["plan", "verify", "stability", "tune", "simulate",
                                     "twin", "twin", "twin"]
    status = {s.step.name: s.status for s in result.steps}
    assert status.pop("verify") == "FAILED (exit 1)"
    assert set(status.values()) == {"ok"}
    assert not result.ok
    verify = next(s for s in result.steps if s.step.name == "verify")
    assert verify.error == "softdubins verify: error: stand-in failure"
    twin_calls = [c for c in calls if c[0] == "twin"]
    assert all(_option(c, "--controller") == str(out / "controller.toml") for c in twin_calls)
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "FAILED steps: verify" in text
    assert "could not be summarised" in text  # the stand-in stability result
    for link in _links(out / "report.md"):
        assert (out / link).is_file(), link
    assert "plan/path.png" in _links(out / "report.md")
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and 'href="controller.toml"' in html
    summary = json.loads((out / "summary.json").read_text())
    assert [s["name"] for s in summary["steps"]] == [s.name for s in demo_steps(out, quick=True)]
    assert summary["steps"][0]["command"].startswith("softdubins plan --start")
    log = (out / summary["steps"][1]["log"]).read_text()
    assert "stand-in failure" in log and log.startswith("$ softdubins verify")


def test_without_a_tuned_controller_export_fails_and_the_twin_uses_the_default(tmp_path):
    calls: list[list[str]] = []
    result = run_demo(tmp_path / "d", quick=True, progress=None,
                      dispatcher=_dispatcher(calls, fail=("tune",)))
    status = {s.step.name: s.status for s in result.steps}
    assert status["tune"].startswith("FAILED") and status["export"].startswith("FAILED")
    assert "simulate" not in [c[0] for c in calls]
    twins = [c for c in calls if c[0] == "twin"]
    assert len(twins) == len(SCENARIOS)
    assert all("--controller" not in c for c in twins)
    assert all(status[f"twin-{s}"] == "ok" for s in SCENARIOS)


def test_ctrl_c_stops_the_demo_and_the_report_says_what_did_not_run(tmp_path):
    calls: list[list[str]] = []
    result = run_demo(tmp_path / "d", quick=True, progress=None,
                      dispatcher=_dispatcher(calls, interrupt="stability"))
    assert [c[0] for c in calls] == ["plan", "verify", "stability"]
    status = [s.status for s in result.steps]
    assert status[2] == "FAILED (exit 130)"
    assert status[3:] == ["not run"] * (len(status) - 3)
    assert (tmp_path / "d" / "report.md").is_file()


def test_a_second_demo_replaces_the_first_but_other_folders_are_refused(tmp_path):
    out = tmp_path / "d"
    run_demo(out, quick=True, progress=None, dispatcher=_dispatcher([]))
    stale = out / "twin" / "stale_9.csv"
    stale.write_text("old")
    check_out_dir(out)  # an earlier demo's folder is accepted ...
    run_demo(out, quick=True, progress=None, dispatcher=_dispatcher([]))
    assert not stale.exists()  # ... and refreshed
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    with pytest.raises(ValueError, match="not written by the demo"):
        run_demo(other, quick=True, progress=None, dispatcher=_dispatcher([]))
    assert (other / "notes.txt").read_text() == "keep"


def test_the_report_quotes_commands_that_parse(tmp_path):
    """Every step's argument list is accepted by the real command-line parser."""
    from hybrid.cli import build_parser

    parser = build_parser()
    for quick in (True, False):
        for step in demo_steps(tmp_path / "d", quick=quick):
            args = parser.parse_args(list(step.argv))
            assert args.command == step.argv[0]
            assert getattr(args, "json", False), step.command


@pytest.mark.slow
def test_quick_demo_as_a_user_runs_it(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "hybrid", "demo", "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=900)
    summary = json.loads((out / "summary.json").read_text())
    failed = [s["name"] for s in summary["steps"] if s["status"] != "ok"]
    assert proc.returncode == (1 if failed else 0), proc.stderr
    progress = [ln for ln in proc.stderr.splitlines() if re.match(r"\[\d+/\d+\] ", ln)]
    assert len(progress) == len(summary["steps"])
    assert all(re.search(r"\d+\.\d s", ln) for ln in progress)
    assert "Traceback" not in proc.stderr
    links = _links(out / "report.md")
    assert links
    for link in links:
        assert (out / link).is_file(), link
    ctrl = load_controller(out / "controller.toml")
    tune = next(s for s in summary["steps"] if s["name"] == "tune")
    assert ctrl.content_hash == tune["result"]["content_hash"]
    logs = sorted((out / "twin").glob("*.csv"))
    assert {p.name.split("_")[0] for p in logs} == set(SCENARIOS)
    for path in logs:
        run = read_log(path)
        assert run.frames > 10
        assert run["mode"][0] in ("S+", "S-", "R") and run["output_on"].max() == 1
    pngs = sorted(out.rglob("*.png"))
    assert len(pngs) >= 8
    for png in pngs:
        data = png.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, png
    for name in ("plan/path.png", "verify/gap_map.png", "stability/fig9c.png",
                 "tune/before_after.png", "export/closed_loop.png"):
        assert name in links


def test_the_demo_and_the_figures_keep_the_layers_apart():
    code = ("import sys, hardware.demo, hardware.report, hardware.cli; "
            "a = [m for m in sys.modules if m.split('.')[0] == 'analysis']; "
            "import analysis.paper_figures, analysis.figures_cli; "
            "h = [m for m in sys.modules if m.split('.')[0] == 'hardware' and "
            "m not in ('hardware', 'hardware.demo', 'hardware.report', 'hardware.cli')]; "
            "print(a, h)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "[] []"


def test_figure_10_reads_the_twin_logs_through_the_dispatcher(tmp_path):
    from analysis.paper_figures import _fig10, _Writer

    twin = tmp_path / "twin"
    for scenario in SCENARIOS:
        _fake_twin(["twin", "--scenario", scenario, "--out", str(twin)])
    write = _Writer(tmp_path / "figs", None)
    assert _fig10(write, twin, None, goal_radius_mm=7.5) == ""
    (item,) = write.files
    assert item.name == "fig10_twin" and Path(item.path).stat().st_size > 5000
    assert "logs read as found" in item.assumptions
