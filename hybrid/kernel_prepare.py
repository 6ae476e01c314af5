"""Compile the simulation kernel into numba's cache: ``python -m hybrid.kernel_prepare``.

The "auto" engine starts this in the background on the kernel's first use (see
:mod:`hybrid.kernel_run`); run it by hand to compile in the foreground, for instance
after installing on a bench computer.  One at a time per user: a second one started
while the first compiles returns at once (a lock file in the temporary directory).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

__all__ = ["main", "prepare"]

log = logging.getLogger(__name__)


@contextlib.contextmanager
def _only_one() -> Iterator[bool]:
    """Whether this process holds the preparation lock (False: another one does)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield True
        return
    uid = os.getuid() if hasattr(os, "getuid") else 0
    path = Path(tempfile.gettempdir()) / f"softdubins-kernel-{uid}.lock"
    with path.open("a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def prepare() -> float | None:
    """Compile (or load) the kernel and its probe into numba's cache; returns the seconds
    it took, or None when another process is compiling it now."""
    from hybrid.controller import paper_controller
    from hybrid.kernel_run import run_compiled, unsupported
    from hybrid.simulate import Campaign, _prepare

    with _only_one() as mine:
        if not mine:
            log.info("another process is compiling the kernel")
            return None
        t0 = time.perf_counter()
        ctrl = paper_controller()
        batch = _prepare(ctrl, [(None, Campaign((0.0, 0.0, math.pi / 6), (10.0, 0.0),
                                               time_limit=1.0))])
        reason = unsupported(batch)  # compiles the probe
        if reason:
            log.warning("the compiled engine cannot run here: %s", reason)
            return None
        run_compiled(batch)  # compiles the kernel
        return time.perf_counter() - t0


def main() -> None:
    """Command line: compile, and say how long it took."""
    seconds = prepare()
    print("another process is compiling the kernel" if seconds is None
          else f"kernel compiled and cached in {seconds:.1f} s")


if __name__ == "__main__":
    main()
