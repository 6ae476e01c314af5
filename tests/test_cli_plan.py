"""The ``plan`` and ``critical`` commands, run as a user would run them."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from hybrid.cli import main


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hybrid", *args], capture_output=True,
                          text=True, check=False)


def test_plan_json_schema_and_goal(capsys):
    assert main(["plan", "--start", "1,2,30", "--goal", "40,-10,90", "--rmin", "5",
                 "--deg", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"word", "segments", "length", "duration", "final_pose", "family",
                        "objective"}
    assert out["family"] == "complete" and out["objective"] == "length"
    assert out["word"] in ("RS+R", "RS-R", "S+RS+", "S+RS-", "S-RS+", "S-RS-")
    assert {s["mode"] for s in out["segments"]} <= {"R", "S+", "S-"}
    assert math.fsum(s["length"] for s in out["segments"]) == pytest.approx(out["length"])
    end = out["final_pose"]
    assert (end["x"], end["y"]) == pytest.approx((40.0, -10.0), abs=1e-9)
    assert end["theta"] == pytest.approx(math.radians(90.0), abs=1e-9)


def test_plan_free_heading_and_paper_rule(capsys):
    assert main(["plan", "--start", "0,0,3.0", "--goal", "10,0", "--family", "paper",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["word"] == "RS+"
    assert main(["plan", "--start", "0,0,3.0", "--goal", "10,0", "--json"]) == 0
    best = json.loads(capsys.readouterr().out)
    assert best["word"] in ("RS+", "RS-", "S+R", "S-R")


def test_plan_the_fastest_path(capsys):
    # alpha = 2.2764, d = 3.1457 (free heading): the fastest path is S-RS+ with the arc
    # pi - delta that the maximum principle in time predicts, 13.886 s; the shortest path
    # is slower.
    start = f"0,0,{2.2764479911589937}"
    assert main(["plan", "--start", start, "--goal", "3.1456799880266346,0", "--objective",
                 "time", "--json"]) == 0
    fastest = json.loads(capsys.readouterr().out)
    assert fastest["objective"] == "time" and fastest["word"] == "S-RS+"
    assert fastest["duration"] == pytest.approx(13.886453, abs=1e-5)
    assert fastest["segments"][1]["length"] == pytest.approx(math.pi - math.acos(0.37 / 0.41))
    assert main(["plan", "--start", start, "--goal", "3.1456799880266346,0", "--json"]) == 0
    shortest = json.loads(capsys.readouterr().out)
    assert shortest["duration"] > fastest["duration"] and shortest["objective"] == "length"


def test_the_complete_family_beats_the_papers_words_where_the_verifier_found(capsys):
    """The verifier's findings: S+RS- at 300 deg (2.047 R_min against RS±R's 7.848) and,
    for a free heading at alpha = 330 deg, d = 1, S+RS- below the best two-segment word."""
    argv = ["plan", "--start", "0,0,0", "--goal", "1,0,300", "--deg", "--json"]
    assert main(argv) == 0
    best = json.loads(capsys.readouterr().out)
    assert best["word"] == "S+RS-" and best["length"] == pytest.approx(2.0472, abs=1e-4)
    assert main([*argv, "--family", "paper"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert paper["word"] in ("RS+R", "RS-R") and paper["length"] == pytest.approx(7.8480,
                                                                                  abs=1e-4)
    free = ["plan", "--start", "0,0,330", "--goal", "1,0", "--deg", "--json"]
    assert main(free) == 0
    cusp = json.loads(capsys.readouterr().out)
    assert main([*free, "--family", "paper"]) == 0
    two = json.loads(capsys.readouterr().out)
    assert cusp["word"] == "S+RS-" and cusp["length"] < two["length"] - 0.1
    assert (cusp["final_pose"]["x"], cusp["final_pose"]["y"]) == pytest.approx((1.0, 0.0),
                                                                                abs=1e-9)


def test_plan_writes_a_plot(tmp_path, capsys):
    target = tmp_path / "path.png"
    assert main(["plan", "--start", "0,0,0", "--goal", "5,2", "--plot", str(target)]) == 0
    assert target.stat().st_size > 10_000
    assert "plot" in capsys.readouterr().out


def test_critical_json(capsys):
    assert main(["critical", "--alpha", "30", "--d", "10", "--deg", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["beta_c"] and all(0 <= b < 2 * math.pi for b in out["beta_c"])


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["plan", "--start", "0,0", "--goal", "1,1"], 2, "--start needs 3"),
        (["plan", "--start", "0,0,nan", "--goal", "1,1"], 2, "finite"),
        (["plan", "--start", "0,0,0", "--goal", "1,1", "--rmin", "0"], 2, "--rmin"),
        (["plan", "--start", "0,0,0", "--goal", "0.5,-0.5", "--word", "RS+"], 1, "cannot reach"),
        (["plan", "--start", "0,0,0", "--goal", "1,1", "--word", "RS+R"], 1, "free"),
        (["plan", "--start", "0,0,0", "--goal", "1,0,300", "--deg", "--word", "S-RS+"], 1,
         "its straights point the other way"),
        (["plan", "--start", "0,0,0", "--goal", "1,1", "--word", "RSR"], 2, "--word: word"),
        (["plan", "--start", "0,0,0", "--goal", "1,1", "--family", "best"], 2, "--family"),
        (["critical", "--alpha", "0", "--d", "-1"], 2, "--d"),
    ],
)
def test_errors_are_one_line_with_exit_codes(args, code, message):
    result = _run(*args)
    assert result.returncode == code
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_console_script_help_lists_commands():
    # The installed console script sits beside the interpreter (the venv's bin/),
    # whether or not that folder is on PATH.
    script = Path(sys.executable).with_name("softdubins")
    assert script.exists(), f"the softdubins console script is not installed at {script}"
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True, check=False)
    assert result.returncode == 0
    assert "plan" in result.stdout and "critical" in result.stdout


def test_start_up_imports_nothing_heavy():
    # Commands import NumPy and friends when they run, not when the parser is built.
    code = ("import sys; from hybrid.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('numpy', 'matplotlib', 'casadi', 'cv2', 'scipy') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
