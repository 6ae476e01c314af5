"""Tests of hardware.tracker and hardware.foot_pairing: segmentation, pose, ROI tracking,
pair choice, quality, accuracy."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hardware.calibration import scale_calibration
from hardware.foot_pairing import Prediction, choose_pair
from hardware.render import RenderNoise, RobotAppearance, RobotRenderer, foot_positions
from hardware.tracker import RED, HSVRange, Tracker, TrackerConfig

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
        else:  # independent poses: a jump no robot makes, so each frame is an acquisition
            pose = np.array([rng.uniform(20, w - 20), rng.uniform(20, h - 20),
                             rng.uniform(-math.pi, math.pi)])
            tracker.reset()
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


def test_red_hue_wraps_through_zero():
    red = HSVRange((170, 100, 100), (10, 255, 255))
    hues = np.arange(180, dtype=np.uint8)
    hsv = np.stack([hues, np.full(180, 200, np.uint8), np.full(180, 200, np.uint8)], -1)
    mask = red.mask(hsv[None]).ravel() > 0
    expected = (hues >= 170) | (hues <= 10)
    assert np.array_equal(mask, expected)
    assert red.wraps and not HSVRange((0, 0, 0), (10, 255, 255)).wraps


def test_bad_config_and_input_refused():
    with pytest.raises(ValueError):
        HSVRange((200, 0, 0), (10, 255, 255))
    with pytest.raises(TypeError):
        HSVRange((1.5, 0, 0), (10, 255, 255))  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        TrackerConfig(foot_distance_mm=(30.0, 10.0))
    with pytest.raises(TypeError):
        Tracker(CAL).track(np.zeros((10, 10), np.uint8))
    for bad in ({"max_candidates": 0}, {"max_area_ratio": 0.5}, {"max_area_ratio": True},
                {"ambiguity_margin_mm": -1.0}, {"max_step_mm": 0.0}, {"prediction_frames": -1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            TrackerConfig(**bad)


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


# --- distractors, pairing, re-acquisition (finding 4) and the red hue window (finding 9) ---

RED_BGR = RobotAppearance().front_bgr


def _pairs_sequence(renderer, poses, distractors, tracker, first_clean=False,
                    occluded=((), None)):
    """Track a sequence; return the detections.  ``first_clean``: frame 0 without
    the distractors (the robot is acquired before the object is put down);
    ``occluded``: (frame indices, which feet) hidden."""
    rng = np.random.default_rng(3)
    out = []
    for k, pose in enumerate(poses):
        img = renderer.render(pose, rng, occlusion=occluded[1] if k in occluded[0] else None,
                              distractors=[] if first_clean and k == 0 else distractors)
        out.append(tracker.track(img))
    return out


@pytest.mark.parametrize("where", ["behind", "beside"])
def test_larger_red_disc_at_foot_distance_never_gives_a_wrong_heading(where):
    # A red disc larger than a foot whose distance from the back foot is plausible for
    # most of a 65-frame moving sequence (finding 4: taken as the front foot, heading
    # off by 147-179 degrees).  The tracker must keep the real pair, or say it cannot.
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=4.0))
    if where == "behind":  # 15 mm behind the back foot, then 15.5, 16, ... 47 mm
        poses = [np.array([100.0 + 0.5 * k, 128.0, 0.002 * k]) for k in range(65)]
        disc = (73.0, 128.0, 6.5, RED_BGR)
    else:  # 20 mm to the left of the back foot's path
        poses = [np.array([80.0 + 1.0 * k, 128.0, 0.0]) for k in range(65)]
        disc = (98.0, 148.0, 6.5, RED_BGR)
    back = np.array([foot_positions(p, 24.0)[1] for p in poses])
    spacing = np.hypot(back[:, 0] - disc[0], back[:, 1] - disc[1])
    assert np.sum((spacing >= 16) & (spacing <= 32)) >= 30  # the trap is really set
    dets = _pairs_sequence(renderer, poses, [disc], Tracker(CAL))
    for det, pose in zip(dets, poses, strict=True):
        if det.quality:
            assert math.degrees(_heading_error(det.pose_mm[2], pose[2])) < 3.0
            assert math.dist(det.pose_mm[:2], pose[:2]) < 1.0
    assert sum(d.quality for d in dets) >= 60  # and it does keep tracking


@pytest.mark.parametrize("place", [(40.0, 40.0), (280.0, 40.0), (40.0, 216.0),
                                   (280.0, 216.0), (160.0, 40.0), (200.0, 128.0)])
def test_larger_red_object_anywhere_does_not_stop_acquisition(place):
    # a red disc three times the foot's radius, away from the robot ((200, 128) is 28 mm
    # from the front foot but 52 mm from the back one): a fresh tracker finds the robot
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=4.0))
    pose = np.array([160.0, 128.0, 0.0])
    det = Tracker(CAL).track(renderer.render(pose, 1, distractors=[(*place, 15.0, RED_BGR)]))
    assert det.quality and det.reason == "ok"
    assert det.pose_mm == pytest.approx(pose, abs=0.3)
    assert det.search == "coarse"  # found by the downscaled search, not the slow full one


@pytest.mark.parametrize("hidden", ["both", "front"])
def test_robot_found_again_after_an_occlusion_with_a_distractor_in_view(hidden):
    # tracked with a bigger red object in view (put down after the first frame), the feet
    # are hidden for frames 10-12; the robot must be found again within two frames
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=4.0))
    poses = [np.array([80.0 + k, 100.0 + 0.3 * k, 0.2]) for k in range(30)]
    dets = _pairs_sequence(renderer, poses, [(250.0, 200.0, 12.0, RED_BGR)], Tracker(CAL),
                           first_clean=True, occluded=((10, 11, 12), hidden))
    assert all(d.quality for d in dets[:10])
    assert not any(d.quality for d in dets[10:13])
    found = [k for k in range(13, 30) if dets[k].quality]
    assert found and found[0] <= 14
    assert dets[found[0]].search in ("coarse", "full")
    for k in range(found[0], 30):
        assert dets[k].quality
        assert dets[k].pose_mm == pytest.approx(poses[k], abs=0.5)


def test_two_equally_plausible_front_feet_without_prediction_are_ambiguous():
    # a second front marker mirrored through the back foot: same spacing, same size
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=2.0))
    pose = np.array([160.0, 128.0, 0.0])  # back foot at (148, 128)
    mirror = [(124.0, 128.0, 5.0, RED_BGR)]
    det = Tracker(CAL).track(renderer.render(pose, 0, distractors=mirror))
    assert not det.quality and det.reason == "ambiguous" and det.pairs == 2
    # with a prediction (the robot tracked before the marker appeared) it is resolved;
    # whole-frame search: the ROI and the coarse window would leave the mirrored marker out
    tracker = Tracker(CAL, TrackerConfig(roi_margin_mm=0, coarse_factor=1))
    assert tracker.track(renderer.render(pose, 0)).quality
    moved = pose + np.array([0.5, 0.0, 0.0])
    det = tracker.track(renderer.render(moved, 1, distractors=mirror))
    assert det.quality and det.reason == "ok" and det.pairs == 2
    assert det.pose_mm == pytest.approx(moved, abs=0.3)


def test_occlusion_and_implausible_distance_flag_quality_with_reasons_and_to_dict():
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=2))
    pose = [160.0, 128.0, 0.0]
    for hidden, reason in (("front", "missing_front"), ("back", "missing_back"),
                           ("both", "missing_both")):
        det = Tracker(CAL).track(renderer.render(pose, 1, occlusion=hidden))
        assert not det.quality and det.pose_mm is None
        assert det.reason == reason and det.pairs == 0
    wide = RobotRenderer(CAL, appearance=RobotAppearance(foot_spacing_mm=60.0),
                         noise=RenderNoise(pixel_sigma=2))
    det = Tracker(CAL).track(wide.render(pose, 1))
    assert not det.quality and det.reason == "no_pair_in_range" and det.pairs == 0
    assert det.foot_distance_mm == pytest.approx(60.0, abs=0.5)
    det = Tracker(CAL).track(renderer.render(pose, 1))
    assert det.quality and det.reason == "ok" and det.pairs == 1
    d = det.to_dict()
    assert set(d) == {f.name for f in dataclasses.fields(det)}
    assert d["reason"] == "ok" and d["pairs"] == 1


def _marker_bgr(hue: int) -> tuple[int, int, int]:
    import cv2

    bgr = cv2.cvtColor(np.uint8([[[hue, 255, 210]]]), cv2.COLOR_HSV2BGR)[0, 0]
    assert cv2.cvtColor(bgr[None, None], cv2.COLOR_BGR2HSV)[0, 0, 0] == hue
    return tuple(int(c) for c in bgr)


@pytest.mark.parametrize("hue", [0, 5, 11, 164, 168, 175])
def test_saturated_red_marker_detected_across_the_red_hues(hue):
    app = RobotAppearance(front_bgr=_marker_bgr(hue))
    renderer = RobotRenderer(CAL, appearance=app, noise=RenderNoise(pixel_sigma=3.0))
    for k, theta in enumerate((0.0, 2.0, -1.0)):
        pose = np.array([160.0, 128.0, theta])
        det = Tracker(CAL).track(renderer.render(pose, k))
        assert det.quality and det.pose_mm == pytest.approx(pose, abs=0.3)


@pytest.mark.parametrize("hue", [25, 150])
def test_orange_and_magenta_markers_are_not_red(hue):
    app = RobotAppearance(front_bgr=_marker_bgr(hue))
    renderer = RobotRenderer(CAL, appearance=app, noise=RenderNoise(pixel_sigma=3.0))
    det = Tracker(CAL).track(renderer.render([160.0, 128.0, 0.0], 0))
    assert not det.quality and det.front_px is None


def test_default_red_window_bounds():
    hues = np.arange(180, dtype=np.uint8)
    hsv = np.stack([hues, np.full(180, 255, np.uint8), np.full(180, 210, np.uint8)], -1)
    red = RED.mask(hsv[None]).ravel() > 0
    assert red[(hues <= 11) | (hues >= 164)].all()       # every red marker hue
    assert not red[(hues >= 20) & (hues <= 155)].any()   # no orange, yellow, magenta


def test_hidden_front_foot_is_not_replaced_by_a_red_object_near_it():
    # tracked, then a red disc is put down 12 mm from the front foot (at a plausible
    # distance from the back foot) and the front foot is hidden: one foot where
    # predicted, the other jumped -- not the robot
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=3.0))
    pose = np.array([160.0, 128.0, 0.0])  # feet at (172, 128) and (148, 128)
    disc = [(170.0, 140.0, 5.0, RED_BGR)]
    tracker = Tracker(CAL)
    assert tracker.track(renderer.render(pose, 0)).quality
    det = tracker.track(renderer.render(pose, 1, occlusion="front", distractors=disc))
    assert not det.quality and det.reason == "foot_jump"
    det = tracker.track(renderer.render(pose, 2, distractors=disc))
    assert det.quality and det.pose_mm == pytest.approx(pose, abs=0.3)


def test_foot_merged_with_a_touching_red_object_is_not_trusted():
    # a red disc touching the front foot: one red blob of about three feet's area
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=2.0))
    det = Tracker(CAL).track(renderer.render([160.0, 128.0, 0.0], 0,
                                             distractors=[(183.0, 128.0, 7.0, RED_BGR)]))
    assert not det.quality and det.reason == "unequal_feet"


def _choose(fronts, backs, predicted=None, areas=None, **config):
    return choose_pair(np.array(fronts, float), np.array(backs, float),
                       TrackerConfig(**config), predicted, areas=areas)


def test_choose_pair_rules():
    back = [[0.0, 0.0]]
    # without a prediction: the distance nearest the nominal 24 mm, if clearly nearest
    assert _choose([[30.0, 0.0], [0.0, 24.5]], back) == (1, 0, "ok", 2)
    assert _choose([[24.0, 0.0], [-24.0, 0.0]], back).reason == "ambiguous"
    assert _choose([[22.0, 0.0], [0.0, 25.0]], back).reason == "ambiguous"  # 1 mm apart
    assert _choose([[40.0, 0.0], [0.0, 5.0]], back) == (0, 0, "no_pair_in_range", 0)
    # with one: the pair nearest the predicted feet, whatever its distance
    near = Prediction(np.array([0.0, 30.0]), np.array([0.0, 0.0]), 8.0)
    assert _choose([[24.0, 0.0], [0.0, 29.0]], back, near) == (1, 0, "ok", 2)
    # one foot where predicted, the other beyond the step radius: refused
    assert _choose([[24.0, 0.0]], back, near).reason == "foot_jump"
    # both feet far from the prediction: the robot was moved; chosen by distance
    far = Prediction(np.array([100.0, 100.0]), np.array([100.0, 76.0]), 8.0)
    assert _choose([[24.0, 0.0]], back, far) == (0, 0, "ok", 1)
    # areas: a blob three times the other's is not a foot of the pair
    areas = ([300.0, 110.0], [100.0])
    assert _choose([[24.0, 0.0], [0.0, 20.0]], back, areas=areas) == (1, 0, "ok", 1)
    assert _choose([[24.0, 0.0]], back, areas=(np.array([300.0]), np.array([100.0]))) \
        == (0, 0, "unequal_feet", 0)
    assert _choose([[24.0, 0.0]], back, areas=(np.array([300.0]), np.array([100.0])),
                   max_area_ratio=math.inf).reason == "ok"
