"""Map a pure function over work items: serially, on a local process pool, or on dask.

The studies (:mod:`analysis.stability`, :mod:`analysis.robustness`,
:mod:`analysis.tuning`, :mod:`analysis.verify`) evaluate pure functions of
(parameters, seeds) whose arguments and results are plain picklable data, so where an
item runs does not change its result, and :func:`mapper` returns the results in item
order.  An :class:`Engine` says where the items run: local processes, a running dask
scheduler, or a dask ``LocalCluster`` started for the run; dask is imported only when
such an engine is opened.  On dask, a task whose worker dies is rescheduled on another
worker, and a task that raises is retried :data:`RETRIES` times.
"""

from __future__ import annotations

import logging
import multiprocessing
import re
from collections.abc import Callable, Iterable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any, Final, TypeAlias, TypeVar

from hybrid.checks import check_int

__all__ = ["CONNECT_TIMEOUT", "RETRIES", "Engine", "Map", "Workers", "check_workers", "mapper"]

_LOG = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

#: Seconds to wait for a dask scheduler to answer, and for it to have a worker.
CONNECT_TIMEOUT: Final = 5.0
#: Retries of a dask task that raised.  A task whose worker died is rescheduled by the
#: scheduler instead (up to ``distributed.scheduler.allowed-failures`` times, default 3).
RETRIES: Final = 2
_ADDRESS: Final = re.compile(r"([a-z]+://)?([\w.-]+|\[[0-9a-fA-F:]+\]):\d{1,5}")

#: ``progress(done, total)``, called as each result arrives.
Progress: TypeAlias = Callable[[int, int], None]
_Arrivals: TypeAlias = Callable[[Callable[[Any], Any], list[Any]], Iterable[tuple[int, Any]]]


@dataclass(frozen=True)
class Engine:
    """Where the work items of a study run (at most one of the three is set).

    Attributes
    ----------
    workers : int
        Local processes (1: in this process); the only field of a local engine.
    scheduler : str or None
        Address of a running dask scheduler, ``[protocol://]host:port``.
    cluster : int or None
        Workers (processes of one thread) of a dask ``LocalCluster`` started for the
        run and closed after it.
    """

    workers: int = 1
    scheduler: str | None = None
    cluster: int | None = None

    def __post_init__(self) -> None:
        check_int("workers", self.workers, 1)
        if self.cluster is not None:
            check_int("cluster workers", self.cluster, 1)
        if self.scheduler is not None and not _ADDRESS.fullmatch(self.scheduler):
            raise ValueError(f"a dask scheduler address is [protocol://]host:port, e.g. "
                             f"tcp://10.0.0.5:8786, got {self.scheduler!r}")
        if (self.workers > 1) + (self.scheduler is not None) + (self.cluster is not None) > 1:
            raise ValueError(f"an engine has local workers, a scheduler or a cluster, not "
                             f"several: {self}")

    @property
    def distributed(self) -> bool:
        """True for a dask engine (a scheduler or a local cluster)."""
        return self.scheduler is not None or self.cluster is not None


@dataclass(frozen=True)
class _Job:
    """Item ``index`` of a map; opaque to dask, which looks inside tuples and lists."""

    index: int
    item: Any


@dataclass(frozen=True)
class _Apply:
    """Picklable ``job -> (job.index, func(job.item))``."""

    func: Callable[[Any], Any]

    def __call__(self, job: _Job) -> tuple[int, Any]:
        return job.index, self.func(job.item)


class Map:
    """An open engine: ``map(func, items, progress=None) -> list``, in item order.

    Parameters
    ----------
    workers : int
        Items it runs at once: 1 in this process, the processes of a local pool, the
        worker threads of a dask cluster.
    arrivals : callable
        ``arrivals(func, items)`` yields ``(index, func(items[index]))`` as results arrive.
    level : int, optional
        Log level of the message logged as each result arrives.

    A call raises what ``func`` raised (on dask, after :data:`RETRIES` retries), and
    RuntimeError when dask lost the worker of a task too often (``allowed-failures``).
    """

    def __init__(self, workers: int, arrivals: _Arrivals, level: int = logging.DEBUG) -> None:
        self.workers = workers
        self._arrivals = arrivals
        self._level = level

    def __call__(self, func: Callable[[T], R], items: Iterable[T],
                 progress: Progress | None = None) -> list[R]:
        jobs = list(items)
        out: list[Any] = [None] * len(jobs)
        name = getattr(func, "__name__", type(func).__name__)
        for done, (k, result) in enumerate(self._arrivals(func, jobs), 1):
            out[k] = result
            _LOG.log(self._level, "%s: %d/%d results", name, done, len(jobs))
            if progress is not None:
                progress(done, len(jobs))
        return out


