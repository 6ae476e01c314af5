"""The synthesis layout's value table: the planner's optimal times at the grid's nodes.

:func:`synthesis_layout` returns the :class:`~hybrid.synthesis.SynthesisLayout` of a
mode set and goal radius: its table is read from the tables shipped with the package
(the paper's modes), from the user's cache, or computed with the planner
(:func:`hybrid.disc_goals.time_to_disc` at every node: about a minute on two cores for
the default grid) and cached.  :func:`rule_q_values` is the exact rule the table
approximates: the same look-ahead with the planner at the exact successors.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.modes import ModeSet
from hybrid.synthesis import SYNTHESIS_MODES, SynthesisGrid, SynthesisLayout, successors

__all__ = ["build_values", "rule_q_values", "synthesis_layout", "table_key"]

log = logging.getLogger(__name__)

#: Where the package's own tables are.
SHIPPED: Final = Path(__file__).with_name("data")
#: Bump when the planner's values change: a cached table of another version is not used.
PLANNER_VERSION: Final = 2
#: Nodes per planner call.
_CHUNK: Final = 90

Mapper = Callable[[Callable[[Any], Any], Iterable[Any]], Iterable[Any]]


def speeds_of(modes: ModeSet) -> dict[str, tuple[float, float]]:
    """(u1, u2) of S+, S- and R."""
    return {m: (modes[m].u1, modes[m].u2) for m in SYNTHESIS_MODES}


def table_key(modes: ModeSet, goal_radius: float, grid: SynthesisGrid) -> str:
    """A name for the table of these inputs (a hash of them and the planner version)."""
    data = {"speeds": speeds_of(modes), "goal_radius": float(goal_radius),
            "grid": grid.to_dict(), "family": "complete", "objective": "time",
            "planner": PLANNER_VERSION}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:20]


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "softdubins" / "synthesis"


def _node_times(item: tuple[NDArray[np.float64], NDArray[np.float64], float, ModeSet]
                ) -> NDArray[np.float64]:
    """T* at nodes (v, d) of one chunk (a picklable work item)."""
    from hybrid.disc_goals import time_to_disc

    v, d, radius, modes = item
    return time_to_disc(v, d, radius, modes=modes)


def build_values(modes: ModeSet, goal_radius: float, grid: SynthesisGrid,
                 mapper: Mapper = map) -> NDArray[np.float64]:
    """T* at every node, s, shape (n_d, n_v): the planner at each node.

    Parameters
    ----------
    modes : ModeSet
        Mode speeds; R must turn with radius 1 (R_min units).
    goal_radius : float
        Goal radius, R_min units.
    grid : SynthesisGrid
        The nodes.
    mapper : callable, optional
        ``map``-like function over the work items (e.g. a process pool's map).
    """
    if abs(modes.rmin - 1.0) > 1e-9:
        raise ValueError(f"the synthesis needs R to turn with radius 1 R_min, got "
                         f"u1/|u2| = {modes.rmin!r}")
    d = grid.distances(goal_radius)
    v = grid.deviations()
    dd, vv = (x.ravel() for x in np.meshgrid(d, v, indexing="ij"))
    items = [(vv[i:i + _CHUNK], dd[i:i + _CHUNK], goal_radius, modes)
             for i in range(0, dd.size, _CHUNK)]
    parts = []
    for k, part in enumerate(mapper(_node_times, items)):
        parts.append(part)
        if k % 10 == 9:
            log.info("synthesis table: %d of %d nodes", min((k + 1) * _CHUNK, dd.size), dd.size)
    return np.concatenate(parts).reshape(d.size, v.size)


def synthesis_layout(modes: ModeSet, goal_radius: float, grid: SynthesisGrid | None = None,
                     mapper: Mapper = map, **params: Any) -> SynthesisLayout:
    """The synthesis layout of ``modes`` and ``goal_radius`` (R_min units); its table
    shipped, cached or computed (see the module docstring).  ``params``: the other
    :class:`~hybrid.synthesis.SynthesisLayout` fields (hysteresis, dwell, …)."""
    grid = grid or SynthesisGrid()
    name = f"{table_key(modes, goal_radius, grid)}.npy"
    for folder in (SHIPPED, _cache_dir()):
        if (folder / name).is_file():
            values = np.load(folder / name)
            break
    else:
        log.info("computing the synthesis table (%d nodes) with the planner",
                 grid.n_d * grid.n_v)
        values = build_values(modes, goal_radius, grid, mapper)
        _store(_cache_dir() / name, values)
    return SynthesisLayout(values, goal_radius, speeds_of(modes), grid, **params)


def _store(path: Path, values: NDArray[np.float64]) -> None:
    """Write a table atomically (a cache: failing to write it is only logged)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.save(f, values)
        os.replace(tmp, path)
    except OSError as exc:
        log.warning("could not cache the synthesis table in %s: %s", path, exc)


def rule_q_values(s: ArrayLike, v: ArrayLike, modes: ModeSet, goal_radius: float,
                  dt: float, velocities: Mapping[str, tuple[float, float]] | None = None
                  ) -> NDArray[np.float64]:
    """The exact rule: Q of S+, S-, R (rows) at (s R_min, v rad) with the planner at the
    exact successors, s (what the table interpolates; slow: a planner call per mode)."""
    from hybrid.disc_goals import time_to_disc

    ss, vv = np.asarray(s, dtype=float), np.asarray(v, dtype=float)
    speeds = velocities or speeds_of(modes)
    rows = []
    for m in SYNTHESIS_MODES:
        s1, v1 = successors(ss, vv, *speeds[m], dt)
        rows.append(dt + time_to_disc(v1, s1, goal_radius, modes=modes))
    return np.stack(rows)


def main(argv: list[str] | None = None) -> int:
    """``python -m hybrid.synthesis_table [FOLDER]``: compute the paper's table (its
    modes, the default goal radius and grid) on every core and write it to FOLDER (the
    package's shipped tables by default)."""
    import sys
    from concurrent.futures import ProcessPoolExecutor

    from hybrid.controller import DEFAULT_GOAL_RADIUS
    from hybrid.modes import PAPER_MODES

    args = sys.argv[1:] if argv is None else argv
    folder = Path(args[0]) if args else SHIPPED
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    grid = SynthesisGrid()
    with ProcessPoolExecutor() as pool:
        values = build_values(PAPER_MODES, DEFAULT_GOAL_RADIUS, grid, pool.map)
    folder.mkdir(parents=True, exist_ok=True)
    _store(folder / f"{table_key(PAPER_MODES, DEFAULT_GOAL_RADIUS, grid)}.npy", values)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
