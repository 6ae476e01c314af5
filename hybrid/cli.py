"""The ``softdubins`` command line: a dispatcher that gathers every layer's commands.

Each layer (``hybrid``, ``analysis``, ``hardware``) has a ``cli.py`` with a
``register(subparsers)`` function, announced in the entry-point group
``softdubins.commands``.  This module only parses and dispatches, so that no layer
imports a layer above it, and it imports nothing heavy: each command imports its
numerical modules when it runs, which keeps start-up fast.

Exit codes: 0 success, 1 failure (bad values, failed runs), 2 usage errors.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import textwrap
from collections.abc import Callable, Sequence
from importlib import import_module
from importlib.metadata import entry_points
from typing import Any, NoReturn

__all__ = [
    "UsageError",
    "add_command",
    "add_json_flag",
    "build_parser",
    "emit",
    "main",
    "parse_floats",
    "register",
]

#: Layers whose commands are loaded when the package metadata is not installed
#: (e.g. ``python -m hybrid`` from a source tree).
_FALLBACK_LAYERS = ("hybrid.cli", "analysis.cli", "hardware.cli")

Handler = Callable[[argparse.Namespace], int]


class UsageError(Exception):
    """A command-line argument that cannot be parsed; exits with code 2."""


def parse_floats(text: str, *, name: str, counts: Sequence[int], degrees: bool = False,
                 angle_index: int | None = 2) -> list[float]:
    """Parse ``"X,Y[,THETA]"``-style text into floats.

    Parameters
    ----------
    text : str
        Comma-separated numbers.
    name : str
        The option name, for the error message (e.g. ``"--start"``).
    counts : sequence of int
        Allowed numbers of values.
    degrees : bool, optional
        Convert the value at ``angle_index`` from degrees to radians.
    angle_index : int or None, optional
        Position of the angle among the values.

    Raises
    ------
    UsageError
        If the text has the wrong number of values, or a value is not a finite number.
    """
    parts = [p.strip() for p in text.split(",")]
    if len(parts) not in counts:
        shapes = " or ".join(str(c) for c in counts)
        raise UsageError(f"{name} needs {shapes} comma-separated numbers, got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise UsageError(f"{name} must hold numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise UsageError(f"{name} must hold finite numbers, got {text!r}")
    if degrees and angle_index is not None and angle_index < len(values):
        values[angle_index] = math.radians(values[angle_index])
    return values


def add_command(subparsers: argparse._SubParsersAction, name: str, help_text: str,
                examples: str) -> argparse.ArgumentParser:
    """Add a sub-command whose ``--help`` ends with an ``examples:`` section.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``register(subparsers)`` received.
    name, help_text : str
        Command name and its one-line description.
    examples : str
        Example command lines, one per line (dedented and indented here).
    """
    return subparsers.add_parser(
        name,
        help=help_text,
        description=help_text,
        epilog="examples:\n" + textwrap.indent(textwrap.dedent(examples).strip(), "  "),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def add_json_flag(parser: argparse.ArgumentParser) -> None:
    """Add the common ``--json`` flag."""
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def emit(result: dict[str, Any], as_json: bool, text: str) -> None:
    """Print a command's result: JSON when asked, else the human-readable text."""
    print(json.dumps(result, indent=2) if as_json else text)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Register the hybrid layer's commands (it has none of its own yet)."""
    del subparsers


def _load_layers() -> list[Callable[[Any], None]]:
    found = entry_points(group="softdubins.commands")
    if found:
        return [ep.load() for ep in sorted(found, key=lambda ep: ep.name)]
    registrars = []
    for module in _FALLBACK_LAYERS:
        try:
            registrars.append(import_module(module).register)
        except ImportError:  # pragma: no cover - a partial source tree
            continue
    return registrars


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr (exit code 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    """The full ``softdubins`` parser with every layer's sub-commands."""
    parser = _Parser(
        prog="softdubins",
        description="Design, verify and deploy the controller of a three-mode soft robot.",
        epilog="examples:\n  softdubins demo --out out/demo\n"
               "  softdubins plan --start 0,0,30 --goal 10,0 --deg --plot path.png\n"
               "  softdubins COMMAND --help",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for registrar in _load_layers():
        registrar(subparsers)
    return parser


def _command_parser(parser: argparse.ArgumentParser,
                    command: str | None) -> argparse.ArgumentParser:
    """The sub-command's parser (the top-level one when there is none)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and command in action.choices:
            return action.choices[command]
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # name the sub-command in the message, as its own errors do
        _command_parser(parser, getattr(args, "command", None)).error(
            f"unrecognized arguments: {' '.join(extra)}")
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    handler: Handler | None = getattr(args, "func", None)
    if handler is None:
        parser.print_help()
        return 2
    try:
        return handler(args)
    except UsageError as exc:
        print(f"softdubins {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, TypeError, OSError, RuntimeError) as exc:
        print(f"softdubins {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"softdubins {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
