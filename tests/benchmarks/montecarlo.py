"""Monte Carlo throughput: our vectorised closed loop vs python-control, run by run.

Campaign: start (0, 0, π/6), goal (10, 0), Gaussian state noise of amplitude 0.01,
the paper's controller (Table III layout, eq. 19 schedule, goal radius 0.25 R_min,
Δt = 1/15 s, Euler step eq. 20), default time limit, N = 5000 runs.

* ours — :func:`hybrid.simulate.simulate` on all N runs at once (the controller's
  nominal robot with the noise above).
* python-control — the same closed loop (``analysis.iosys.closed_loop``: the
  eq. (20) plant as a discrete ``control.nlsys`` interconnected with the same
  controller) run with ``control.input_output_response``, one run at a time, fed the
  same noise.  A few runs are timed; the cost per step is scaled to the campaign's
  total number of run-steps (each run until it reaches or times out).  The timed
  runs' trajectories are checked against ours (max pose difference printed).

Target: ours ≥ 1000× faster per run.  Also printed: run·steps per second.

Run: ``python tests/benchmarks/montecarlo.py [--runs 5000] [--reference-runs 3]``
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from analysis.iosys import closed_loop, run_closed_loop
from hybrid.controller import paper_controller
from hybrid.noise import state_noise, stream_key
from hybrid.robot import nominal_robot
from hybrid.simulate import Campaign, simulate

START = (0.0, 0.0, math.pi / 6)
GOAL = (10.0, 0.0)
AMPLITUDE = 0.01
SEED = 2024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5000)
    parser.add_argument("--reference-runs", type=int, default=3)
    args = parser.parse_args()

    ctrl = paper_controller()
    dt = ctrl.sample_time
    t0 = time.perf_counter()
    robot = nominal_robot(ctrl, noise="gauss", amplitude=AMPLITUDE)
    result = simulate(ctrl, robot, Campaign(START, GOAL, runs=args.runs, seed=SEED))
    ours = time.perf_counter() - t0
    limit_steps = math.ceil(result.config["time_limit"] / dt - 1e-9)
    steps = np.where(result.reached, np.round(result.time_to_reach / dt), limit_steps)
    run_steps = int(steps.sum())

    key = stream_key(SEED)
    system = closed_loop(ctrl, GOAL, math.hypot(GOAL[0] - START[0], GOAL[1] - START[1]))
    ref_time, ref_steps, worst = 0.0, 0, 0.0
    for run in range(args.reference_runs):
        n = int(steps[run])
        noise = np.vstack([AMPLITUDE * state_noise(key, [run], k, "gauss") for k in range(n)])
        t0 = time.perf_counter()
        poses = run_closed_loop(system, START, noise, dt)
        ref_time += time.perf_counter() - t0
        ref_steps += n
        worst = max(worst, float(np.max(np.abs(poses[-1] - result.final_pose[run]))))
    per_step = ref_time / ref_steps
    reference = per_step * run_steps

    print(f"campaign          N={args.runs}, start {START}, goal {GOAL}, gauss a={AMPLITUDE}, "
          f"layout {ctrl.layout.name}, goal radius {ctrl.goal_radius} R_min, "
          f"time limit {result.config['time_limit']:.1f} s, dt {dt:.4f} s, euler")
    print(f"reach rate        {result.reach_rate:.4f}  95% CI "
          f"[{result.reach_rate_ci[0]:.4f}, {result.reach_rate_ci[1]:.4f}]")
    print(f"run-steps         {run_steps}  (simulated {result.steps} time steps)")
    print(f"ours              {ours:.3f} s total, {1e6 * ours / args.runs:.1f} us per run, "
          f"{run_steps / ours:.3g} run-steps/s")
    print(f"python-control    {1e6 * per_step:.1f} us per step over {args.reference_runs} runs "
          f"({ref_steps} steps, {ref_time:.2f} s) -> {reference:.0f} s for the campaign, "
          f"{1e3 * reference / args.runs:.1f} ms per run")
    print(f"agreement         max |final pose difference| over timed runs = {worst:.2e}")
    print(f"speed-up per run  {reference / ours:.0f}x  (target >= 1000x)")


if __name__ == "__main__":
    main()
