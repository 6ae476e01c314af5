"""The executor's pose and motion checks against trajectories of known truth."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.plausibility import FrameCheck, MotionCheck
from hybrid.controller import paper_controller

CTRL = paper_controller(layout="rsminus")
MODES = tuple(CTRL.modes.values())
R_MM = CTRL.rmin_mm
DT = CTRL.sample_time


def _check() -> MotionCheck:
    return MotionCheck(MODES, R_MM)


def _drive(check, codes, *, scale=1.0, noise=0.0, gust=None, turn_sign=1.0, seed=0):
    """Feed ``check`` the poses of a unicycle driven by ``codes`` (one per frame) with its
    speeds scaled by ``scale``; return the first refusal (or None) and its frame."""
    rng = np.random.default_rng(seed)
    pose = np.zeros(3)
    for k, code in enumerate(codes):
        seen = pose + rng.normal(0.0, noise, 3) * np.array([1.0, 1.0, 0.02])
        refusal = check.check(k * DT, seen)
        if refusal is not None:
            return refusal, k
        mode = MODES[code]
        check.command(mode)
        u1, u2 = mode.u1 * scale * R_MM, mode.u2 * scale * turn_sign
        pose = pose + DT * np.array([u1 * math.cos(pose[2]), u1 * math.sin(pose[2]), u2])
        if gust is not None and gust[0] <= k * DT < gust[0] + 1.0:  # spread over 1 s
            pose = pose + DT * np.asarray(gust[1:])
    return None, len(codes)


@settings(max_examples=40, deadline=None)
@given(codes=st.lists(st.tuples(st.integers(0, len(MODES) - 1), st.integers(5, 60)),
                      min_size=1, max_size=8),
       scale=st.floats(0.5, 1.5), seed=st.integers(0, 1000))
def test_a_robot_that_moves_as_its_modes_predict_is_never_refused(codes, scale, seed):
    # Any sequence of modes, held 1/3 s to 4 s each, speeds off by up to 50 %, with 1 mm
    # and 0.02 rad of tracking noise per frame.
    frames = [code for code, hold in codes for _ in range(hold)]
    refusal, _ = _drive(_check(), frames, scale=scale, noise=1.0, seed=seed)
    assert refusal is None


def test_a_gust_passes_but_a_robot_turning_the_wrong_way_is_refused():
    right = [list(CTRL.modes).index("R")] * int(12 / DT)
    # a gust of 2.2 rad and 36 mm within one second, against the clockwise turn
    refusal, _ = _drive(_check(), right, gust=(3.0, 0.0, 36.0, 2.2))
    assert refusal is None
    check = _check()
    refusal, k = _drive(check, right, turn_sign=-1.0)  # what a mirrored view shows
    assert refusal is not None and refusal.reason == "motion_implausible"
    assert "turned" in refusal.detail
    assert k * DT <= check.window_s + check.timeout_s + 2 * DT


def test_a_robot_that_stays_put_is_refused_after_the_timeout():
    check = _check()
    forward = [list(CTRL.modes).index("S+")] * int(10 / DT)
    refusal, k = _drive(check, forward, scale=0.0)
    assert refusal is not None and refusal.reason == "motion_implausible"
    assert check.window_s + check.timeout_s <= k * DT <= check.window_s + check.timeout_s + 0.2


def test_output_off_restarts_the_motion_window():
    check = _check()
    for k in range(int(10 / DT)):  # the robot does not move, but nothing is driven
        assert check.check(k * DT, np.zeros(3)) is None
        check.command(None)


def test_jumps_beyond_the_robots_reach_are_refused():
    check = _check()
    assert check.check(0.0, np.array([0.0, 0.0, 0.0])) is None
    check.command(None)
    reach = check.speed_factor * R_MM * max(abs(m.u1) for m in MODES) * DT + check.margin_mm
    assert check.check(DT, np.array([0.9 * reach, 0.0, 0.0])) is None
    check.command(None)
    refusal = check.check(2 * DT, np.array([0.9 * reach, 1.2 * reach, 0.0]))
    assert refusal is not None and refusal.reason == "pose_jump"
    # a heading flip (feet swapped) is a jump too
    check = _check()
    check.check(0.0, np.zeros(3))
    check.command(None)
    assert check.check(DT, np.array([0.0, 0.0, math.pi])).reason == "pose_jump"
    # after two seconds without a pose, the robot may be farther away
    check = _check()
    check.check(0.0, np.zeros(3))
    check.command(None)
    assert check.check(2.0, np.array([1.2 * reach, 0.0, 0.0])) is None


def test_frames_must_match_the_calibration_and_change():
    check = FrameCheck((4, 3), frozen_timeout_s=0.5)
    image = np.zeros((3, 4, 3), np.uint8)
    assert check.check(image, 0.0, 0) is None
    assert check.check(image, 0.5, 1) is None
    assert check.check(image, 0.6, 2).reason == "camera_frozen"
    assert check.check(np.zeros((3, 5, 3), np.uint8), 0.7, 3).reason == "frame_geometry"
    assert check.check(np.zeros((3, 4), np.uint8), 0.7, 3).reason == "frame_geometry"
    assert check.check(np.zeros((3, 4, 3), np.uint16), 0.7, 3).reason == "frame_geometry"
    moved = image.copy()
    moved[0, 0, 0] = 1
    assert check.check(moved, 0.8, 4) is None and check.check(moved, 1.2, 5) is None
