"""Cost of one verification case, against the closed form and a single IPOPT solve.

Baselines measured in the same process: the closed-form planner for the same
queries, and one restricted IPOPT solve of RS+R.  Prints CPU seconds per case and
the ratios, and the projected CPU time of the default grid (780 cases).

Run:  python tests/benchmarks/verify.py [--cases N]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from analysis.ocp import OcpProblem, solve_word
from analysis.verify import GRIDS, verify_case
from hybrid.words import prescribed_word_lengths


def _cpu(func, repeats: int) -> float:  # type: ignore[no-untyped-def]
    start = time.process_time()
    for _ in range(repeats):
        func()
    return (time.process_time() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=12)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    cases = [tuple(c) for c in rng.permutation(GRIDS["default"].prescribed_cases())[: args.cases]]
    verify_case(*cases[0])  # build every NLP once
    closed = _cpu(lambda: [prescribed_word_lengths(*c) for c in cases], 20) / len(cases)
    one_solve = _cpu(lambda: solve_word(OcpProblem(0.5, 5.0, 2.0), "RS+R", starts=1), 20)
    per_case = _cpu(lambda: [verify_case(*c) for c in cases], 1) / len(cases)
    print(f"closed form per query      {closed * 1e6:10.1f} us")
    print(f"one IPOPT restricted solve {one_solve * 1e3:10.2f} ms")
    print(f"verify_case (CPU)          {per_case:10.3f} s  = {per_case / one_solve:.0f} solves"
          f"  = {per_case / closed:.0f} x closed form")
    print(f"default grid, projected    {780 * per_case / 2:10.0f} s on 2 free cores")


if __name__ == "__main__":
    main()
