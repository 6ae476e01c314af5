"""Tracker accuracy on synthetic frames with noise: position and heading errors.

The truth is the pose each frame was rendered at; the tracker sees only the image.
Prints mean, 99th percentile and worst errors for a few imaging conditions.

Run:  python tests/benchmarks/tracker_accuracy.py [--frames 1000] [--seed 0]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from hardware.calibration import scale_calibration
from hardware.render import RenderNoise, RobotRenderer
from hardware.tracker import Tracker

CONDITIONS = {
    "clean": RenderNoise(pixel_sigma=0.0, gain_jitter=0.0),
    "noise 6, blur 1 px": RenderNoise(pixel_sigma=6.0, gain_jitter=0.1, blur_sigma_px=1.0),
    "noise 12, blur 2 px": RenderNoise(pixel_sigma=12.0, gain_jitter=0.2, blur_sigma_px=2.0),
}


def run(noise: RenderNoise, frames: int, seed: int, mm_per_px: float):
    size = (640, 512)
    cal = scale_calibration(mm_per_px, size)
    w, h = size[0] * mm_per_px, size[1] * mm_per_px
    renderer, tracker = RobotRenderer(cal, noise=noise), Tracker(cal)
    rng = np.random.default_rng(seed)
    pose = np.array([w / 2, h / 2, 0.0])
    pos, head, good = [], [], 0
    for _ in range(frames):  # a random walk, so that ROI tracking is exercised
        pose = pose + rng.normal(0, [1.0, 1.0, 0.05])
        pose[:2] = np.clip(pose[:2], [25, 25], [w - 25, h - 25])
        det = tracker.track(renderer.render(pose, rng))
        if det.quality:
            good += 1
            pos.append(math.dist(det.pose_mm[:2], pose[:2]))
            head.append(abs((det.pose_mm[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi))
    return good, np.array(pos), np.degrees(np.array(head))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--mm-per-px", type=float, default=0.5)
    args = parser.parse_args()
    print(f"{args.frames} frames per condition, {args.mm_per_px} mm/px, feet 24 mm apart, "
          f"radius 5 mm")
    print(f"{'condition':<22}{'found':>7}{'pos mean':>10}{'p99':>8}{'worst':>8} mm"
          f"{'head mean':>11}{'p99':>7}{'worst':>7} deg")
    for name, noise in CONDITIONS.items():
        good, pos, head = run(noise, args.frames, args.seed, args.mm_per_px)
        print(f"{name:<22}{good:>7}{pos.mean():>10.3f}{np.percentile(pos, 99):>8.3f}"
              f"{pos.max():>8.3f}   {head.mean():>11.3f}{np.percentile(head, 99):>7.3f}"
              f"{head.max():>7.3f}")


if __name__ == "__main__":
    main()
