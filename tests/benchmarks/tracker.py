"""Tracker throughput at the paper's camera resolution (2448 x 2048, Daheng MER2-503).

Prints frames per second of
  floor     cv2.cvtColor(BGR->HSV) + one cv2.inRange per foot (no morphology, no labels)
  full      Tracker searching the whole frame at full resolution every time
  cold      Tracker without a previous pose: downscaled search, then a window
  roi       Tracker with ROI tracking (the normal mode)
on the same pre-rendered frames of a moving robot, and the ratios to the floor.

Run:  python tests/benchmarks/tracker.py [--frames 40] [--repeat 3]
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import numpy as np

from hardware.calibration import scale_calibration
from hardware.render import RenderNoise, RobotAppearance, RobotRenderer
from hardware.tracker import Tracker, TrackerConfig

WIDTH, HEIGHT = 2448, 2048
MM_PER_PX = 0.2  # a 490 mm x 410 mm field of view


def frames(n: int) -> list[np.ndarray]:
    cal = scale_calibration(MM_PER_PX, (WIDTH, HEIGHT))
    renderer = RobotRenderer(cal, RobotAppearance(), RenderNoise(pixel_sigma=5.0,
                                                                blur_sigma_px=1.0))
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):  # a robot on an arc, ~3 mm per frame (fast for the real robot)
        t = 3.0 * k / 360.0
        pose = [60 + 360 * t, 200 + 80 * math.sin(3 * t), 0.5 * math.cos(3 * t)]
        out.append(renderer.render(pose, rng))
    return out


def fps(fn, images, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for img in images:
            fn(img)
        best = min(best, time.perf_counter() - t0)
    return len(images) / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    images = frames(args.frames)
    cal = scale_calibration(MM_PER_PX, (WIDTH, HEIGHT))
    cfg = TrackerConfig()
    lo_f, hi_f = np.array(cfg.front.lower, np.uint8), np.array(cfg.front.upper, np.uint8)
    lo_b, hi_b = np.array(cfg.back.lower, np.uint8), np.array(cfg.back.upper, np.uint8)

    def floor(img):
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        cv2.inRange(hsv, lo_f, hi_f)
        cv2.inRange(hsv, lo_b, hi_b)

    full = Tracker(cal, TrackerConfig(roi_margin_mm=0, coarse_factor=1))
    cold = Tracker(cal)
    roi = Tracker(cal)

    def cold_search(img):  # no previous pose: coarse search + full-resolution window
        cold.reset()
        return cold.track(img)

    for tracker in (full, roi):
        assert all(tracker.track(i).quality for i in images), "tracking failed"
    roi.reset()
    searches = [roi.track(i).search for i in images]
    assert searches.count("roi") == len(images) - 1, searches
    assert all(cold_search(i).quality for i in images)
    f_floor = fps(floor, images, args.repeat)
    f_full = fps(full.track, images, args.repeat)
    f_cold = fps(cold_search, images, args.repeat)
    f_roi = fps(roi.track, images, args.repeat)
    print(f"{WIDTH}x{HEIGHT}, {len(images)} frames, best of {args.repeat}, "
          f"OpenCV threads {cv2.getNumThreads()}")
    print(f"floor (cvtColor + inRange): {f_floor:8.1f} fps")
    print(f"tracker, full frame       : {f_full:8.1f} fps  ({f_full / f_floor:.2f} x floor)")
    print(f"tracker, cold (coarse+win): {f_cold:8.1f} fps  ({f_cold / f_floor:.2f} x floor)")
    print(f"tracker, ROI              : {f_roi:8.1f} fps  ({f_roi / f_floor:.2f} x floor)")
    for name, rate in (("full frame", f_full), ("cold search", f_cold), ("ROI", f_roi)):
        print(f"  {name:<11} {'meets' if rate >= 15 else 'MISSES'} the paper's 15 fps")


if __name__ == "__main__":
    main()
