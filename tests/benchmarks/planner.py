"""Throughput of the shortest prescribed-heading path on random queries.

Prints, for the same N random (alpha, beta, d) queries:

* ours     — ``hybrid.fast_path.shortest_prescribed_length`` on the whole batch: the
  shortest of the complete family (RS+R, RS-R and the four S±RS± words);
* OMPL     — ``ompl.base.DubinsStateSpace(1).distance`` called in a Python loop
  (a forward-only Dubins car: a different problem of the same size, the usual way a
  Python user would query a compiled planner);
* floor    — NumPy computing only the sines, cosines, atan2 and sqrt that the closed
  form needs, on the same arrays: no implementation of the formulas can beat it.

Targets: ours >= 10x the OMPL loop (ours on every core the process may use, as a user
calls it; OMPL's loop is one Python thread), ours on one thread <= 1.5x the floor.

Run: ``python tests/benchmarks/planner.py [--n 1000000] [--repeat 5]``
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from hybrid.fast_path import available_cores, shortest_prescribed_length
from hybrid.words import prescribed_word_lengths


def _best_time(fn: Callable[[], object], repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return float(best)


def _floor(alpha: np.ndarray, beta: np.ndarray, d: np.ndarray) -> None:
    np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    np.arctan2(alpha, beta)
    np.sqrt(d)


def _ompl_loop(alpha: np.ndarray, beta: np.ndarray, d: np.ndarray) -> np.ndarray:
    from ompl import base as ob

    space = ob.DubinsStateSpace(1.0)
    a, b = space.allocState(), space.allocState()
    a.setX(0.0)
    a.setY(0.0)
    b.setY(0.0)
    out = np.empty(alpha.size)
    distance = space.distance
    for k in range(alpha.size):
        a.setYaw(alpha[k])
        b.setX(d[k])
        b.setYaw(beta[k])
        out[k] = distance(a, b)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="number of queries")
    parser.add_argument("--repeat", type=int, default=5, help="repetitions (best is kept)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    alpha = rng.uniform(0.0, 2 * np.pi, args.n)
    beta = rng.uniform(0.0, 2 * np.pi, args.n)
    d = rng.uniform(0.0, 20.0, args.n)

    lengths = shortest_prescribed_length(alpha, beta, d)
    words = prescribed_word_lengths(alpha, beta, d)
    reference = np.min(np.stack([w.length for w in words.values()]), axis=0)
    agreement = float(np.max(np.abs(lengths - reference)))

    ours = _best_time(lambda: shortest_prescribed_length(alpha, beta, d), args.repeat)
    single = _best_time(lambda: shortest_prescribed_length(alpha, beta, d, threads=1),
                        args.repeat)
    floor = _best_time(lambda: _floor(alpha, beta, d), args.repeat)
    start = time.perf_counter()
    _ompl_loop(alpha, beta, d)
    ompl = time.perf_counter() - start

    print(f"queries            {args.n}")
    print(f"ours (batch)       {ours:8.4f} s   {args.n / ours:14,.0f} queries/s   "
          f"({available_cores()} threads)")
    print(f"ours, one thread   {single:8.4f} s   {args.n / single:14,.0f} queries/s")
    print(f"OMPL Dubins loop   {ompl:8.4f} s   {args.n / ompl:14,.0f} queries/s")
    print(f"NumPy trig floor   {floor:8.4f} s   {args.n / floor:14,.0f} queries/s")
    print(f"ours vs OMPL loop  {ompl / ours:8.1f} x faster   (target >= 10)")
    print(f"ours vs floor      {single / floor:8.2f} x the floor (target <= 1.5; one "
          "thread each)")
    print(f"fast path vs general batch API: max |difference| = {agreement:.2e}")


if __name__ == "__main__":
    main()
