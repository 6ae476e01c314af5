"""Command-line options saying where a study runs: ``--workers``, ``--scheduler``, ``--cluster``.

:func:`add_engine_options` adds the three (mutually exclusive) to a command,
:func:`engine_from_args` turns them into an :class:`analysis.parallel.Engine`, and
:func:`open_engine` opens a dask engine once for every study of the command.  Nothing
numerical (numpy, dask) is imported before a handler runs.
"""

from __future__ import annotations

import argparse
import logging
import re
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from typing import TYPE_CHECKING

from hybrid.cli import UsageError, check_at_least

if TYPE_CHECKING:
    from analysis.parallel import Engine, Workers

__all__ = ["add_engine_options", "engine_from_args", "open_engine"]

_CLUSTER = re.compile(r"local:(\d+)")


def add_engine_options(parser: argparse.ArgumentParser, flag: str = "--workers",
                       help_text: str = "processes (default 2)") -> None:
    """Add ``flag`` (local processes, default 2), ``--scheduler`` and ``--cluster``.

    At most one of the three may be given (argparse refuses the others, exit 2).
    """
    group = parser.add_mutually_exclusive_group()
    group.add_argument(flag, type=int, help=help_text)
    group.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on the dask scheduler at ADDRESS (tcp://host:port); its "
                            "workers need softdubins installed")
    group.add_argument("--cluster", metavar="local:N",
                       help="run on a dask cluster of N worker processes started on this "
                            "machine for the command")


def engine_from_args(args: argparse.Namespace, flag: str = "--workers") -> Engine:
    """The engine of :func:`add_engine_options`' options; a usage error for a bad value."""
    from analysis.parallel import Engine

    if args.cluster is not None:
        match = _CLUSTER.fullmatch(args.cluster)
        if match is None or int(match[1]) < 1:
            raise UsageError(f"--cluster must be local:N with N >= 1 worker processes, got "
                             f"{args.cluster!r}")
        return Engine(cluster=int(match[1]))
    if args.scheduler is not None:
        try:
            return Engine(scheduler=args.scheduler)
        except ValueError as exc:
            raise UsageError(f"--scheduler: {exc}") from None
    workers = getattr(args, flag.lstrip("-").replace("-", "_"))
    check_at_least((flag, workers, 1))
    return Engine(2 if workers is None else workers)


@contextmanager
def open_engine(engine: Engine) -> Iterator[Workers]:
    """``engine`` for every study of a command, as the studies' ``workers`` argument.

    A dask engine is opened once (one client; a ``local:N`` cluster started) and closed
    at the end; an engine that cannot be opened (no dask installed, a scheduler that
    does not answer) is a usage error naming the option.  A local engine is its
    process count: each study opens a pool sized to its own work, as without a cluster.
    """
    from analysis.parallel import mapper

    if not engine.distributed:
        yield engine.workers
        return
    flag = "--cluster" if engine.cluster is not None else "--scheduler"
    _quiet_dask()
    with ExitStack() as stack:
        try:
            pmap = stack.enter_context(mapper(engine))
        except (ImportError, OSError) as exc:
            raise UsageError(f"{flag}: {exc}") from None
        yield pmap


def _quiet_dask() -> None:
    """dask's own INFO lines (cluster start, workers joining) only at ``-vv``.

    Importing distributed sets its loggers to INFO, and they reach the command line's
    handler; they are set back to the command's level, WARNING at least below ``-vv``.
    """
    try:
        import distributed  # noqa: F401  (its import configures the loggers)
    except ImportError:
        return  # mapper names the missing package
    level = logging.getLogger().getEffectiveLevel()
    logging.getLogger("distributed").setLevel(level if level <= logging.DEBUG
                                              else max(level, logging.WARNING))
