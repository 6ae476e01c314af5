"""Compiled code on its first use: ``python -m hybrid.kernel_prepare`` fills numba's cache.

Three numba modules are compiled once and cached: the simulation kernel
(:mod:`hybrid.kernel`, about 24 s), the planner's free-heading search
(:mod:`hybrid.free_srs_kernel`, about 3 s) and the synthesis layout's choice
(:mod:`hybrid.synthesis_kernel`, about 2 s).  Until they are in the cache, their users run
NumPy (the same outcomes; for the planner the same bits) and call
:func:`prepare_in_background`, which starts this module in a detached process; run it by
hand to compile in the foreground, for instance after installing on a bench computer.
One at a time per user: a second one started while the first compiles returns at once
(a lock file in the temporary directory).  ``SOFTDUBINS_KERNEL_COMPILE=wait`` compiles
in the foreground on first use instead.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["COMPILE_VARIABLE", "from_cache", "main", "prepare", "prepare_in_background",
           "ready_or_background"]

log = logging.getLogger(__name__)
#: "wait": compiled code is compiled in the foreground on first use, instead of NumPy
#: running while this module compiles it in the background.
COMPILE_VARIABLE = "SOFTDUBINS_KERNEL_COMPILE"


def from_cache(function: Any, signature: tuple[Any, ...]) -> bool:
    """Whether ``function`` (a numba dispatcher with ``cache=True``) is compiled for
    ``signature`` (argument types) in this process or in numba's cache; loads it from the
    cache if so, as ``Dispatcher.compile`` does, so that calling it then compiles nothing."""
    from numba.core.compiler_lock import global_compiler_lock

    with global_compiler_lock:
        if signature in function.overloads:
            return True
        cres = function._cache.load_overload(signature, function.targetctx)
        if cres is None:
            return False
        if not cres.objectmode:
            function.targetctx.insert_user_function(cres.entry_point, cres.fndesc,
                                                    [cres.library])
        function.add_overload(cres)
        return True


def ready_or_background(module: Any) -> Any:
    """``module`` (a numba module with ``signatures()``: its compiled functions and their
    argument types) when it is compiled, or may be compiled now (``SOFTDUBINS_KERNEL_COMPILE
    =wait``); else None, with its compilation started in the background."""
    if os.environ.get(COMPILE_VARIABLE) == "wait" or all(
            from_cache(f, sig) for f, sig in module.signatures()):
        return module
    prepare_in_background()
    return None


_STARTED: list[subprocess.Popen[bytes]] = []


def prepare_in_background() -> None:
    """Start :mod:`hybrid.kernel_prepare` (once per process), detached: it outlives this
    process and ignores its terminal's Ctrl-C."""
    if _STARTED:
        return
    # Run from the folder holding this hybrid package: "-m" imports from the working
    # directory first, which may hold another copy (a source tree beside an install),
    # whose kernel numba would cache apart from this one.
    root = Path(__file__).resolve().parent.parent
    _STARTED.append(subprocess.Popen(
        [sys.executable, "-m", "hybrid.kernel_prepare"], cwd=root, stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
    log.info("compiling the simulation kernel in the background (once, about 20 s); the "
             "NumPy engine runs until it is ready")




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


@contextlib.contextmanager
def _waiting() -> Iterator[None]:
    """``SOFTDUBINS_KERNEL_COMPILE=wait`` while the block runs: compile, do not defer."""
    old = os.environ.get(COMPILE_VARIABLE)
    os.environ[COMPILE_VARIABLE] = "wait"
    try:
        yield
    finally:
        if old is None:
            del os.environ[COMPILE_VARIABLE]
        else:
            os.environ[COMPILE_VARIABLE] = old


def prepare() -> float | None:
    """Compile (or load) the planner's search, the kernel and its probe into numba's
    cache; returns the seconds it took, or None when another process is compiling now."""
    import numpy as np

    from hybrid.controller import paper_controller
    from hybrid.kernel_run import run_compiled, unsupported
    from hybrid.simulate import Campaign, _prepare
    from hybrid.words import free_word_lengths

    with _only_one() as mine:
        if not mine:
            log.info("another process is compiling the kernel")
            return None
        t0 = time.perf_counter()
        with _waiting():
            # enough queries for the chunked search, the compiled one
            free_word_lengths(np.linspace(0.0, 3.0, 16), np.full(16, 2.0))
            synthesis = paper_controller(layout="synthesis")  # the synthesis layout's choice
            synthesis.select(synthesis.observe(np.array([[0.0, 0.0, 1.0]]), (3.0, 0.0), 3.0))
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
