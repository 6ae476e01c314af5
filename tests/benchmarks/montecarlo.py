"""Monte Carlo throughput: the compiled kernel, the NumPy loop and python-control, run by run.

Campaign: start (0, 0, π/6), goal (10, 0), Gaussian state noise of amplitude 0.01,
the paper's controller (Table III layout, eq. 19 schedule, goal radius 0.25 R_min,
Δt = 1/15 s, Euler step eq. 20), default time limit.

* compiled — :func:`hybrid.simulate.simulate` with ``engine="compiled"`` (the numba
  kernel, :mod:`hybrid.kernel`) on 1 and 2 threads; checked against the NumPy engine:
  the same reach flags and step counts, poses within 1e-9 (and whether bit-identical).
* numpy — the same with ``engine="numpy"`` (the vectorised reference; one thread).
* python-control — the same closed loop (``analysis.iosys.closed_loop``: the eq. (20)
  plant as a discrete ``control.nlsys`` interconnected with the same controller) run
  with ``control.input_output_response``, one run at a time, fed the same noise.  A
  few runs are timed; the cost per step is scaled to the campaign's run-steps (each
  run until it reaches or times out), and their final poses are checked against ours.

Then the compiled engine alone at N = 1e3 … 1e6 (``--huge``: also 1e7), streamed in
chunks as the ``simulate`` command runs it, each N in a fresh process (peak resident
memory, VmHWM, is a process high-water mark); and a user's first command after
installing (empty numba cache: NumPy while the kernel compiles in the background), the
next one, and the wait of ``engine="compiled"`` on an empty cache.

Targets: compiled ≥ 40 M run-steps/s on 2 threads at N = 100 000; ≥ 1000× python-control.

Run: ``python tests/benchmarks/montecarlo.py [--runs 5000 100000] [--reference-runs 3]
[--huge] [--no-scaling]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

import numba
import numpy as np

from analysis.iosys import closed_loop, run_closed_loop
from hybrid.controller import paper_controller
from hybrid.kernel_prepare import COMPILE_VARIABLE
from hybrid.noise import state_noise, stream_key
from hybrid.results import SimulationResult
from hybrid.robot import nominal_robot
from hybrid.simulate import Campaign, simulate
from hybrid.stream import simulate_streamed

START = (0.0, 0.0, math.pi / 6)
GOAL = (10.0, 0.0)
AMPLITUDE = 0.01
SEED = 2024
CTRL = paper_controller()
ROBOT = nominal_robot(CTRL, noise="gauss", amplitude=AMPLITUDE)


def run(runs: int, engine: str) -> tuple[SimulationResult, float]:
    """The campaign of ``runs`` runs on ``engine``, and its wall time, s."""
    t0 = time.perf_counter()
    result = simulate(CTRL, ROBOT, Campaign(START, GOAL, runs=runs, seed=SEED), engine=engine)
    return result, time.perf_counter() - t0


def steps_of(result: SimulationResult) -> np.ndarray:
    """Samples each run saw (until it reached, or its time limit)."""
    dt = CTRL.sample_time
    limit = math.ceil(result.config["time_limit"] / dt - 1e-9)
    return np.where(result.reached, np.round(result.time_to_reach / dt), limit)


def agreement(a: SimulationResult, b: SimulationResult) -> str:
    same = (np.array_equal(a.reached, b.reached) and np.array_equal(steps_of(a), steps_of(b))
            and np.array_equal(a.switches, b.switches))
    worst = float(np.max(np.abs(a.final_pose - b.final_pose)))
    exact = np.array_equal(a.final_pose, b.final_pose) and np.array_equal(a.path_length,
                                                                         b.path_length)
    verdict = "OK" if same and worst <= 1e-9 else "MISMATCH"
    return (f"{verdict}: reach flags, step counts, switches {'identical' if same else 'DIFFER'};"
            f" max |pose difference| {worst:.1e}{' (bit-identical)' if exact else ''}")


def python_control(result: SimulationResult, runs: int) -> float:
    """Seconds per run-step of python-control over ``runs`` runs (final poses checked)."""
    key, dt = stream_key(SEED), CTRL.sample_time
    system = closed_loop(CTRL, GOAL, math.hypot(GOAL[0] - START[0], GOAL[1] - START[1]))
    elapsed, total, worst = 0.0, 0, 0.0
    for i in range(runs):
        n = int(steps_of(result)[i])
        noise = np.vstack([AMPLITUDE * state_noise(key, [i], k, "gauss") for k in range(n)])
        t0 = time.perf_counter()
        poses = run_closed_loop(system, START, noise, dt)
        elapsed += time.perf_counter() - t0
        total += n
        worst = max(worst, float(np.max(np.abs(poses[-1] - result.final_pose[i]))))
    print(f"python-control    {runs} runs, {total} steps, max |final pose difference| "
          f"{worst:.1e}")
    return elapsed / total


def throughput(sizes: list[int], reference_runs: int) -> None:
    run(10, "compiled")  # compile or load the kernel first (it picks numba's threading layer)
    threads_max = numba.get_num_threads()
    print(f"campaign          start {START}, goal {GOAL}, gauss a={AMPLITUDE}, layout "
          f"{CTRL.layout.name}, goal radius {CTRL.goal_radius} R_min, dt {CTRL.sample_time:.4f}"
          f" s, euler, {numba.threading_layer()} threads (max {threads_max})")
    print(f"{'N':>8} {'engine':<16} {'threads':>7} {'seconds':>9} {'run-steps/s':>12} "
          f"{'vs numpy':>9}")
    for n in sizes:
        reference, seconds = run(n, "numpy")
        run_steps = int(steps_of(reference).sum())
        rate = run_steps / seconds
        print(f"{n:>8} {'numpy':<16} {1:>7} {seconds:>9.3f} {rate:>12.3g} {1:>8.2f}x")
        for threads in (1, 2):
            numba.set_num_threads(min(threads, threads_max))
            compiled, seconds = run(n, "compiled")
            print(f"{n:>8} {'compiled':<16} {threads:>7} {seconds:>9.3f} "
                  f"{run_steps / seconds:>12.3g} {run_steps / seconds / rate:>8.2f}x")
        per_step = python_control(reference, reference_runs)
        print(f"{n:>8} {'python-control':<16} {1:>7} {per_step * run_steps:>9.0f} "
              f"{1 / per_step:>12.3g} {1 / per_step / rate:>8.4f}x  (scaled from the timed runs)")
        print(f"{'':>8} speed-up per run over python-control: compiled (2 threads) "
              f"{per_step * run_steps / seconds:.0f}x, numpy {per_step * rate:.0f}x "
              "(target >= 1000x)")
        print(f"{'':>8} compiled vs numpy: {agreement(reference, compiled)}; reach rate "
              f"{compiled.reach_rate:.4f}, {run_steps} run-steps")


def worker(n: int) -> None:
    """One scaling point, in this fresh process, streamed in chunks as the ``simulate``
    command runs it: JSON on stdout."""
    run(10, "compiled")
    base = _vm_hwm()
    t0 = time.perf_counter()
    summary = simulate_streamed(CTRL, ROBOT, Campaign(START, GOAL, runs=n, seed=SEED))
    seconds = time.perf_counter() - t0
    dt = CTRL.sample_time
    limit = math.ceil(summary.first.config["time_limit"] / dt - 1e-9)
    run_steps = round(summary.time_sum / dt) + (n - summary.reached) * limit
    print(json.dumps({"seconds": seconds, "run_steps": run_steps, "base_kb": base,
                      "peak_kb": _vm_hwm()}))


def _vm_hwm() -> int:
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmHWM"))


def _fresh(args: list[str], env: dict[str, str] | None = None) -> str:
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True,
                         check=True, env={**os.environ, **(env or {})})
    return out.stdout


def scaling(huge: bool) -> None:
    print("\ncompiled engine, one fresh process per N (all threads)")
    print(f"{'N':>9} {'seconds':>9} {'run-steps/s':>12} {'peak RSS MB':>12} "
          f"{'over base MB':>13} {'B per run':>10}")
    for exponent in range(3, 8 if huge else 7):
        n = 10**exponent
        r: dict[str, Any] = json.loads(_fresh(["--worker", str(n)]))
        extra = (r["peak_kb"] - r["base_kb"]) * 1024
        print(f"{n:>9} {r['seconds']:>9.2f} {r['run_steps'] / r['seconds']:>12.3g} "
              f"{r['peak_kb'] / 1024:>12.0f} {extra / 2**20:>13.0f} {extra / n:>10.0f}")


def compile_times() -> None:
    """A user's first command after installing (empty numba cache) and the next ones."""
    code = ("import sys, time; t = time.perf_counter(); "
            "from hybrid import kernel_prepare; "
            "from hybrid.controller import paper_controller; "
            "from hybrid.simulate import Campaign, simulate; "
            "simulate(paper_controller(), None, Campaign((0, 0, 0.5), (10, 0), runs=1000), "
            "engine=sys.argv[1]); first = time.perf_counter() - t; "
            "ready = (kernel_prepare._STARTED[0].wait() == 0 if kernel_prepare._STARTED "
            "else False); "
            "print(first, time.perf_counter() - t, ready)")
    env = {k: v for k, v in os.environ.items() if k != COMPILE_VARIABLE}
    with tempfile.TemporaryDirectory() as cache:
        def fresh(engine: str) -> list[float]:
            out = subprocess.run([sys.executable, "-c", code, engine], capture_output=True,
                                 text=True, check=True, env={**env, "NUMBA_CACHE_DIR": cache})
            return [float(w == "True") if w in ("True", "False") else float(w)
                    for w in out.stdout.split()]
        first, ready, started = fresh("auto")
        again = fresh("auto")[0]
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache
        waited = float(subprocess.run([sys.executable, "-c", code, "compiled"],
                                      capture_output=True, text=True, check=True,
                                      env=env).stdout.split()[0])
    print(f"\nfirst command after install (empty numba cache, 1000 runs, engine auto): "
          f"{first:.2f} s on NumPy while the kernel compiles in the background "
          f"({'ready' if started else 'NOT started'} {ready:.1f} s after the start); the next "
          f"command {again:.2f} s (kernel loaded from the cache); engine compiled, empty cache, "
          f"waiting for the compilation: {waited:.1f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, nargs="+", default=[5000, 100_000])
    parser.add_argument("--reference-runs", type=int, default=3)
    parser.add_argument("--huge", action="store_true", help="also N = 1e7 in the scaling")
    parser.add_argument("--no-scaling", action="store_true")
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.worker)
        return
    throughput(args.runs, args.reference_runs)
    if not args.no_scaling:
        scaling(args.huge)
        compile_times()


if __name__ == "__main__":
    main()
