"""Tests of hardware.tracker: segmentation, pose, ROI tracking, quality, accuracy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hardware.calibration import scale_calibration
from hardware.render import RenderNoise, RobotAppearance, RobotRenderer, foot_positions
from hardware.tracker import HSVRange, Tracker, TrackerConfig

CAL = scale_calibration(0.5, (640, 512))
SMALL = scale_calibration(0.5, (320, 256))  # same scale, a quarter of the pixels


def _heading_error(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def _accuracy(n: int, seed: int, noise: RenderNoise, moving: bool, cal=SMALL):
    renderer = RobotRenderer(cal, noise=noise)
    tracker = Tracker(cal)
    w, h = cal.image_size[0] * 0.5, cal.image_size[1] * 0.5  # field of view, mm
    rng = np.random.default_rng(seed)
    pos_err, head_err, good = [], [], 0
    pose = np.array([w / 2, h / 2, 0.0])
    for _ in range(n):
        if moving:  # a random walk: exercises ROI tracking
            pose = pose + rng.normal(0, [1.5, 1.5, 0.05])
            pose[:2] = np.clip(pose[:2], [30, 30], [w - 30, h - 30])
        else:
            pose = np.array([rng.uniform(20, w - 20), rng.uniform(20, h - 20),
                             rng.uniform(-math.pi, math.pi)])
        det = tracker.track(renderer.render(pose, rng))
        if det.quality:
            good += 1
            pos_err.append(math.dist(det.pose_mm[:2], pose[:2]))
            head_err.append(_heading_error(det.pose_mm[2], pose[2]))
    return good, np.array(pos_err), np.array(head_err)


def test_accuracy_over_1000_noisy_frames():
    # Independent truth: the pose that was rendered.  0.5 mm/px, 6 grey-level noise,
    # 1 px blur, random lighting gain.
    noise = RenderNoise(pixel_sigma=6.0, gain_jitter=0.1, blur_sigma_px=1.0)
    good, pos, head = _accuracy(1000, seed=11, noise=noise, moving=False)
    assert good == 1000
    assert pos.mean() < 0.1 and pos.max() < 0.5           # mm (pixel = 0.5 mm)
    assert np.degrees(head.mean()) < 0.5 and np.degrees(head.max()) < 2.0


def test_roi_tracking_matches_full_frame():
    noise = RenderNoise(pixel_sigma=4.0)
    renderer = RobotRenderer(CAL, noise=noise)
    roi, full = Tracker(CAL), Tracker(CAL, TrackerConfig(roi_margin_mm=0, coarse_factor=1))
    rng = np.random.default_rng(2)
    pose = np.array([100.0, 100.0, 0.3])
    used = 0
    for _ in range(60):
        pose = pose + np.array([1.0, 0.5, -0.02])
        img = renderer.render(pose, rng)
        a, b = roi.track(img), full.track(img)
        assert a.quality and b.quality
        used += a.search == "roi"
        assert b.search == "full"
        np.testing.assert_allclose(a.pose_mm, b.pose_mm, atol=1e-9)
    assert used == 59  # every frame after the first


def test_roi_falls_back_to_full_frame_after_a_jump():
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=0))
    tracker = Tracker(CAL)
    assert tracker.track(renderer.render([60.0, 60.0, 0.0], 0)).quality
    det = tracker.track(renderer.render([250.0, 200.0, 1.0], 0))
    assert det.quality and det.search == "coarse"
    assert det.pose_mm == pytest.approx([250.0, 200.0, 1.0], abs=0.2)


def test_tiny_feet_fall_back_to_full_resolution_search():
    # feet of 1.5 px radius vanish in the 4x downscaled copy: the whole frame is searched
    tiny = RobotRenderer(CAL, appearance=RobotAppearance(foot_spacing_mm=24, foot_radius_mm=0.9),
                         noise=RenderNoise(pixel_sigma=0))
    det = Tracker(CAL, TrackerConfig(min_area_px=4, kernel_px=1)).track(
        tiny.render([100.0, 100.0, 0.0], 0))
    assert det.quality and det.search == "full"
    assert det.pose_mm == pytest.approx([100.0, 100.0, 0.0], abs=0.3)


def test_heading_points_from_back_to_front_in_world_frame():
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=0))
    for theta in np.linspace(-math.pi, math.pi, 13)[:-1]:
        det = Tracker(CAL).track(renderer.render([160.0, 128.0, theta], 0))
        assert _heading_error(det.pose_mm[2], theta) < math.radians(1)


def test_occlusion_and_implausible_distance_flag_quality():
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=2))
    tracker = Tracker(CAL)
    for hidden in ("front", "back", "both"):
        det = tracker.track(renderer.render([160.0, 128.0, 0.0], 1, occlusion=hidden))
        assert not det.quality and det.pose_mm is None
    wide = RobotRenderer(CAL, appearance=RobotAppearance(foot_spacing_mm=60.0),
                         noise=RenderNoise(pixel_sigma=2))
    det = tracker.track(wide.render([160.0, 128.0, 0.0], 1))
    assert not det.quality and det.foot_distance_mm == pytest.approx(60.0, abs=0.5)


def test_red_hue_wraps_through_zero():
    import cv2

    red = HSVRange((170, 100, 100), (10, 255, 255))
    hues = np.arange(180, dtype=np.uint8)
    hsv = np.stack([hues, np.full(180, 200, np.uint8), np.full(180, 200, np.uint8)], -1)
    mask = red.mask(hsv[None]).ravel() > 0
    expected = (hues >= 170) | (hues <= 10)
    assert np.array_equal(mask, expected)
    assert red.wraps and not HSVRange((0, 0, 0), (10, 255, 255)).wraps
    del cv2


def test_bad_config_and_input_refused():
    with pytest.raises(ValueError):
        HSVRange((200, 0, 0), (10, 255, 255))
    with pytest.raises(TypeError):
        HSVRange((1.5, 0, 0), (10, 255, 255))  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        TrackerConfig(foot_distance_mm=(30.0, 10.0))
    with pytest.raises(TypeError):
        Tracker(CAL).track(np.zeros((10, 10), np.uint8))


def test_truth_geometry_is_independent_of_tracker():
    front, back = foot_positions(np.array([0.0, 0.0, math.pi / 2]), 20.0)
    assert front == pytest.approx([0.0, 10.0]) and back == pytest.approx([0.0, -10.0])


@pytest.mark.slow
def test_accuracy_moving_robot_with_roi():
    good, pos, head = _accuracy(2000, seed=5, noise=RenderNoise(pixel_sigma=8.0,
                                                              blur_sigma_px=1.5), moving=True,
                                cal=CAL)
    assert good == 2000 and pos.max() < 0.5 and np.degrees(head.max()) < 2.0


def test_foot_cut_by_the_image_border_is_not_trusted():
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=0))
    # the front foot's centre sits 1 mm inside the right image edge (320 mm)
    det = Tracker(CAL).track(renderer.render([307.0, 128.0, 0.0], 0))
    assert not det.quality and det.pose_mm is None
    assert Tracker(CAL).track(renderer.render([290.0, 128.0, 0.0], 0)).quality
