"""The kernel's first use: "auto" runs NumPy while hybrid.kernel_prepare compiles it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytest.importorskip("numba")

_FIRST = """
import math
from hybrid import free_srs, kernel, kernel_prepare
from hybrid.controller import paper_controller
from hybrid.simulate import Campaign, simulate
r = simulate(paper_controller(), None, Campaign((0, 0, math.pi / 6), (10, 0), runs=50, seed=1))
started = bool(kernel_prepare._STARTED)
planner = free_srs._compiled() is not None  # the planner's search: compiled yet?
code = kernel_prepare._STARTED[0].wait(timeout=600) if started else None
loaded = len(kernel.run_kernel.overloads)
misses = sum(kernel.run_kernel.stats.cache_misses.values())
print(started, code, loaded, misses, r.reach_rate, planner)
"""


def _first(tmp_path) -> list[str]:
    """_FIRST run as a script (as the softdubins entry point runs) from a working directory
    that holds another "hybrid" package, one that exits 3 when imported."""
    script, decoy = tmp_path / "script", tmp_path / "cwd" / "hybrid"
    for folder in (script, decoy):
        folder.mkdir(parents=True, exist_ok=True)
    (script / "first.py").write_text(_FIRST)
    (decoy / "__init__.py").write_text("raise SystemExit(3)\n")
    env = {k: v for k, v in os.environ.items() if k != "SOFTDUBINS_KERNEL_COMPILE"}
    out = subprocess.run([sys.executable, str(script / "first.py")], capture_output=True,
                         text=True, env={**env, "NUMBA_CACHE_DIR": str(tmp_path / "cache")},
                         cwd=decoy.parent, timeout=900, check=True)
    return out.stdout.split()


def test_first_use_runs_numpy_and_compiles_in_the_background(tmp_path) -> None:
    # An empty cache: the first process starts the preparer, runs NumPy (the kernel is
    # neither loaded nor compiled in it) and the preparer exits 0 (it compiled this
    # hybrid package, not the working directory's); the next process loads the kernel
    # from the cache (one overload, no compilation) and starts nothing.
    # The planner's compiled search likewise: NumPy first, compiled once it is cached.
    started, code, loaded, misses, rate, planner = _first(tmp_path)
    assert (started, code, loaded, misses, planner) == ("True", "0", "0", "0", "False")
    again = _first(tmp_path)
    assert again[:4] == ["False", "None", "1", "0"] and again[5] == "True"
    assert again[4] == rate  # the same outcomes from both engines


def test_a_second_preparer_returns_at_once() -> None:
    from hybrid.kernel_prepare import _only_one, prepare

    with _only_one() as mine:
        assert mine
        assert prepare() is None
