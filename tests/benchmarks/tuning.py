"""Benchmark: one tuning candidate, batched conditions vs one simulate call per condition.

Prints the CPU time of scoring a candidate on the paper's six noise conditions with
:func:`analysis.tuning_space.evaluate_controller` (all conditions in one loop of
:func:`hybrid.simulate.simulate_batch`) against the baseline of six
:func:`hybrid.simulate.simulate` calls, measured in the same process, and checks that
both give the same reach counts.

Run: ``python tests/benchmarks/tuning.py [runs]``.
"""

from __future__ import annotations

import sys
import time

from analysis.stability import PAPER_SCENARIO, rate_row, with_noise
from analysis.tuning_space import EvaluationSpec, evaluate_controller
from hybrid.controller import Controller, paper_controller
from hybrid.robot import nominal_robot
from hybrid.schedules import PowerSchedule
from hybrid.simulate import Campaign, simulate


def _baseline(ctrl: Controller, spec: EvaluationSpec) -> list[int]:
    out = []
    for cond, seed in zip(spec.conditions, spec.seeds, strict=True):
        res = simulate(ctrl, with_noise(nominal_robot(ctrl), cond),
                       Campaign(PAPER_SCENARIO.start, PAPER_SCENARIO.goal, runs=spec.runs,
                                seed=seed, time_limit=PAPER_SCENARIO.limit))
        out.append(rate_row(res, cond, seed).reached)
    return out


def main(runs: int = 128) -> None:
    spec = EvaluationSpec.make(0, runs=runs, scenarios=PAPER_SCENARIO)
    paper = paper_controller()
    evaluate_controller(paper, spec)  # builds the memoised noise table outside the timing
    rsminus = paper_controller(layout="rsminus", schedule=PowerSchedule(0.1, 0.2, 0.9, 0.30103))
    for ctrl in (paper, rsminus):
        t0 = time.process_time()
        base = _baseline(ctrl, spec)
        t1 = time.process_time()
        fast = [r.reached for r in evaluate_controller(ctrl, spec).rows]
        t2 = time.process_time()
        assert base == fast, (base, fast)
        print(f"{ctrl.layout.name:8s} runs/condition {runs}: simulate x6 {t1 - t0:.2f} s CPU, "
              f"batched {t2 - t1:.2f} s CPU, speed-up {(t1 - t0) / (t2 - t1):.2f}x")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 128)
