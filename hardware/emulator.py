"""The DG822 emulator as a process: SCPI on a loopback TCP port.

Every process that connects to the port sees the same instrument (one
:class:`hardware.dg822_model.DG822Model`), so a test can switch the output ON in one
process and check from another that it reads OFF.  :class:`EmulatorServer` serves
the model to any number of TCP connections (newline-terminated messages, several
``;``-separated commands per line; the replies of the queries in one message are
joined by ``;`` on one line).

Run it as its own process with ``python -m hardware.emulator [--port 0]
[--host 127.0.0.1]``: it prints exactly one line, the VISA resource name
``TCPIP::127.0.0.1::<port>::SOCKET``, and serves until SIGTERM or SIGINT.  From
Python, :func:`running_emulator` starts that process and yields the resource name;
open it with ``pyvisa.ResourceManager("@py")`` and ``read_termination="\\n"``,
``write_termination="\\n"``.
"""

from __future__ import annotations

import argparse
import contextlib
import ipaddress
import logging
import os
import re
import selectors
import signal
import socket
import socketserver
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

from hardware.dg822_model import DG822Model
from hybrid.checks import check_int, check_number, check_text

__all__ = ["EmulatorServer", "main", "resource_name", "running_emulator"]

log = logging.getLogger(__name__)

_MAX_LINE = 65536


class _Handler(socketserver.BaseRequestHandler):
    """One client connection: each line is a program message."""

    server: EmulatorServer
    request: socket.socket

    def handle(self) -> None:
        sock = self.request
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        log.debug("emulator: client %s connected", self.client_address)
        for message in _lines(sock):
            reply = self.server.model.execute(message)
            log.debug("emulator: %r -> %r", message, reply)
            if reply is not None:
                try:
                    sock.sendall((reply + "\n").encode("ascii", errors="replace"))
                except OSError:
                    break
        log.debug("emulator: client %s left", self.client_address)


def _lines(sock: socket.socket) -> Iterator[str]:
    """The newline-terminated messages a client sends, until it closes.

    The ACK of each segment is sent at once (``TCP_QUICKACK`` where the system has
    it): a client that writes a command and then a query without ``TCP_NODELAY``
    (pyvisa-py's SOCKET sessions) would otherwise wait for the delayed ACK, ~40 ms.
    """
    quickack = getattr(socket, "TCP_QUICKACK", None)
    pending = b""
    while True:
        if quickack is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, quickack, 1)
        try:
            chunk = sock.recv(65536)
        except OSError:
            return
        if not chunk:
            return
        pending += chunk
        while b"\n" in pending:
            line, pending = pending.split(b"\n", 1)
            yield line.decode("ascii", errors="replace").rstrip("\r")
        if len(pending) > _MAX_LINE:
            log.warning("emulator: dropping a message longer than %d bytes", _MAX_LINE)
            pending = b""


class EmulatorServer(socketserver.ThreadingTCPServer):
    """Serves one :class:`DG822Model` on a loopback TCP port (a thread per client).

    Parameters
    ----------
    host : str, optional
        Loopback address to bind (``127.0.0.1`` by default; others are refused).
    port : int, optional
        TCP port; 0 picks a free one (see :attr:`port`).
    model : DG822Model, optional
        The instrument; a new one by default.
    """

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, host: str = "127.0.0.1", port: int = 0,
                 model: DG822Model | None = None) -> None:
        check_text("host", host)
        check_int("port", port, 0, 65535)
        try:
            loopback = ipaddress.ip_address(host).is_loopback
        except ValueError:
            loopback = False
        if not loopback or ipaddress.ip_address(host).version != 4:
            raise ValueError(f"host must be an IPv4 loopback address, got {host!r}")
        self.model = model if model is not None else DG822Model()
        super().__init__((host, port), _Handler)

    @property
    def port(self) -> int:
        """The bound TCP port."""
        return int(self.server_address[1])

    @property
    def resource_name(self) -> str:
        """The VISA resource name of the emulator (pyvisa-py ``@py`` backend)."""
        return resource_name(str(self.server_address[0]), self.port)


