"""Helpers of the command-line tests: run the dispatcher in this process, check an error."""

from __future__ import annotations

import pytest

from hybrid.cli import main

__all__ = ["assert_one_line_error", "run_cli"]


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run the dispatcher in this process; returns (exit code, stdout, stderr)."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    out = capsys.readouterr()
    return code, out.out, out.err


def assert_one_line_error(err: str, command: str) -> None:
    """``err`` is one line, ``softdubins COMMAND: error: ...``, and no traceback."""
    assert "Traceback" not in err
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith(f"softdubins {command}: error: "), err
