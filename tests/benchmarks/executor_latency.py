"""Executor frame-to-command latency on the digital twin.

Latency = from the moment a frame is in hand to the moment the executor has sent
(and, for a mode change, read back and error-checked) the generator command: tracking,
filtering, controller.observe/select and the VISA exchange with the simulated DG822.
It is compared with the tracker alone on the same frames (the baseline).  A real
USB-TMC DG822 adds its own round trips (a frequency change is 1 write + 2 queries).

Run:  python tests/benchmarks/executor_latency.py [--layout NAME | --controller FILE]
      [--scenario NAME] [--full-resolution]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from hardware.render import RobotRenderer
from hardware.tracker import Tracker
from hardware.twin import run_twin, twin_calibration
from hardware.twin_scenarios import ALL_SCENARIOS, TwinScenario
from hybrid.controller import paper_controller
from hybrid.controller_file import load_controller


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full-resolution", action="store_true",
                        help="also run a short scenario at 2448x2048")
    parser.add_argument("--out", default="/tmp/softdubins-latency")
    parser.add_argument("--layout", default="rsminus",
                        help="layout on the paper's modes (default rsminus; synthesis too)")
    parser.add_argument("--controller", metavar="FILE", help="a controller file instead")
    parser.add_argument("--scenario", default="wind", choices=sorted(ALL_SCENARIOS),
                        help="twin scenario (default wind; dock: a goal with a heading)")
    args = parser.parse_args()
    ctrl = (load_controller(args.controller) if args.controller
            else paper_controller(layout=args.layout))
    print(f"controller {ctrl.name} (layout {ctrl.layout.name})")
    cases = [(f"{args.scenario}, 960x720", ALL_SCENARIOS[args.scenario], (960, 720))]
    if args.full_resolution:
        short = TwinScenario("short", starts=((0.0, 0.0, 2.5),), goals=((3.0, 0.0),))
        cases.append(("short, 2448x2048", short, (2448, 2048)))
    for name, scenario, size in cases:
        path = f"{args.out}-{size[0]}.csv"
        run = run_twin(ctrl, scenario, log_path=path, image_size=size)
        df = pd.read_csv(path)
        timed = df["latency_ms"].notna()  # frames without a decision (e.g. the last) have none
        lat = df.loc[timed, "latency_ms"].to_numpy()
        cmd = df.loc[timed, "command"].fillna("").str.len().to_numpy() > 0
        # baseline: the tracker alone, on frames rendered like the twin's
        cal = twin_calibration(scenario, ctrl.rmin_mm, size)
        renderer = RobotRenderer(cal)
        poses = df[["x_mm", "y_mm", "theta"]].dropna().to_numpy()[:60]
        frames = [renderer.render(p, k) for k, p in enumerate(poses)]
        tracker = Tracker(cal)
        tracker.track(frames[0])
        t0 = time.perf_counter()
        for f in frames:
            tracker.track(f)
        track_ms = 1000 * (time.perf_counter() - t0) / len(frames)
        print(f"{name}: {run.result.reason}, {len(df)} frames, {int(cmd.sum())} with a command")
        print(f"  latency all frames    median {np.median(lat):6.2f} ms  p95 "
              f"{np.percentile(lat, 95):6.2f}  max {lat.max():6.2f}")
        if cmd.any():
            print(f"  frames with a command median {np.median(lat[cmd]):6.2f} ms  max "
                  f"{lat[cmd].max():6.2f}")
        print(f"  tracker alone (ROI)   mean   {track_ms:6.2f} ms  -> median latency is "
              f"{np.median(lat) / track_ms:.2f} x tracking")
        print(f"  budget at 15 fps: 66.7 ms; worst frame uses {lat.max() / 66.7:.0%}")


if __name__ == "__main__":
    main()