def resource_name(host: str, port: int) -> str:
    """``TCPIP::<host>::<port>::SOCKET``."""
    return f"TCPIP::{host}::{port}::SOCKET"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hardware.emulator``: serve until SIGTERM/SIGINT (or stdin EOF).

    Prints exactly one line on stdout, the resource name, once the port is bound.
    """
    parser = argparse.ArgumentParser(prog="python -m hardware.emulator",
                                     description="RIGOL DG822 SCPI emulator on a loopback port")
    parser.add_argument("--host", default="127.0.0.1", help="loopback address (127.0.0.1)")
    parser.add_argument("--port", type=int, default=0, help="TCP port (0: a free one)")
    parser.add_argument("--exit-on-stdin-eof", action="store_true",
                        help="also stop when standard input closes (the parent died)")
    parser.add_argument("--log-level", default="WARNING", help="logging level on stderr")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s emulator %(levelname)s %(message)s")
    try:
        server = EmulatorServer(args.host, args.port)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    if args.exit_on_stdin_eof:
        threading.Thread(target=_wait_for_eof, args=(stop,), daemon=True).start()
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                              daemon=True)
    thread.start()
    print(server.resource_name, flush=True)
    try:
        while not stop.wait(0.2):
            pass
    finally:
        server.shutdown()
        server.server_close()
    return 0


def _wait_for_eof(stop: threading.Event) -> None:
    with contextlib.suppress(OSError):
        while os.read(sys.stdin.fileno(), 1024):
            pass
    stop.set()


_RESOURCE_LINE = re.compile(r"TCPIP::127\.0\.0\.1::\d+::SOCKET")


@contextlib.contextmanager
def running_emulator(*, port: int = 0, start_timeout_s: float = 10.0,
                     stop_timeout_s: float = 5.0) -> Iterator[str]:
    """Run the emulator as a separate process for the duration of a ``with`` block.

    Parameters
    ----------
    port : int, optional
        TCP port on 127.0.0.1; 0 (the default) lets the system pick a free one.
    start_timeout_s : float, optional
        How long to wait for the process to print its resource name, s.
    stop_timeout_s : float, optional
        How long to wait after SIGTERM before SIGKILL, s.

    Yields
    ------
    str
        The resource name ``TCPIP::127.0.0.1::<port>::SOCKET`` (open it with the
        ``"@py"`` pyvisa backend and ``"\\n"`` terminations).

    Raises
    ------
    RuntimeError
        If the process exits or prints no resource name within ``start_timeout_s``
        (its standard error is quoted).

    Notes
    -----
    The process runs in its own session (a Ctrl-C at the terminal does not reach
    it), installs its own SIGTERM/SIGINT handlers (so it works when the caller
    ignores SIGINT), and exits when its standard input closes, so it does not
    outlive a caller killed with SIGKILL.  On leaving the block, whatever ended it,
    the process is sent SIGTERM and, if still alive after ``stop_timeout_s``,
    SIGKILL, and is reaped.
    """
    check_int("port", port, 0, 65535)
    start_timeout_s = check_number("start_timeout_s", start_timeout_s, (0.0, 600.0),
                                   low_open=True)
    stop_timeout_s = check_number("stop_timeout_s", stop_timeout_s, (0.0, 600.0),
                                  low_open=True)
    args = _emulator_command(port)
    with tempfile.TemporaryFile() as stderr:
        proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=stderr, start_new_session=True)
        try:
            line = _read_resource_line(proc, start_timeout_s, stderr)
            log.info("emulator process %d serves %s", proc.pid, line)
            yield line
        finally:
            _stop_process(proc, stop_timeout_s)


def _emulator_command(port: int) -> list[str]:
    """The command line of the emulator process."""
    return [sys.executable, "-m", "hardware.emulator", "--port", str(port),
            "--exit-on-stdin-eof"]


def _read_resource_line(proc: subprocess.Popen[bytes], timeout_s: float, stderr: Any) -> str:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    data = b""
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        while b"\n" not in data:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not sel.select(remaining):
                raise RuntimeError(f"the emulator printed no resource name within {timeout_s:g} s"
                                   f"{_stderr_text(stderr)}")
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                proc.wait(timeout=1.0)
                raise RuntimeError(f"the emulator exited with code {proc.returncode} before "
                                   f"printing its resource name{_stderr_text(stderr)}")
            data += chunk
    line = data.split(b"\n", 1)[0].decode("ascii", errors="replace").strip()
    if not _RESOURCE_LINE.fullmatch(line):
        raise RuntimeError(f"the emulator printed {line!r}, not a resource name")
    return line


def _stderr_text(stderr: Any) -> str:
    try:
        stderr.seek(0)
        text = stderr.read().decode(errors="replace").strip()
    except (OSError, ValueError):
        return ""
    return f"; its stderr: {text[-2000:]}" if text else ""


def _stop_process(proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    """SIGTERM, wait, then SIGKILL; reaps the process whatever interrupts this."""
    try:
        for pipe in (proc.stdin, proc.stdout):
            if pipe is not None:
                with contextlib.suppress(OSError):
                    pipe.close()
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        log.warning("emulator process %d ignored SIGTERM; killing it", proc.pid)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


if __name__ == "__main__":
    sys.exit(main())
