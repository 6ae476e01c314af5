"""Every registered command: help with examples, --json, one-line errors with the right code."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest
from cli_checks import assert_one_line_error, run_cli

import hybrid.cli
from hybrid.cli import (
    CommandResult,
    add_command,
    build_parser,
    command_choices,
    main,
    run_command,
)


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


COMMANDS = sorted(_subcommands())


def test_every_layer_registers_its_commands():
    expected = {"plan", "critical", "increase", "verify", "simulate", "stability", "tune",
                "figures", "calibrate", "twin", "deploy", "demo", "certify"}
    assert expected <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_exits_0_with_examples_of_that_command(command, capsys):
    code, out, _ = run_cli([command, "--help"], capsys)
    assert code == 0
    assert "\nexamples:\n" in out
    examples = [ln.strip() for ln in out.split("\nexamples:\n", 1)[1].splitlines()
                if ln.strip().startswith("softdubins")]
    assert examples, out
    assert all(ln.startswith(f"softdubins {command}") for ln in examples)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_can_print_json(command):
    options = {o for a in _subcommands()[command]._actions for o in a.option_strings}
    assert "--json" in options


@pytest.mark.parametrize("command", COMMANDS)
def test_unknown_option_is_a_one_line_usage_error(command, capsys):
    code, out, err = run_cli([command, "--no-such-option"], capsys)
    assert code == 2
    assert out == ""
    assert_one_line_error(err, command)


#: Bad values each command must refuse as usage errors (exit 2), before any work.
BAD_VALUES = [
    ["plan", "--start", "1,2", "--goal", "3,4"],
    ["plan", "--start", "0,0,nan", "--goal", "3,4"],
    ["plan", "--start", "0,0,0", "--goal", "3,4", "--rmin", "-1"],
    ["critical", "--alpha", "nan", "--d", "1"],
    ["plan", "--start", "0,0,0", "--goal", "1e308,1e308,0"],  # overflows: inf length
    ["plan", "--start", "0,0,0", "--goal", "1e200,0"],  # the arcs drown in rounding
    ["increase", "--d", "-1"],
    ["increase", "--d", "1e308"],  # printed inf, -inf % and nan
    ["increase", "--n-alpha", "360000000"],  # would hold every point in memory at once
    ["verify", "--grid", "small", "--processes", "0"],
    ["simulate", "--start", "0,0,0", "--goal", "5,0", "--runs", "0"],
    ["simulate", "--start", "0,0,0", "--goal", "5,0", "--amplitude", "inf"],
    ["simulate", "--start", "0,0,1e308", "--goal", "5,0"],  # cos and wrapping are noise
    ["simulate", "--start", "0,0,0", "--goal", "5,0,1e308", "--layout", "synthesis"],
    ["stability", "--runs", "0"],
    ["stability", "--layout", "nonsense"],
    ["tune", "--budget", "1"],
    ["figures", "--runs", "0"],
    ["twin", "--scenario", "nowhere"],
    ["runlog", "some.csv", "--columns", "t,no_such_column"],
    ["calibrate", "--image", "floor.png", "--points", "1,2,3,4", "--out", "cal.toml"],
]


@pytest.mark.parametrize("argv", BAD_VALUES, ids=[" ".join(a) for a in BAD_VALUES])
def test_bad_values_are_one_line_usage_errors(argv, capsys):
    code, _, err = run_cli(argv, capsys)
    assert code == 2
    assert_one_line_error(err, argv[0])


def test_demo_refuses_a_folder_it_did_not_write(tmp_path, capsys):
    (tmp_path / "precious.txt").write_text("keep me")
    code, _, err = run_cli(["demo", "--quick", "--out", str(tmp_path)], capsys)
    assert code == 2
    assert_one_line_error(err, "demo")
    assert (tmp_path / "precious.txt").read_text() == "keep me"


def test_failure_is_one_line_with_exit_1(tmp_path, capsys):
    missing = tmp_path / "missing.toml"
    code, _, err = run_cli(["simulate", "--start", "0,0,0", "--goal", "5,0", "--controller",
                         str(missing)], capsys)
    assert code == 1
    assert_one_line_error(err, "simulate")


def test_console_entry_point_gives_the_same_one_line_error():
    proc = subprocess.run([sys.executable, "-m", "hybrid", "plan", "--start", "0,0"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert_one_line_error(proc.stderr, "plan")
    top = subprocess.run([sys.executable, "-m", "hybrid", "no-such-command"],
                         capture_output=True, text=True, timeout=60)
    assert top.returncode == 2
    assert top.stderr.count("\n") == 1 and "Traceback" not in top.stderr


def test_a_reader_that_leaves_early_gets_no_traceback():
    # `softdubins simulate ... | head -1`: the pipe is closed before the result is printed
    import os

    read, write = os.pipe()
    os.close(read)
    with os.fdopen(write, "w") as out:
        proc = subprocess.run([sys.executable, "-m", "hybrid", "simulate", "--start", "0,0,0",
                               "--goal", "5,0", "--runs", "2", "--json"], stdout=out,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    assert proc.returncode == 141  # 128 + SIGPIPE, as a shell reports a piped command
    assert "Traceback" not in proc.stderr


def _toy_layer(subparsers: argparse._SubParsersAction) -> None:
    def toy(args: argparse.Namespace) -> CommandResult:
        return CommandResult({"n": args.n}, f"n is {args.n}", args.code,
                             "it failed" if args.code else "")

    p = add_command(subparsers, "toy", "a test command", "softdubins toy --n 3", toy)
    p.add_argument("--n", type=int, default=1)
    p.add_argument("--code", type=int, default=0)


def test_the_dispatcher_prints_what_the_handler_returns(monkeypatch, capsys):
    monkeypatch.setattr(hybrid.cli, "_load_layers", lambda: [_toy_layer])
    assert run_command(["toy", "--n", "3"]) == (0, {"n": 3})
    assert capsys.readouterr() == ("n is 3\n", "")
    assert run_command(["toy", "--n", "4", "--json"]) == (0, {"n": 4})
    assert json.loads(capsys.readouterr().out) == {"n": 4}
    # a failed run keeps its result; its error is one line after it
    assert run_command(["toy", "--code", "1"]) == (1, {"n": 1})
    out = capsys.readouterr()
    assert out.out == "n is 1\n" and out.err == "softdubins toy: error: it failed\n"
    assert run_command(["toy", "--n", "x"]) == (2, None)
    assert main(["toy", "--help"]) == 0


def test_run_command_returns_what_json_prints(capsys):
    argv = ["plan", "--start", "0,0,30", "--goal", "10,0", "--deg"]
    code, result = run_command([*argv, "--json"])
    assert code == 0 and result is not None
    assert json.loads(capsys.readouterr().out) == result
    assert run_command(argv) == (0, result)
    assert capsys.readouterr().out.startswith(f"word      {result['word']}\n")


def test_twin_scenarios_come_from_the_twin_module():
    from hardware.twin_scenarios import ALL_SCENARIOS

    assert command_choices("twin", "--scenario") == tuple(ALL_SCENARIOS)
    assert command_choices("twin", "--seed") == ()
    assert command_choices("no-such-command", "--scenario") == ()


def test_runlog_reads_what_the_executor_writes(tmp_path, capsys):
    from hardware.runlog import CsvLog

    path = tmp_path / "run.csv"
    log = CsvLog(path, fsync=False)
    log.open()
    for k, mode in enumerate(("S+", "R", "DONE")):
        log.write({"frame_id": k, "t": 0.5 * k, "x_mm": float("nan") if k == 1 else 10.0 * k,
                   "goal_index": k // 2, "goal_x_mm": 100.0 * (1 + k // 2), "goal_y_mm": 5.0,
                   "mode": mode, "output_on": int(k < 2)})
    log.close()
    code, result = run_command(["runlog", str(path), "--columns", "t,x_mm,mode"])
    assert code == 0 and result is not None
    (entry,) = result["logs"]
    assert entry["frames"] == 3 and entry["duration_s"] == 1.0
    assert entry["goals_mm"] == [[100.0, 5.0], [200.0, 5.0]]
    assert entry["last_mode"] == "DONE" and entry["output_on_frames"] == 2
    assert entry["columns"] == {"t": [0.0, 0.5, 1.0], "x_mm": [0.0, None, 20.0],
                                "mode": ["S+", "R", "DONE"]}
    assert "3 frames" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    code, _, err = run_cli(["runlog", str(bad)], capsys)
    assert code == 1
    assert_one_line_error(err, "runlog")
