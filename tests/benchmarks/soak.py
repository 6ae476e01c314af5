"""Soak test: many short twin runs in one process — no crash, no growth of memory.

Every run goes through the whole executor (set-up of the simulated DG822, camera,
tracker, closed loop, log, shutdown), cycling through clean runs and each bench
fault the twin can inject (frozen and cropped camera, a stuck robot, a bumped
camera, instrument time-out and error, a lost OFF command, a camera that stops or
fails), so that every ending path is exercised again and again.  Resident memory is
read after a warm-up and at the end; the run fails (exit 1) if any run raised, left
the output ON without saying so, or if memory grew by more than ``--tolerance``.

Run:  python tests/benchmarks/soak.py [--runs 1000] [--warmup 100] [--tolerance 0.10]
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from hardware.twin import run_twin
from hardware.twin_scenarios import Faults, TwinScenario
from hybrid.controller import paper_controller

#: A run of about two seconds: the goal is a few goal radii away.
SHORT = TwinScenario("soak", starts=((0.0, 0.0, 0.2),), goals=((1.0, 0.0),),
                     max_run_time_s=6.0)

#: The faults cycled through, one per run (None: a clean run).
FAULTS: tuple[Faults | None, ...] = (
    None,
    Faults(camera_freeze_frame=3),
    Faults(crop_left_px=7),
    Faults(stuck_frame=2),
    Faults(camera_shift=(4, 60, 0)),
    Faults(instrument_timeout_on=1),
    Faults(instrument_error_on=1),
    Faults(off_fails=1),
    Faults(camera_stop_frame=5),
    Faults(camera_error_frame=4),
)


def rss_mib() -> float:
    """Resident set size of this process, MiB (Linux ``/proc``)."""
    with open("/proc/self/statm", encoding="ascii") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=100)
    parser.add_argument("--tolerance", type=float, default=0.10,
                        help="allowed relative growth of resident memory after warm-up")
    args = parser.parse_args()
    logging.disable(logging.CRITICAL)  # faults log errors by design
    ctrl = paper_controller(layout="rsminus")
    reasons: Counter[str] = Counter()
    failures: list[str] = []
    baseline = float("nan")
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.runs):
            faults = FAULTS[k % len(FAULTS)]
            try:
                run = run_twin(ctrl, SHORT, seed=k, faults=faults, image_size=(320, 240),
                               log_path=Path(tmp) / "soak.csv")
            except Exception as exc:  # a crash is what this script looks for
                failures.append(f"run {k} ({faults}): {type(exc).__name__}: {exc}")
                continue
            reasons[run.result.reason] += 1
            if run.output_on_after and run.result.output_off:
                failures.append(f"run {k} ({faults}): output ON but reported OFF")
            if k + 1 == args.warmup:
                gc.collect()
                baseline = rss_mib()
            if (k + 1) % 100 == 0:
                print(f"{k + 1:5d} runs, {time.perf_counter() - start:6.1f} s, "
                      f"RSS {rss_mib():7.1f} MiB", flush=True)
    gc.collect()
    final = rss_mib()
    growth = final / baseline - 1.0
    print(f"endings: {dict(sorted(reasons.items()))}")
    print(f"RSS after warm-up {baseline:.1f} MiB, at the end {final:.1f} MiB "
          f"(ratio {final / baseline:.3f}); {len(failures)} failed runs")
    for line in failures[:20]:
        print("  " + line)
    ok = not failures and growth <= args.tolerance
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
