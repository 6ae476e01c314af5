"""Map a pure function over work items, serially or on a local process pool.

The studies of :mod:`analysis.stability` and :mod:`analysis.tuning` evaluate pure
functions of (parameters, seeds) whose arguments and results are plain picklable
data, so the same call can later be handed to a distributed engine's ``map``.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from hybrid.checks import check_int

__all__ = ["check_workers", "mapper"]

T = TypeVar("T")
R = TypeVar("R")


def check_workers(workers: Any) -> int:
    """Validate a worker count (an integer ≥ 1); returns it."""
    return check_int("workers", workers, 1)


@contextmanager
def mapper(workers: int = 1) -> Iterator[Callable[[Callable[[T], R], Iterable[T]], Sequence[R]]]:
    """Context manager yielding an order-preserving ``map(func, items) -> list``.

    Parameters
    ----------
    workers : int, optional
        1: the built-in map in this process; > 1: a ``multiprocessing`` pool of that
        many processes (``fork`` where available), closed on exit.
    """
    check_workers(workers)
    if workers == 1:
        yield lambda func, items: list(map(func, items))
        return
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else None)
    with ctx.Pool(workers) as pool:
        yield lambda func, items: pool.map(func, list(items), chunksize=1)
