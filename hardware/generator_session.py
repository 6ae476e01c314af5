"""The VISA session under the DG822 driver, and its device clear (also the guardian's).

:class:`GeneratorSession` holds the port: it opens it with the driver's terminations
and timeout, serialises every exchange, resynchronises after a timeout or an
interrupted query, and reopens it for another OFF.  The module loads neither numpy
nor pyvisa, so :mod:`hardware.guardian`, which imports it, starts light.
"""

from __future__ import annotations

import logging
import threading
from typing import Any, Protocol

__all__ = [
    "GeneratorError",
    "GeneratorSession",
    "GeneratorTimeout",
    "Resource",
    "ResourceManagerLike",
    "device_clear",
]

#: The driver's logger: what the session logs keeps the name it always had.
log = logging.getLogger("hardware.generator")


class GeneratorError(RuntimeError):
    """The instrument refused a setting, reported an error or read back wrongly."""


class GeneratorTimeout(GeneratorError):  # noqa: N818 - reads better than TimeoutError
    """The instrument did not answer in time."""


class Resource(Protocol):
    """The part of a pyvisa message-based resource the driver uses."""

    timeout: Any
    read_termination: Any
    write_termination: Any

    def write(self, message: str) -> Any: ...

    def query(self, message: str) -> str: ...

    def read(self) -> str: ...

    def clear(self) -> None: ...

    def close(self) -> None: ...


class ResourceManagerLike(Protocol):
    """The part of ``pyvisa.ResourceManager`` the driver uses."""

    def open_resource(self, resource_name: str, **kwargs: Any) -> Any: ...


def device_clear(res: Any) -> bool:
    """Send a VISA device clear, unless ``res`` is a raw socket; return whether it was sent.

    A raw ``::SOCKET`` connection has no device clear: pyvisa-py's emulation drains the
    receive buffer until it is empty, and spins forever on a connection the instrument
    has closed (seen with pyvisa-py 0.8.1) — a hang where the output must be switched
    off.  Callers of a socket discard a stale reply by a short read, or open a fresh
    connection, instead.
    """
    if str(getattr(res, "resource_name", "")).upper().endswith("::SOCKET"):
        return False
    res.clear()
    return True


class GeneratorSession:
    """The port of one instrument: serialised SCPI writes and queries.

    Parameters
    ----------
    resource_name : str
        VISA resource name.
    timeout_s : float
        I/O timeout, s.
    """

    def __init__(self, resource_name: str, timeout_s: float) -> None:
        self.resource_name = resource_name
        self._timeout_s = timeout_s
        self._manager: Any = None
        self._res: Resource | None = None
        self._lock = threading.RLock()
        self._dirty = False

    def _configured(self, res: Any) -> Any:
        """``res`` with the driver's terminations and timeout set."""
        res.read_termination = "\n"
        res.write_termination = "\n"
        res.timeout = int(self._timeout_s * 1000)
        return res

    def _reopen(self) -> bool:
        """Close and reopen the port (for another OFF); False if it cannot be reopened."""
        self._close()
        try:
            res = self._configured(self._manager.open_resource(self.resource_name))
        except BaseException as exc:  # shutdown must never raise
            log.error("DG822: reconnect for OFF failed: %s", exc)
            return False
        self._res, self._dirty = res, False
        return True

    def _close(self) -> None:
        res, self._res = self._res, None
        if res is not None:
            try:
                res.close()
            except Exception as exc:
                log.warning("DG822: closing the port failed: %s", exc)

    def _io(self, action: str, message: str) -> Any:
        with self._lock:
            if self._res is None:
                raise GeneratorError("not connected")
            if self._dirty:
                self._resync()
            try:
                return getattr(self._res, action)(message)
            except Exception as exc:
                if _is_timeout(exc):
                    self._dirty = True  # a late reply may still arrive
                    raise GeneratorTimeout(f"timeout on {message!r}") from exc
                raise GeneratorError(f"I/O error on {message!r}: {exc}") from exc
            except BaseException:
                # Interrupted (Ctrl-C, a signal) between the write and the read of a
                # query: the reply is left in the instrument's output queue and would be
                # read as the answer to the next query.  Resynchronise before the next
                # exchange.
                self._dirty = True
                raise

    def _resync(self) -> None:
        """Discard a stale reply: device clear, or else one short read."""
        res = self._res
        self._dirty = False
        assert res is not None
        try:
            if device_clear(res):
                return
        except Exception as exc:
            log.debug("DG822: device clear unavailable (%s); reading a stale reply", exc)
        old = res.timeout
        try:
            res.timeout = 200
            stale = res.read()
            log.warning("DG822: discarded stale reply %r", stale)
        except Exception as exc:
            log.debug("DG822: no stale reply (%s)", exc)
        finally:
            res.timeout = old

    def _write(self, message: str) -> None:
        log.debug("DG822 <- %s", message)
        self._io("write", message)

    def _query(self, message: str) -> str:
        reply = str(self._io("query", message))
        log.debug("DG822 %s -> %s", message, reply)
        return reply


def _is_timeout(exc: BaseException) -> bool:
    try:
        from pyvisa import constants, errors
    except ImportError:  # pragma: no cover
        return isinstance(exc, TimeoutError)
    if isinstance(exc, errors.VisaIOError):
        return bool(exc.error_code == constants.StatusCode.error_timeout)
    return isinstance(exc, TimeoutError)
