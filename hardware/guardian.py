"""A guardian process that switches the DG822 output off if the executor dies.

``kill -9`` (or a crash of the interpreter) skips every ``finally`` block and signal
handler, so the executor cannot make the output safe itself.  Before arming, the
``deploy`` command starts a small child process that

1. **proves it can act**: it opens the instrument, asks ``*IDN?`` and closes it again,
   then answers ``ready`` — :func:`start_guardian` refuses to return a guardian that
   cannot reach the instrument (an unusable VISA backend, a wrong resource);
2. **keeps a heartbeat both ways**: the executor sends one byte per frame
   (:meth:`Guardian.heartbeat`) and the guardian echoes it, so the executor sees a
   guardian that died or hangs (:class:`GuardianLost`) and stops with the output OFF;
3. **acts when the executor is gone**: if its pipe closes without the release word
   (the parent died), it opens the instrument (the dead parent has released the
   port), clears the device (not a raw socket: see
   :func:`hardware.generator_session.device_clear`), sends ``:OUTP1 OFF`` and reads the state
   back, retrying on a fresh connection until OFF is read or its attempts are spent;
   no attempt may take longer than :data:`_ATTEMPT_LIMIT_S`.

It runs in its own session and ignores SIGINT/SIGTERM, so a Ctrl-C or a kill of the
executor does not take it along, and it appends what it did, with times, to a record
file.

Run as ``python -m hardware.guardian RESOURCE BACKEND CMD_FD REPLY_FD [RECORD_FILE]``.
It exits 0 when released or when it confirmed the output OFF, and 1 when it could not
reach the instrument at start or could not confirm the output OFF.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Guardian", "GuardianError", "GuardianLost", "start_guardian"]

log = logging.getLogger(__name__)

#: Sent by the executor when the run ended with the output confirmed OFF.
_RELEASE = b"ok"
#: One heartbeat, each way.
_BEAT = b"h"
#: Attempts of the guardian to confirm OFF, and the pause between them, s.
_OFF_ATTEMPTS, _OFF_PAUSE_S = 20, 0.25
#: Longest one attempt may take, s (two VISA timeouts and a connection).
_ATTEMPT_LIMIT_S = 6.0


class GuardianError(RuntimeError):
    """The guardian could not be started or cannot reach the instrument."""


class GuardianLost(RuntimeError):  # noqa: N818 - names the event, like TimeoutError
    """The guardian died or stopped answering heartbeats."""


@dataclass
class Guardian:
    """Handle of a running guardian process.

    Attributes
    ----------
    process : subprocess.Popen
    write_fd, read_fd : int or None
        The executor's ends of the heartbeat pipes (None once released).
    timeout_s : float
        Longest time without an echoed heartbeat before the guardian counts as lost, s.
    record_file : Path or None
        Where the guardian records what it did.
    """

    process: subprocess.Popen[bytes]
    write_fd: int | None
    read_fd: int | None
    timeout_s: float = 2.0
    record_file: Path | None = None
    _unanswered_since: float | None = field(default=None, init=False, repr=False)

    def heartbeat(self) -> None:
        """Send one heartbeat and collect the echoes that arrived.

        Raises
        ------
        GuardianLost
            The guardian exited, closed its pipe, or has not echoed for ``timeout_s``.
        """
        if self.write_fd is None or self.read_fd is None:
            raise GuardianLost("the guardian was already released")
        if self.process.poll() is not None:
            raise GuardianLost(f"the guardian exited with code {self.process.returncode}")
        try:
            os.write(self.write_fd, _BEAT)
        except OSError as exc:  # a broken pipe: the guardian is gone
            raise GuardianLost(f"the guardian's pipe is closed ({exc})") from None
        now = time.monotonic()
        if self._unanswered_since is None:
            self._unanswered_since = now
        while select.select([self.read_fd], [], [], 0.0)[0]:
            echo = os.read(self.read_fd, 4096)
            if not echo:
                raise GuardianLost("the guardian closed its pipe")
            self._unanswered_since = None if echo.endswith(_BEAT) else now
        if self._unanswered_since is not None and now - self._unanswered_since > self.timeout_s:
            raise GuardianLost(f"no heartbeat from the guardian for {self.timeout_s} s")

    def release(self) -> None:
        """The run ended normally and the output is off: dismiss the guardian."""
        self._close(_RELEASE)
        try:
            self.process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:  # pragma: no cover
            log.warning("guardian did not exit; leaving it")

    def hand_over(self, timeout_s: float = 15.0) -> bool:
        """The output could not be confirmed OFF: let the guardian take over now.

        Returns whether the guardian confirmed the output OFF within ``timeout_s``.
        """
        self._close(b"")
        try:
            code = self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            log.critical("guardian still trying to switch the output OFF after %.0f s",
                         timeout_s)
            return False
        if code != 0:
            log.critical("the guardian could not confirm the output OFF either (exit %d)",
                         code)
        return code == 0

    def finish(self, output_off: bool) -> bool:
        """End the watch after a run: :meth:`release` if the run confirmed the output
        OFF, else :meth:`hand_over`.  Returns whether the output is known to be OFF."""
        if output_off:
            self.release()
            return True
        return self.hand_over()

    def _close(self, last_word: bytes) -> None:
        if self.write_fd is not None:
            try:
                if last_word:
                    os.write(self.write_fd, last_word)
            except OSError as exc:
                log.warning("guardian: could not release it (%s); it will act", exc)
            finally:
                os.close(self.write_fd)
                self.write_fd = None
        if self.read_fd is not None:
            os.close(self.read_fd)
            self.read_fd = None


def start_guardian(resource_name: str, backend: str = "",
                   record_file: str | Path | None = None, *, ready_timeout_s: float = 15.0,
                   heartbeat_timeout_s: float = 2.0) -> Guardian:
    """Start the guardian for one instrument and wait until it has reached it.

    Call before the executor connects (the guardian opens the instrument once).

    Parameters
    ----------
    resource_name : str
        VISA resource of the DG822.
    backend : str, optional
        pyvisa backend string ("" for the system VISA).
    record_file : str or Path, optional
        The guardian appends what it did to this file (for post-mortems).
    ready_timeout_s : float, optional
        Longest wait for the guardian to reach the instrument, s.
    heartbeat_timeout_s : float, optional
        See :attr:`Guardian.timeout_s`.

    Raises
    ------
    GuardianError
        The guardian did not report ``ready`` (its reason is in the message).
    """
    cmd_read, cmd_write = os.pipe()
    reply_read, reply_write = os.pipe()
    args = [sys.executable, "-m", "hardware.guardian", resource_name, backend or "-",
            str(cmd_read), str(reply_write)]
    if record_file is not None:
        args.append(str(record_file))
    try:
        proc = subprocess.Popen(args, pass_fds=(cmd_read, reply_write), start_new_session=True,
                                stdin=subprocess.DEVNULL)
    finally:
        os.close(cmd_read)
        os.close(reply_write)
    guardian = Guardian(proc, cmd_write, reply_read, heartbeat_timeout_s,
                        None if record_file is None else Path(record_file))
    answer = _read_line(reply_read, ready_timeout_s)
    if not answer.startswith("ready"):
        exited = proc.poll()
        _dismiss(guardian)
        why = answer or (f"it exited with code {exited} before answering" if exited is not None
                         else f"no answer within {ready_timeout_s} s")
        raise GuardianError(f"the guardian cannot reach {resource_name!r}: {why}")
    log.info("guardian %d %s", proc.pid, answer)
    return guardian


def _read_line(fd: int, timeout_s: float) -> str:
    """One line from ``fd`` within ``timeout_s`` (what arrived, possibly empty)."""
    got, deadline = b"", time.monotonic() + timeout_s
    while b"\n" not in got:
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            break
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        got += chunk
    return got.split(b"\n", 1)[0].decode("utf-8", "replace").strip()


def _dismiss(guardian: Guardian) -> None:
    """Stop a guardian that never became ready (it has not touched the output)."""
    with contextlib.suppress(OSError):
        guardian.process.kill()
    guardian.process.wait(timeout=5.0)
    for fd in (guardian.write_fd, guardian.read_fd):
        if fd is not None:
            os.close(fd)
    guardian.write_fd = guardian.read_fd = None


def _record(path: str | None, text: str) -> None:
    """Append a line to the record; a record that cannot be written never stops the
    guardian from acting."""
    if path is None:
        return
    line = f"{time.strftime('%Y-%m-%dT%H:%M:%S')} guardian {os.getpid()}: {text}\n"
    with contextlib.suppress(OSError):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(line)


def _open(resource_name: str, backend: str) -> Any:
    import pyvisa

    res: Any = pyvisa.ResourceManager(backend).open_resource(
        resource_name, read_termination="\n", write_termination="\n")
    res.timeout = 2000
    return res


def _identify(resource_name: str, backend: str) -> str:
    """``*IDN?`` of the instrument, to prove it can be reached; raises on failure."""
    res = _open(resource_name, backend)
    try:
        return str(res.query("*IDN?")).strip()
    finally:
        res.close()


def _make_safe(resource_name: str, backend: str, record: str | None) -> int:
    """Clear the device, switch the output OFF and read it back, retrying; each attempt
    on a fresh connection and within :data:`_ATTEMPT_LIMIT_S`."""
    from hardware.generator_session import device_clear

    for attempt in range(_OFF_ATTEMPTS):  # the port may take a moment to be released
        try:
            with _deadline(_ATTEMPT_LIMIT_S):
                res = _open(resource_name, backend)
                try:
                    with contextlib.suppress(Exception):  # not every interface has a clear
                        device_clear(res)
                    res.write(":OUTP1 OFF")
                    state = str(res.query(":OUTP1?")).strip()
                finally:
                    res.close()
            _record(record, f"sent :OUTP1 OFF; :OUTP1? -> {state}")
            if state.upper() in ("OFF", "0"):
                return 0
        except Exception as exc:
            _record(record, f"attempt {attempt + 1} of {_OFF_ATTEMPTS}: {exc}")
        time.sleep(_OFF_PAUSE_S)
    _record(record, "the output could NOT be confirmed OFF")
    return 1


@contextlib.contextmanager
def _deadline(seconds: float) -> Iterator[None]:
    """Raise TimeoutError in the block after ``seconds`` (SIGALRM; main thread only).

    The guardian's last duty must not hang on a driver that never returns: a VISA call
    that spins on a dead connection is interrupted, and the next attempt starts afresh.
    """
    def expire(signum: int, frame: Any) -> None:
        raise TimeoutError(f"no answer within {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def _serve(cmd_fd: int, reply_fd: int) -> bytes:
    """Echo heartbeats until the executor's pipe closes; return the last bytes seen."""
    tail = b""
    while True:
        chunk = os.read(cmd_fd, 4096)
        if not chunk:
            return tail
        tail = (tail + chunk)[-len(_RELEASE):]
        if chunk.endswith(_BEAT):
            with contextlib.suppress(OSError):
                os.write(reply_fd, _BEAT)


def main(argv: list[str]) -> int:
    """Entry point of the guardian process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    resource_name, backend, cmd_fd, reply_fd = argv[0], argv[1], int(argv[2]), int(argv[3])
    record = argv[4] if len(argv) > 4 else None
    backend = "" if backend == "-" else backend
    try:
        idn = _identify(resource_name, backend)
    except Exception as exc:
        _record(record, f"cannot reach {resource_name}: {exc}")
        os.write(reply_fd, f"cannot open the instrument: {exc}\n".encode())
        return 1
    _record(record, f"watching {resource_name} ({idn})")
    os.write(reply_fd, f"ready {idn}\n".encode())
    if _serve(cmd_fd, reply_fd) == _RELEASE:
        _record(record, "released")
        return 0
    _record(record, "executor died: switching the output off")
    return _make_safe(resource_name, backend, record)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
