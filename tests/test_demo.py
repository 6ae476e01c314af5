"""The end-to-end demo: what it writes, and how it handles failing and interrupted steps.

The fast tests run the demo's orchestration in this process with a dispatcher that
answers the expensive commands with stand-in results (a failing verify, an
unexpected stability result, a real controller file for tune, a small frame log for
the twin, a sweep index, an identification and a comparison for the lab) and runs the
real ``plan``, ``simulate`` and ``robot``.  The slow test runs ``softdubins demo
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

from hardware.demo import check_out_dir, run_demo
from hardware.demo_commands import LAB_RESPONSE, demo_steps
from hardware.runlog import CsvLog, read_log
from hardware.twin_scenarios import SCENARIOS
from hybrid.cli import run_command
from hybrid.controller import paper_controller
from hybrid.controller_file import load_controller, save_controller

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


def _fake_sweep(argv: Sequence[str]) -> Reply:
    out = Path(_option(argv, "--out"))
    out.mkdir(parents=True)
    (out / "sweep.json").write_text('{"runs": []}')
    return 0, {"out": str(out), "runs": [], "frames": 0}


def _mode(hz: float, speed: float, yaw: float) -> dict[str, Any]:
    return {"frequency_hz": hz, "speed_mm_s": speed, "speed_mm_s_ci": [speed - 0.5, speed + 0.5],
            "yaw_rate_rad_s": yaw, "yaw_rate_rad_s_ci": [yaw - 0.02, yaw + 0.02]}


def _fake_identify(argv: Sequence[str]) -> Reply:
    """What identify might find on the lab robot (true: S+ 13, S- -6.5, R 9 mm/s)."""
    out, plot = Path(_option(argv, "--out")), Path(_option(argv, "--plot"))
    out.write_text("stand-in robot file")
    plot.write_bytes(b"\x89PNG\r\n\x1a\n stand-in")
    return 0, {"rmin_mm": 26.5, "rmin_mm_ci": [24.0, 29.0], "latency_frames": 1,
               "modes": {"S+": _mode(35.0, 12.3, -0.016), "S-": _mode(15.0, -6.9, 0.002),
                         "R": _mode(55.0, 9.6, -0.362)},
               "noise": {"kind": "gauss", "amplitude": 0.0095}, "robot_file": str(out),
               "plot": str(plot)}


def _fake_compare(argv: Sequence[str]) -> Reply:
    def row(name: str, rate: float, mean: float) -> dict[str, Any]:
        return {"name": name, "reach_rate": rate, "reach_ci": [rate - 0.05, 1.0], "runs": 100,
                "mean_time_s": mean, "median_time_s": mean - 2, "goal_radius_mm": 7.5}

    return 0, {"starts": 20, "runs_per_start": 5, "seed": int(_option(argv, "--seed")),
               "rows": [row("controller", 0.9, 40.0), row("controller", 0.99, 30.0)],
               "paired_time_ratio": {"controller/controller": 0.75}}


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
        if command in ("plan", "simulate", "robot"):
            return run_command([*argv, "--runs", "20"] if command == "simulate" else list(argv))
        if command == "tune":
            path = save_controller(paper_controller(layout="rsminus", name="stand-in"),
                                   _option(argv, "--out"))
            return 0, {"content_hash": load_controller(path).content_hash}
        fakes = {"twin": _fake_twin, "sweep": _fake_sweep, "identify": _fake_identify,
                 "compare": _fake_compare}
        if command in fakes:
            return fakes[command](argv)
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
                                     "optimality", "optimality", "optimality",
                                     "twin", "twin", "twin", "twin", "twin", "robot", "sweep",
                                     "identify",
                                     "tune", "compare", "twin"]
    status = {s.step.name: s.status for s in result.steps}
    assert status.pop("verify") == "FAILED (exit 1)"
    assert set(status.values()) == {"ok"}
    assert not result.ok
    verify = next(s for s in result.steps if s.step.name == "verify")
    assert verify.error == "softdubins verify: error: stand-in failure"
    *twin_calls, lab_twin = [c for c in calls if c[0] == "twin"]
    docks = [c for c in twin_calls if _option(c, "--scenario") in ("dock", "maze-poses")]
    assert [_option(c, "--layout") for c in docks] == ["synthesis"] * 2  # poses: no threshold
    assert all(_option(c, "--controller") == str(out / "controller.toml") for c in twin_calls
               if c not in docks)
    assert _option(lab_twin, "--controller") == str(out / "lab" / "controller.toml")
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
    assert len(twins) == len(SCENARIOS)  # not the lab twin: the lab's tune failed too
    assert all("--controller" not in c for c in twins)
    assert all(status[f"twin-{s}"] == "ok" for s in SCENARIOS)
    errors = {s.step.name: s.error for s in result.steps}
    assert errors["lab-compare"] == (f"{tmp_path / 'd' / 'controller.toml'} was not written "
                                     "(tune failed)")
    assert "compare" not in [c[0] for c in calls]


def test_the_quick_demo_ends_with_the_lab_steps_in_order(tmp_path):
    out, lab = tmp_path / "d", tmp_path / "d" / "lab"
    steps = {s.name: s for s in demo_steps(out, quick=True)}
    names = list(steps)
    assert names[-6:] == ["lab-robot", "lab-sweep", "lab-identify", "lab-tune", "lab-compare",
                          "lab-twin"]
    assert names.index("lab-robot") > max(names.index(f"twin-{s}") for s in SCENARIOS)
    true, ident, ctrl = lab / "true-robot.toml", lab / "identified.toml", lab / "controller.toml"
    tune = steps["tune"].argv
    budget = tune[1:tune.index("--out")]
    expected = {
        "lab-robot": ["robot", "--out", true, "--rmin-mm", "25", "--response", LAB_RESPONSE,
                      "--noise", "gauss", "--amplitude", "0.01", "--latency", "1",
                      "--integrator", "exact", "--name", "lab-robot", "--json"],
        "lab-sweep": ["sweep", "--twin", true, "--frequencies", "15,35,55,80", "--dwell", "10",
                      "--max-runs", "1", "--out", lab / "sweep", "--arm", "--force", "--json"],
        "lab-identify": ["identify", lab / "sweep", "--out", ident, "--plot",
                         lab / "response.png", "--force", "--json"],
        "lab-tune": ["tune", "--robot", ident, "--out", ctrl, *budget, "--quiet", "--json"],
        "lab-compare": ["compare", out / "controller.toml", ctrl, "--robot", true, "--starts",
                        "20", "--runs", "5", "--seed", "1", "--goal-radius-mm", "7.5", "--json"],
        "lab-twin": ["twin", "--scenario", "quadrants", "--controller", ctrl, "--robot", true,
                     "--any-robot", "--out", lab / "twin", "--json"],
    }
    for name, argv in expected.items():
        assert list(steps[name].argv) == [str(a) for a in argv], name
        assert steps[name].purpose and "\n" not in steps[name].purpose
    assert LAB_RESPONSE == ("5,0,0;10,-6.5,0;20,-6.5,0;25,0,0;30,13,0;45,13,0;50,9,-0.36;"
                            "65,9,-0.36;70,0,0;95,0,0")
    full = {s.name: s.argv for s in demo_steps(out, quick=False)}
    assert "5:95:5" in full["lab-sweep"] and "--dwell" not in full["lab-sweep"]
    assert full["lab-compare"][-9:] == ("--starts", "100", "--runs", "20", "--seed", "1",
                                        "--goal-radius-mm", "7.5", "--json")
    assert list(full)[-2:] == ["lab-twin", "figures"]


def test_the_report_sets_the_identified_robot_beside_the_true_one(tmp_path):
    out = tmp_path / "d"
    result = run_demo(out, quick=True, progress=None, dispatcher=_dispatcher([]))
    assert {s.step.name: s.status for s in result.steps if s.step.name.startswith("lab")} == {
        name: "ok" for name in ("lab-robot", "lab-sweep", "lab-identify", "lab-tune",
                                "lab-compare", "lab-twin")}
    assert (out / "lab" / "true-robot.toml").is_file()
    text = (out / "report.md").read_text(encoding="utf-8")
    lab = text[text.index("## A new robot on the bench (the lab's first day)"):]
    lab = lab[:lab.index("## All files")]
    # identified [95 % CI] beside the truth at the chosen frequency
    assert "| S+ | 35 | 12.30 [11.80, 12.80] | 13.00 | -0.016 [-0.036, 0.004] | 0.000 |" in lab
    assert "| S- | 15 | -6.90 [-7.40, -6.40] | -6.50 |" in lab
    assert "| R | 55 | 9.60 [9.10, 10.10] | 9.00 | -0.362 [-0.382, -0.342] | -0.360 |" in lab
    assert ("| R_min (mm) | 26.50 [24.00, 29.00] | 25.00 (true speed / \\|yaw rate\\| at "
            "55 Hz) |") in lab
    assert "| latency (frames) | 1 | 1 |" in lab
    assert "| noise kind | gauss | gauss |" in lab
    assert "| noise amplitude (mm per frame) | 0.252 (0.0095 identified R_min) | 0.250" in lab
    assert "![identified speed and yaw rate against frequency](lab/response.png)" in lab
    assert ("| tuned for the paper's robot (controller.toml) | 0.900 [0.850, 1.000] | 40.0 | "
            "38.0 | 7.50 |") in lab
    assert "| tuned for the identified robot (lab/controller.toml) | 0.990" in lab
    assert "seed 1 (held out" in lab
    assert "reach): 0.750 (the controller tuned on the identified robot is faster)." in lab
    assert "both stop within 7.5 mm of the goal" in lab  # the same radius in mm
    assert "| quadrants | reached |" in lab and "lab/twin/quadrants_0.csv" in lab
    for link in _links(out / "report.md"):
        assert (out / link).is_file(), link


def test_a_lab_step_whose_input_is_missing_does_not_run(tmp_path):
    calls: list[list[str]] = []
    out = tmp_path / "d"
    result = run_demo(out, quick=True, progress=None,
                      dispatcher=_dispatcher(calls, fail=("identify",)))
    assert [c[0] for c in calls][-3:] == ["robot", "sweep", "identify"]  # no lab tune on
    res = {s.step.name: s for s in result.steps}
    ident = out / "lab" / "identified.toml"
    assert res["lab-tune"].status == "FAILED (exit 1)" and not res["lab-tune"].log
    assert res["lab-tune"].error == f"{ident} was not written (lab-identify failed)"
    ctrl = out / "lab" / "controller.toml"
    for name in ("lab-compare", "lab-twin"):
        assert res[name].error == f"{ctrl} was not written (lab-tune failed)"
    assert not (out / "lab" / "twin").exists()
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "No identified-vs-true table: step lab-identify FAILED (exit 1)" in text
    assert "No comparison on the true robot: step lab-compare FAILED (exit 1)" in text
    assert "lab-tune failed" in text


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
    stale_lab = out / "lab" / "sweep" / "sweep-999.000Hz.csv"
    stale_lab.write_text("old")
    check_out_dir(out)  # an earlier demo's folder is accepted ...
    run_demo(out, quick=True, progress=None, dispatcher=_dispatcher([]))
    assert not stale.exists() and not stale_lab.exists()  # ... and refreshed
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
                          capture_output=True, text=True, timeout=1500)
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
                 "tune/before_after.png", "export/closed_loop.png", "lab/response.png",
                 "lab/twin/quadrants.png"):
        assert name in links
    lab_ctrl = load_controller(out / "lab" / "controller.toml")
    assert lab_ctrl.robot is not None and lab_ctrl.robot.name == "identified"
    assert "| R_min (mm) |" in (out / "report.md").read_text(encoding="utf-8")


def test_the_demo_and_the_figures_keep_the_layers_apart():
    code = ("import sys, hardware.demo, hardware.report, hardware.cli; "
            "a = [m for m in sys.modules if m.split('.')[0] == 'analysis']; "
            "import analysis.paper_figures, analysis.figures_cli; "
            "h = [m for m in sys.modules if m.split('.')[0] == 'hardware' and "
            "m not in ('hardware', 'hardware.demo', 'hardware.demo_commands', "
            "'hardware.report', 'hardware.cli')]; "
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
