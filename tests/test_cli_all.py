"""Every registered command: help with examples, --json, one-line errors with the right code."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from hybrid.cli import build_parser, main


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


COMMANDS = sorted(_subcommands())


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run the dispatcher in this process; returns (exit code, stdout, stderr)."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    out = capsys.readouterr()
    return code, out.out, out.err


def _assert_one_line_error(err: str, command: str) -> None:
    assert "Traceback" not in err
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith(f"softdubins {command}: error: "), err


def test_every_layer_registers_its_commands():
    expected = {"plan", "critical", "increase", "verify", "simulate", "stability", "tune",
                "figures", "calibrate", "twin", "deploy", "demo"}
    assert expected <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_exits_0_with_examples_of_that_command(command, capsys):
    code, out, _ = _run([command, "--help"], capsys)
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
    code, out, err = _run([command, "--no-such-option"], capsys)
    assert code == 2
    assert out == ""
    _assert_one_line_error(err, command)


#: Bad values each command must refuse as usage errors (exit 2), before any work.
BAD_VALUES = [
    ["plan", "--start", "1,2", "--goal", "3,4"],
    ["plan", "--start", "0,0,nan", "--goal", "3,4"],
    ["plan", "--start", "0,0,0", "--goal", "3,4", "--rmin", "-1"],
    ["critical", "--alpha", "nan", "--d", "1"],
    ["increase", "--d", "-1"],
    ["verify", "--grid", "small", "--processes", "0"],
    ["simulate", "--start", "0,0,0", "--goal", "5,0", "--runs", "0"],
    ["simulate", "--start", "0,0,0", "--goal", "5,0", "--amplitude", "inf"],
    ["stability", "--runs", "0"],
    ["stability", "--layout", "nonsense"],
    ["tune", "--budget", "1"],
    ["figures", "--runs", "0"],
    ["twin", "--scenario", "nowhere"],
    ["calibrate", "--image", "floor.png", "--points", "1,2,3,4", "--out", "cal.toml"],
]


@pytest.mark.parametrize("argv", BAD_VALUES, ids=[" ".join(a) for a in BAD_VALUES])
def test_bad_values_are_one_line_usage_errors(argv, capsys):
    code, _, err = _run(argv, capsys)
    assert code == 2
    _assert_one_line_error(err, argv[0])


def test_demo_refuses_a_folder_it_did_not_write(tmp_path, capsys):
    (tmp_path / "precious.txt").write_text("keep me")
    code, _, err = _run(["demo", "--quick", "--out", str(tmp_path)], capsys)
    assert code == 2
    _assert_one_line_error(err, "demo")
    assert (tmp_path / "precious.txt").read_text() == "keep me"


def test_failure_is_one_line_with_exit_1(tmp_path, capsys):
    missing = tmp_path / "missing.toml"
    code, _, err = _run(["simulate", "--start", "0,0,0", "--goal", "5,0", "--controller",
                         str(missing)], capsys)
    assert code == 1
    _assert_one_line_error(err, "simulate")


def test_console_entry_point_gives_the_same_one_line_error():
    proc = subprocess.run([sys.executable, "-m", "hybrid", "plan", "--start", "0,0"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    _assert_one_line_error(proc.stderr, "plan")
    top = subprocess.run([sys.executable, "-m", "hybrid", "no-such-command"],
                         capture_output=True, text=True, timeout=60)
    assert top.returncode == 2
    assert top.stderr.count("\n") == 1 and "Traceback" not in top.stderr
