"""The ``softdubins`` command line: a dispatcher that gathers every layer's commands.

Each layer (``hybrid``, ``analysis``, ``hardware``) has a ``cli.py`` with a
``register(subparsers)`` function, announced in the entry-point group
``softdubins.commands``; it adds its commands with :func:`add_command`.  This
module only parses, dispatches and prints, so that no layer imports a layer above
it, and it imports nothing heavy: each command imports its numerical modules when
it runs, which keeps start-up fast.

A command's handler returns a :class:`CommandResult`: the JSON-able result and its
human rendering.  The dispatcher prints one or the other (``--json``, added to every
command here) and turns errors into one line on stderr; :func:`run_command` does the
same and also hands the result to the caller, so that in-process callers (the demo,
the figures) never parse printed text.  Handlers write nothing themselves but
progress lines, through :func:`status`.

Exit codes: 0 success, 1 failure (bad values, failed runs), 2 usage errors,
130 / 143 interrupted (SIGINT / SIGTERM).

Commands that drive hardware (``add_command(..., runs_hardware=True)``) get one more
guarantee: a signal interrupts them as usual (SIGTERM too, exit 143) until they call
:func:`finishing` — once their run has ended, a further SIGINT or SIGTERM is logged
and ignored until the result is printed, so that a second Ctrl-C or ``kill`` cannot
lose what the run did.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import signal
import sys
import textwrap
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from importlib import import_module
from importlib.metadata import entry_points
from typing import Any, NoReturn

__all__ = [
    "LAYOUT_CHOICES",
    "CommandResult",
    "Interrupted",
    "LazyChoices",
    "UsageError",
    "add_command",
    "build_parser",
    "check_at_least",
    "command_choices",
    "finishing",
    "main",
    "parse_floats",
    "register",
    "run_command",
    "signal_received",
    "status",
]

#: The layouts a command's ``--layout`` takes (:data:`hybrid.controller.LAYOUT_NAMES`,
#: listed here to keep start-up light; a test keeps them equal).
LAYOUT_CHOICES = ("paper", "rsminus", "forward", "synthesis")

#: Layers whose commands are loaded when the package metadata is not installed
#: (e.g. ``python -m hybrid`` from a source tree).
_FALLBACK_LAYERS = ("hybrid.cli", "analysis.cli", "hardware.cli")


class UsageError(Exception):
    """A command-line argument that cannot be parsed; exits with code 2."""


@dataclass(frozen=True)
class CommandResult:
    """What a command's handler returns; the dispatcher prints it.

    Attributes
    ----------
    data : dict
        The result, JSON-able: printed by ``--json``, returned by :func:`run_command`.
    text : str
        The same result for a human (printed without ``--json``).
    exit_code : int, optional
        0 success; 1 a failed run (e.g. goal not reached); 130 / 143 interrupted.
    error : str, optional
        A one-line error printed to stderr after the result, as
        ``softdubins COMMAND: error: ERROR``.
    """

    data: dict[str, Any]
    text: str
    exit_code: int = 0
    error: str = ""


Handler = Callable[[argparse.Namespace], CommandResult]


class LazyChoices:
    """The allowed values of an option, loaded when first needed.

    For names defined in a heavy module (e.g. the twin's scenarios): the module is
    imported when the option is parsed, its help shown or its error written, not
    when the parser is built.  Give the option a ``metavar`` so that building the
    parser does not list the values.

    Parameters
    ----------
    load : callable
        Returns the names (e.g. ``lambda: SCENARIOS`` after a local import).
    """

    def __init__(self, load: Callable[[], Iterable[str]]) -> None:
        self._load = load
        self._names: tuple[str, ...] | None = None

    def _get(self) -> tuple[str, ...]:
        if self._names is None:
            self._names = tuple(self._load())
        return self._names

    def __iter__(self) -> Iterator[str]:
        return iter(self._get())

    def __contains__(self, value: object) -> bool:
        return value in self._get()

    def __len__(self) -> int:
        return len(self._get())


def check_at_least(*options: tuple[str, int | None, int]) -> None:
    """Refuse an integer option below its least value: ``(name, value, low)`` each;
    a value of None (an option not given) passes."""
    for name, value, low in options:
        if value is not None and value < low:
            raise UsageError(f"{name} must be an integer >= {low}, got {value!r}")


def check_at_most(*options: tuple[str, int | None, int]) -> None:
    """Refuse an integer option above its largest value: ``(name, value, high)`` each
    (a run count that would not fit in memory or in a day); None passes."""
    for name, value, high in options:
        if value is not None and value > high:
            raise UsageError(f"{name} must be at most {high}, got {value!r}")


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
                examples: str, handler: Handler, *,
                runs_hardware: bool = False) -> argparse.ArgumentParser:
    """Add a sub-command whose ``--help`` ends with an ``examples:`` section.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``register(subparsers)`` received.
    name, help_text : str
        Command name and its one-line description.
    examples : str
        Example command lines, one per line (dedented and indented here).
    handler : callable
        ``handler(args) -> CommandResult``; raises :class:`UsageError` for bad values.
    runs_hardware : bool, optional
        The command drives an instrument: SIGTERM interrupts it like SIGINT, and after
        it calls :func:`finishing` signals wait until its result is printed.

    Returns
    -------
    argparse.ArgumentParser
        The command's parser, for its options (``--json`` is added by the dispatcher).
    """
    parser = subparsers.add_parser(
        name,
        help=help_text,
        description=help_text,
        epilog="examples:\n" + textwrap.indent(textwrap.dedent(examples).strip(), "  "),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.set_defaults(func=handler, runs_hardware=runs_hardware)
    return parser


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM during a command that runs hardware, before it finished."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_finishing = threading.Event()
_received: list[str] = []


def finishing() -> None:
    """Say that the command's run has ended: until its result is printed, SIGINT and
    SIGTERM are logged and recorded, not acted on (only for commands with
    ``runs_hardware``; see :func:`signal_received`)."""
    _finishing.set()


def signal_received() -> str | None:
    """The first SIGINT or SIGTERM recorded since :func:`finishing` (None: none), so that
    a command running several runs starts no other after it."""
    return _received[0] if _received else None


@contextlib.contextmanager
def _signal_policy(enabled: bool) -> Iterator[None]:
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        del frame
        if _finishing.is_set():
            _received.append(signal.Signals(signum).name)
            logging.getLogger(__name__).warning(
                "%s after the run ended: ignored until the result is printed",
                signal.Signals(signum).name)
            return
        raise Interrupted(signum)

    _finishing.clear()
    _received.clear()
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        _finishing.clear()
        _received.clear()


def status(message: str, *, end: str = "\n") -> None:
    """Show a progress line on stderr (``end=""`` with a leading ``"\\r"`` redraws it)."""
    print(message, end=end, file=sys.stderr, flush=True)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Register the hybrid layer's commands: ``robot``."""
    from hybrid import robot_cli

    robot_cli.register(subparsers)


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
    for command in subparsers.choices.values():  # the dispatcher prints: its flag
        command.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser


def _commands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def command_choices(command: str, option: str) -> tuple[str, ...]:
    """The values a command's option accepts, e.g. ``command_choices("twin", "--scenario")``.

    Returns
    -------
    tuple of str
        Empty when the command is not installed or the option takes any value.
    """
    sub = _commands(build_parser()).get(command)
    for action in [] if sub is None else sub._actions:
        if option in action.option_strings and action.choices is not None:
            return tuple(str(c) for c in action.choices)
    return ()


def run_command(argv: Sequence[str] | None = None) -> tuple[int, dict[str, Any] | None]:
    """Run one command in this process, exactly as on the command line, and return its result.

    The result (or, with ``--json``, its JSON) is printed to stdout and errors are one
    line on stderr, as for a user; the caller also gets the result itself.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after ``softdubins`` (default ``sys.argv[1:]``).

    Returns
    -------
    exit_code : int
        0 success, 1 failure, 2 usage error (also ``--help``: 0), 130 interrupted.
    result : dict or None
        The command's result (:attr:`CommandResult.data`), also of a failed run; None
        when there is none (``--help``, usage errors, errors raised by the command).
    """
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # name the sub-command in the message, as its own errors do
            _commands(parser).get(getattr(args, "command", None) or "", parser).error(
                f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # --help, or a usage error already written by argparse
        return (exc.code if isinstance(exc.code, int) else 2), None
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    handler: Handler | None = getattr(args, "func", None)
    if handler is None:
        parser.print_help()
        return 2, None
    with _signal_policy(getattr(args, "runs_hardware", False)):
        try:
            outcome = handler(args)
        except UsageError as exc:
            return _error(args.command, exc, 2), None
        except (ValueError, TypeError, OSError, RuntimeError) as exc:
            return _error(args.command, exc, 1), None
        except KeyboardInterrupt as exc:
            print(f"softdubins {args.command}: interrupted", file=sys.stderr)
            return 128 + getattr(exc, "signum", signal.SIGINT), None
        try:
            print(json.dumps(outcome.data, indent=2) if args.json else outcome.text,
                  flush=True)
        except BrokenPipeError:  # piped into `head`: the reader left; no traceback
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 128 + signal.SIGPIPE, outcome.data
        if outcome.error:
            _error(args.command, outcome.error, outcome.exit_code)
        return outcome.exit_code, outcome.data


def _error(command: str, error: object, code: int) -> int:
    print(f"softdubins {command}: error: {error}", file=sys.stderr)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    return run_command(argv)[0]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