#: What the studies accept as ``workers``: a count of local processes, an
#: :class:`Engine`, or an open :class:`Map` shared by several studies.
Workers: TypeAlias = int | Engine | Map


def check_workers(workers: Any, name: str = "workers") -> Workers:
    """Validate a study's ``workers`` (an integer ≥ 1, an Engine or a Map); returns it."""
    return workers if isinstance(workers, Engine | Map) else check_int(name, workers, 1)


def _serial(func: Callable[[Any], Any], jobs: list[Any]) -> Iterable[tuple[int, Any]]:
    return enumerate(map(func, jobs))


@contextmanager
def mapper(workers: Workers = 1, *, size: int | None = None,
           start_method: str = "fork") -> Iterator[Map]:
    """Context manager yielding an order-preserving :class:`Map` on an engine.

    Parameters
    ----------
    workers : int, Engine or Map, optional
        1: this process; n > 1: a ``multiprocessing`` pool of n processes, closed on
        exit; an :class:`Engine`; an open :class:`Map`, yielded as it is (its owner
        closes it).
    size : int, optional
        Items to be mapped: a local pool gets no more processes than that.
    start_method : str, optional
        Start method of a local pool (where available; default ``"fork"``).

    Raises
    ------
    ImportError
        For a dask engine without dask.distributed installed.
    ConnectionError
        When the scheduler does not answer, or has no worker, within
        :data:`CONNECT_TIMEOUT` seconds.
    """
    if isinstance(workers, Map):
        yield workers
        return
    engine = workers if isinstance(workers, Engine) else Engine(check_int("workers", workers, 1))
    if engine.distributed:
        with _dask(engine) as pmap:
            yield pmap
        return
    n = engine.workers if size is None else min(engine.workers, max(size, 1))
    if n == 1:
        yield Map(1, _serial)
        return
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context(start_method if start_method in methods else None)
    with ctx.Pool(n) as pool:
        yield Map(n, lambda func, jobs: pool.imap_unordered(
            _Apply(func), [_Job(k, item) for k, item in enumerate(jobs)]))


@contextmanager
def _dask(engine: Engine) -> Iterator[Map]:
    """A dask client on ``engine``'s scheduler, or on a LocalCluster it starts; closed after."""
    try:
        from distributed import Client, KilledWorker, LocalCluster, as_completed
    except ImportError:
        raise ImportError("a dask engine needs dask.distributed: pip install "
                          "'softdubins[cluster]'") from None
    with ExitStack() as stack:
        if engine.cluster is not None:
            cluster = stack.enter_context(LocalCluster(
                n_workers=engine.cluster, threads_per_worker=1, processes=True,
                host="127.0.0.1", dashboard_address=None,  # no dashboard; its HTTP routes
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}))  # on a free port
            client = stack.enter_context(Client(cluster))
        else:
            address = engine.scheduler
            try:
                client = stack.enter_context(Client(address, timeout=CONNECT_TIMEOUT))
            except OSError as exc:  # a timeout, or a refused connection retried until one
                raise ConnectionError(f"the dask scheduler at {address} does not answer "
                                      f"within {CONNECT_TIMEOUT:g} s") from exc
            try:
                client.wait_for_workers(1, timeout=CONNECT_TIMEOUT)
            except TimeoutError as exc:
                raise ConnectionError(f"the dask scheduler at {address} has no worker "
                                      f"(waited {CONNECT_TIMEOUT:g} s)") from exc
        threads = sum(client.nthreads().values())
        _LOG.info("dask engine %s: %d worker thread(s)", client.scheduler.address, threads)

        def arrivals(func: Callable[[Any], Any], jobs: list[Any]) -> Iterator[tuple[int, Any]]:
            futures = client.map(_Apply(func), [_Job(k, item) for k, item in enumerate(jobs)],
                                 retries=RETRIES, pure=False)
            try:
                for _, result in as_completed(futures, with_results=True):
                    yield result
            except KilledWorker as exc:
                client.cancel(futures)
                raise RuntimeError(f"dask lost every worker that ran task {exc.task} "
                                   f"({exc.allowed_failures} allowed)") from exc
            except BaseException:
                client.cancel(futures)
                raise

        yield Map(threads, arrivals, logging.INFO)
