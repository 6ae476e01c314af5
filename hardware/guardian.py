"""A guardian process that switches the DG822 output off if the executor dies.

``kill -9`` (or a crash of the interpreter) skips every ``finally`` block and signal
handler, so the executor cannot make the output safe itself.  Before arming, the
``deploy`` command starts a small child process holding the read end of a pipe.  On a
normal end the executor writes ``b"ok"`` and closes the pipe: the guardian exits
without touching the instrument.  If the pipe closes *without* ``ok`` (the parent
died), the guardian opens the instrument (the dead parent has released the port),
sends ``:OUTP1 OFF``, reads the state back and exits.  It runs in its own session and
ignores SIGINT/SIGTERM, so a Ctrl-C or a kill of the executor does not take it along.

Run as ``python -m hardware.guardian RESOURCE BACKEND FD [RECORD_FILE]``.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Guardian", "start_guardian"]

log = logging.getLogger(__name__)

_OK = b"ok"


@dataclass
class Guardian:
    """Handle of a running guardian process."""

    process: subprocess.Popen[bytes]
    write_fd: int | None

    def release(self) -> None:
        """The run ended normally and the output is off: dismiss the guardian."""
        if self.write_fd is not None:
            try:
                os.write(self.write_fd, _OK)
            finally:
                os.close(self.write_fd)
                self.write_fd = None
        try:
            self.process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:  # pragma: no cover
            log.warning("guardian did not exit; leaving it")


def start_guardian(resource_name: str, backend: str = "",
                   record_file: str | Path | None = None) -> Guardian:
    """Start the guardian for one instrument.

    Parameters
    ----------
    resource_name : str
        VISA resource of the DG822.
    backend : str, optional
        pyvisa backend string ("" for the system VISA).
    record_file : str or Path, optional
        The guardian appends what it did to this file (for tests and post-mortems).
    """
    read_fd, write_fd = os.pipe()
    args = [sys.executable, "-m", "hardware.guardian", resource_name, backend or "-",
            str(read_fd)]
    if record_file is not None:
        args.append(str(record_file))
    try:
        proc = subprocess.Popen(args, pass_fds=(read_fd,), start_new_session=True,
                                stdin=subprocess.DEVNULL)
    finally:
        os.close(read_fd)
    return Guardian(proc, write_fd)


def _record(path: str | None, text: str) -> None:
    if path is not None:
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(text + "\n")


def _make_safe(resource_name: str, backend: str, record: str | None) -> int:
    import pyvisa

    for attempt in range(20):  # the port may take a moment to be released
        try:
            rm = pyvisa.ResourceManager(backend)
            res: Any = rm.open_resource(resource_name, read_termination="\n",
                                        write_termination="\n")
            res.timeout = 2000
            res.write(":OUTP1 OFF")
            state = res.query(":OUTP1?").strip()
            res.close()
            _record(record, f"sent :OUTP1 OFF; :OUTP1? -> {state}")
            return 0 if state.upper() in ("OFF", "0") else 1
        except Exception as exc:
            _record(record, f"attempt {attempt}: {exc}")
            time.sleep(0.25)
    return 1


def main(argv: list[str]) -> int:
    """Entry point of the guardian process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    resource_name, backend, fd = argv[0], argv[1], int(argv[2])
    record = argv[3] if len(argv) > 3 else None
    backend = "" if backend == "-" else backend
    got = b""
    while True:
        chunk = os.read(fd, 16)
        if not chunk:
            break
        got += chunk
    if got == _OK:
        _record(record, "released")
        return 0
    _record(record, "executor died: switching the output off")
    return _make_safe(resource_name, backend, record)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
