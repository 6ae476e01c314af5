"""SIGINT and SIGTERM during an executor run: :func:`signals_raise` makes them raise
:class:`Signalled` inside the run, until the run shields its shutdown from them."""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["Signalled", "signals_raise"]

log = logging.getLogger(__name__)


class Signalled(BaseException):
    """Raised by the signal handlers in the main thread."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.name = name


@contextmanager
def signals_raise() -> Iterator[threading.Event]:
    """In the main thread, make SIGTERM and SIGINT raise inside the run.

    Yields an event: once it is set (the run is shutting down), further signals are
    only logged, so that they cannot interrupt switching the output off.
    """
    shield = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield shield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        del frame
        name = signal.Signals(signum).name
        if shield.is_set():
            log.warning("%s during shutdown: ignored until the output is off", name)
            return
        raise Signalled(name)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield shield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)

