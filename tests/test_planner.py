"""Properties of the closed-form planner (hybrid.planner)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hybrid.fast_path import shortest_prescribed_length
from hybrid.geometry import TWO_PI, Pose, planning_frame, wrap_pi
from hybrid.modes import PAPER_MODES
from hybrid.planner import Path, Segment, paper_rule_word, plan
from hybrid.words import (
    FREE_WORDS,
    PRESCRIBED_WORDS,
    SRS_WORDS,
    TIE_TOLERANCE,
    free_word_lengths,
    parse_word,
    prescribed_word_lengths,
    straight_arc_straight,
)

coord = st.floats(-50.0, 50.0, allow_nan=False)
angle = st.floats(-20.0, 20.0, allow_nan=False)
radius = st.floats(0.05, 10.0, allow_nan=False)


def _pose_error(path: Path, gx: float, gy: float, gphi: float | None) -> tuple[float, float]:
    end = path.end_pose()
    d = math.hypot(gx - path.start.x, gy - path.start.y) / path.rmin
    position = math.hypot(end.x - gx, end.y - gy) / path.rmin / max(1.0, d)
    heading = 0.0 if gphi is None else abs(float(wrap_pi(end.theta - gphi)))
    return position, heading


def _sampled_arc_length(path: Path, step: float) -> float:
    xy = path.sample(step)[:, :2]
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


@settings(max_examples=3000, deadline=None)
@given(coord, coord, angle, coord, coord, angle, radius, st.sampled_from(PRESCRIBED_WORDS))
def test_prescribed_words_end_on_goal_pose(x, y, th, gx, gy, phi, rmin, word):
    try:
        path = plan(Pose(x, y, th), gx, gy, phi, rmin=rmin, word=word)
    except ValueError as exc:  # one S±RS± word fits a query; RS±R always do
        assert word in SRS_WORDS and "cannot reach" in str(exc)
        return
    position, heading = _pose_error(path, gx, gy, phi)
    # rounding grows with the path: a nearly parallel S±RS± can be 1e7 R_min long
    scale = max(1.0, path.length / rmin)
    assert position <= 1e-9 * scale
    assert heading <= 1e-9 * scale


@settings(max_examples=3000, deadline=None)
@given(coord, coord, angle, coord, coord, radius, st.sampled_from(FREE_WORDS))
def test_free_words_end_on_goal_position_when_feasible(x, y, th, gx, gy, rmin, word):
    try:
        path = plan(Pose(x, y, th), gx, gy, None, rmin=rmin, word=word)
    except ValueError as exc:
        assert "cannot reach" in str(exc)
        return
    position, _ = _pose_error(path, gx, gy, None)
    assert position <= 1e-9


@settings(max_examples=1500, deadline=None)
@given(coord, coord, angle, coord, coord, st.one_of(st.none(), angle), radius)
def test_length_bounds_and_consistency(x, y, th, gx, gy, phi, rmin):
    path = plan(Pose(x, y, th), gx, gy, phi, rmin=rmin)
    distance = math.hypot(gx - x, gy - y)
    # The same tolerance as the end-pose property: 1e-9 max(1, d) in R_min units.
    assert path.length >= distance - 1e-9 * max(rmin, distance)
    assert path.length == pytest.approx(sum(s.length for s in path.segments), abs=1e-12)
    # The polyline through samples is a chord approximation: it is never longer than
    # the path and converges to it as the step shrinks (error ~ L step^2 / (24 R^2)).
    step = rmin / 200.0
    sampled = _sampled_arc_length(path, step)
    assert sampled <= path.length * (1 + 1e-12) + 1e-12
    assert sampled == pytest.approx(path.length, rel=1e-4, abs=1e-9)


@settings(max_examples=500, deadline=None)
@given(coord, coord, angle, coord, coord, angle, radius)
def test_shortest_is_minimum_of_words(x, y, th, gx, gy, phi, rmin):
    best = plan(Pose(x, y, th), gx, gy, phi, rmin=rmin)
    paper = plan(Pose(x, y, th), gx, gy, phi, rmin=rmin, family="paper")
    assert paper.word in ("RS+R", "RS-R") and best.length <= paper.length * (1 + 1e-12)
    for word in _fitting(PRESCRIBED_WORDS, x, y, th, gx, gy, phi, rmin):
        other = plan(Pose(x, y, th), gx, gy, phi, rmin=rmin, word=word)
        assert best.length <= other.length + 1e-9 * max(1.0, other.length)


def _fitting(words, x, y, th, gx, gy, phi, rmin) -> list[str]:
    """The words that reach the goal: every RS±R, one (or at a zero straight two) S±RS±
    unless the heading lines are parallel."""
    frame = planning_frame(Pose(x, y, th), gx, gy, phi, rmin)
    batch = prescribed_word_lengths(frame.alpha, frame.beta, frame.d)
    fits = [w for w in words if bool(batch[w].feasible)]
    srs = [w for w in fits if w in SRS_WORDS]
    s1, _, s2 = (float(v) for v in straight_arc_straight(frame.alpha, frame.beta, frame.d))
    # one S±RS± word; two when a straight is zero (it fits either sign), four when both
    expected = 0 if math.isnan(s1) else 2 ** ((abs(s1) < 1e-12) + (abs(s2) < 1e-12))
    assert {"RS+R", "RS-R"} <= set(fits) and len(srs) == expected
    return fits


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(angle, angle, st.floats(0.0, 60.0)), min_size=1, max_size=40),
)
# Found by the explore profile: d = 1e-9, where an S±RS± optimum sits at the pole φ → 0
# that the search leaves out; its two searches differ by 3e-11 there (1e-12 rad on φ
# times the steep slope next to the pole).
@example([(0.0, 0.0, 0.0)] * 8 + [(9.75, 0.0, 1e-9)])
def test_batch_agrees_with_scalar(queries):
    alpha, beta, d = (np.array(c) for c in zip(*queries, strict=True))
    batch = prescribed_word_lengths(alpha, beta, d)
    free = free_word_lengths(alpha, d)
    fast = shortest_prescribed_length(alpha, beta, d, chunk=7)
    for k, (a, b, dd) in enumerate(queries):
        for word, result in prescribed_word_lengths(a, b, dd).items():
            np.testing.assert_allclose(batch[word].segments[k], result.segments, atol=1e-12)
        for word, result in free_word_lengths(a, dd).items():
            # S±RS± searched in floats for one query, in arrays for many: they agree to the
            # planner's tie tolerance (1e-9 R_min: below it two lengths count as equal)
            np.testing.assert_allclose(free[word].length[k], result.length, rtol=1e-9,
                                       atol=TIE_TOLERANCE)
        shortest = min(float(batch[w].length[k]) for w in PRESCRIBED_WORDS)
        assert fast[k] == pytest.approx(shortest, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(coord, coord, angle, coord, coord, angle, radius)
def test_path_segments_match_batch_api(x, y, th, gx, gy, phi, rmin):
    frame = planning_frame(Pose(x, y, th), gx, gy, phi, rmin)
    batch = prescribed_word_lengths(frame.alpha, frame.beta, frame.d)
    for word in _fitting(PRESCRIBED_WORDS, x, y, th, gx, gy, phi, rmin):
        path = plan(Pose(x, y, th), gx, gy, phi, rmin=rmin, word=word)
        lengths = [s.length / rmin for s in path.segments]
        np.testing.assert_allclose(lengths, batch[word].segments, atol=1e-12)


def test_rs_words_differ_by_multiples_of_two_pi():
    rng = np.random.default_rng(1)
    a, b = rng.uniform(0, TWO_PI, (2, 10_000))
    d = rng.uniform(0, 30, 10_000)
    w = prescribed_word_lengths(a, b, d)
    diff = (w["RS-R"].length - w["RS+R"].length) / TWO_PI
    np.testing.assert_allclose(diff, np.round(diff), atol=1e-9)
    assert set(np.round(diff).astype(int)) <= {-1, 0, 1}


def test_durations_use_each_modes_speed():
    path = plan(Pose(0, 0, 0.3), 7.0, -2.0, 1.0, rmin=2.0, word="RS-R")
    for seg in path.segments:
        assert seg.duration == pytest.approx(seg.length / 2.0 / seg.mode.speed)
    assert path.duration == pytest.approx(sum(s.duration for s in path.segments))


def test_ties_go_to_the_faster_word():
    # (alpha, beta, d) = (pi/6, pi/4, 10), a case of the paper's Fig. 3(c): both words
    # have the same length; RS-R drives its straight backwards at 0.41 > 0.37.
    start, gx, phi = Pose(0.0, 0.0, math.pi / 6), 10.0, math.pi / 4
    paths = {w: plan(start, gx, 0.0, phi, word=w) for w in ("RS+R", "RS-R")}
    assert paths["RS+R"].length == pytest.approx(paths["RS-R"].length, abs=1e-9)
    assert paths["RS-R"].duration < paths["RS+R"].duration
    assert plan(start, gx, 0.0, phi).word == "RS-R"


def test_time_sampling_includes_end_and_is_monotone():
    path = plan(Pose(0, 0, 2.0), 4.0, 3.0, -1.0)
    poses = path.sample(0.5, by="time")
    np.testing.assert_allclose(poses[-1], path.end_pose().as_array())
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert np.all(steps <= 0.5 * max(m.speed for m in PAPER_MODES) + 1e-9)


# ------------------------------------------------------------------ edge cases


def test_goal_equal_to_start_has_zero_length():
    path = plan(Pose(1.0, 2.0, 0.7), 1.0, 2.0, 0.7)
    assert path.length == 0.0
    assert path.end_pose().as_array() == pytest.approx([1.0, 2.0, 0.7])


@pytest.mark.parametrize("phi", [0.25, 1.0 + 1e-13, 4.0, -2.0])
def test_d_zero_with_other_heading_turns_in_place_and_returns(phi):
    # Turning moves the robot, so a change of heading on the spot needs a real path.
    path = plan(Pose(0.0, 0.0, 1.0), 0.0, 0.0, phi)
    assert _pose_error(path, 0.0, 0.0, phi) == pytest.approx((0.0, 0.0), abs=1e-9)


@pytest.mark.parametrize("word", ["RS+R", "RS-R", "S+RS+"])
def test_goal_on_start_circle_with_tangent_heading_is_one_arc(word):
    # alpha = 30 deg, beta = 330 deg, d = 1: the goal circle is the start circle, so
    # the words degenerate to a single 60 deg arc, without a needless extra loop (the
    # S±RS± word with both straights zero is S+RS+; the other three do not fit).
    path = plan(Pose(0.0, 0.0, math.pi / 6), 1.0, 0.0, -math.pi / 6, word=word)
    assert path.length == pytest.approx(math.pi / 3, abs=1e-12)
    assert _pose_error(path, 1.0, 0.0, -math.pi / 6) == pytest.approx((0.0, 0.0), abs=1e-12)


def test_d_zero_free_heading_costs_nothing():
    path = plan(Pose(3.0, -1.0, 2.0), 3.0, -1.0, None)
    assert path.length == pytest.approx(0.0, abs=1e-12)


def test_goal_on_the_turning_circle_is_a_single_arc():
    # Start at origin heading +x: the right circle is centred at (0, -1).  A goal on it
    # a quarter-turn further on is reached by R alone (RS+ with a zero straight).
    path = plan(Pose(0.0, 0.0, 0.0), 1.0, -1.0, None, word="RS+")
    assert path.segments[1].length == pytest.approx(0.0, abs=1e-7)
    assert path.segments[0].length == pytest.approx(math.pi / 2, abs=1e-7)


def test_arc_that_rounds_to_two_pi_is_zero_not_a_full_loop():
    # The goal heading equals the heading after the first arc up to 1e-15 rad: the
    # last arc must come out 0, not 2π.
    start = Pose(0.0, 0.0, 0.0)
    ahead = plan(start, 5.0, 0.0, -1e-15, word="RS+R")
    assert ahead.length == pytest.approx(5.0, abs=1e-9)
    behind = plan(start, -5.0, 0.0, 2 * math.pi - 1e-15, word="RS-R")
    assert behind.length == pytest.approx(5.0, abs=1e-9)


@pytest.mark.parametrize("offset", [-4 * math.pi, -TWO_PI, 0.0, TWO_PI, 6 * math.pi])
def test_angles_outside_zero_two_pi_are_equivalent(offset):
    base = plan(Pose(0.0, 0.0, 0.4), 6.0, 2.0, 2.2)
    shifted = plan(Pose(0.0, 0.0, 0.4 + offset), 6.0, 2.0, 2.2 - offset)
    assert shifted.length == pytest.approx(base.length, abs=1e-9)
    assert shifted.word == base.word


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"goal_x": math.nan}, "goal_x"),
        ({"goal_y": math.inf}, "goal_y"),
        ({"goal_theta": -math.inf}, "goal_theta"),
        ({"rmin": 0.0}, "rmin"),
        ({"rmin": -2.0}, "rmin"),
        ({"rmin": math.nan}, "rmin"),
    ],
)
def test_bad_input_names_the_argument(kwargs, name):
    args = {"goal_x": 3.0, "goal_y": 1.0, "goal_theta": 0.0, "rmin": 1.0} | kwargs
    with pytest.raises(ValueError, match=name):
        plan(Pose(0, 0, 0), args["goal_x"], args["goal_y"], args["goal_theta"], rmin=args["rmin"])


def test_bad_pose_and_batch_inputs_name_the_argument():
    with pytest.raises(ValueError, match="theta"):
        Pose(0.0, 0.0, math.nan)
    with pytest.raises(ValueError, match="alpha"):
        prescribed_word_lengths([0.0, math.nan], 0.0, 1.0)
    with pytest.raises(ValueError, match="d must be >= 0"):
        free_word_lengths(0.0, -1.0)
    with pytest.raises(TypeError, match="start"):
        plan((0, 0, 0), 1.0, 1.0)  # type: ignore[arg-type]


def test_word_must_fit_heading_kind():
    with pytest.raises(ValueError, match="free"):
        plan(Pose(0, 0, 0), 3.0, 0.0, None, word="RS+R")
    with pytest.raises(ValueError, match="prescribed"):
        plan(Pose(0, 0, 0), 3.0, 0.0, 1.0, word="S+R")
    with pytest.raises(ValueError, match="word must be one of"):
        parse_word("LSL")


def test_goal_inside_turning_circle_rejects_rs_words():
    # Goal at (0.5, -0.5): inside the right circle centred at (0, -1).
    with pytest.raises(ValueError, match="inside the start turning circle"):
        plan(Pose(0, 0, 0), 0.5, -0.5, None, word="RS+")
    # but the best two-segment word still gets there
    path = plan(Pose(0, 0, 0), 0.5, -0.5, None)
    assert path.word in ("S+R", "S-R")


def test_paper_rule():
    assert paper_rule_word(0.0) == "RS+"
    assert paper_rule_word(math.pi - 1e-9) == "RS+"
    assert paper_rule_word(math.pi) == "RS-"
    assert paper_rule_word(-0.1) == "RS-"
    path = plan(Pose(0, 0, math.pi + 0.5), 10.0, 0.0, None, family="paper")
    assert path.word == "RS-"


def test_printed_eq10_sign_does_not_reach_the_goal():
    """Paper eq. (10) as printed (cos β - cos α, arctan) fails in our frame: a finding."""
    alpha, beta, d = 0.5, 2.0, 6.0
    sa, ca, sb, cb = math.sin(alpha), math.cos(alpha), math.sin(beta), math.cos(beta)
    printed = math.atan((cb - ca) / (d + sb - sa))
    t, q = (alpha - printed) % TWO_PI, (TWO_PI - beta + printed) % TWO_PI
    p = math.sqrt(2 + d * d - 2 * math.cos(alpha - beta) + 2 * d * (sb - sa))
    modes = (PAPER_MODES.right, PAPER_MODES.forward, PAPER_MODES.right)
    segments = tuple(Segment(m, n, m.duration(n)) for m, n in zip(modes, (t, p, q), strict=True))
    path = Path("RS+R", Pose(0, 0, alpha), 1.0, segments)
    position, _ = _pose_error(path, d, 0.0, beta)
    assert position > 0.1
    ours = plan(Pose(0, 0, alpha), d, 0.0, beta, word="RS+R")
    assert _pose_error(ours, d, 0.0, beta)[0] < 1e-12


def test_rotation_and_translation_invariance():
    rng = np.random.default_rng(7)
    for _ in range(200):
        x, y, th, gx, gy, phi = rng.uniform(-10, 10, 6)
        rot, tx, ty = rng.uniform(-math.pi, math.pi), *rng.uniform(-5, 5, 2)
        c, s = math.cos(rot), math.sin(rot)
        base = plan(Pose(x, y, th), gx, gy, phi)
        moved = plan(Pose(c * x - s * y + tx, s * x + c * y + ty, th + rot),
                     c * gx - s * gy + tx, s * gx + c * gy + ty, phi + rot)
        assert moved.length == pytest.approx(base.length, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("beta", [0.3, 0.3 + 1e-15, 0.3 - 1e-15, 0.3 + math.pi,
                                  0.3 + math.pi - 1e-12])
def test_srs_refuses_parallel_heading_lines_and_arcs_that_round_to_zero(beta):
    # Parallel start and goal heading lines (the arc would be 0, π or round to 2π) have
    # no S±RS± path of their own: every word says so, and the planner takes RS±R.
    for word in SRS_WORDS:
        with pytest.raises(ValueError, match="heading lines are parallel"):
            plan(Pose(0.0, 0.0, 0.3), 4.0, 1.0, beta, word=word)
    assert plan(Pose(0.0, 0.0, 0.3), 4.0, 1.0, beta).word in ("RS+R", "RS-R")


@pytest.mark.parametrize("beta", [1.0, -1.0, 2.5])
def test_srs_with_the_goal_on_the_start(beta):
    # d = 0: the straights undo the arc's displacement; exactly one S±RS± word fits
    # (or two where a straight is zero), and each ends on the start point with heading β.
    fitting = [w for w in _fitting(PRESCRIBED_WORDS, 0.0, 0.0, 0.0, 0.0, 0.0, beta, 1.0)
               if w in SRS_WORDS]
    assert 1 <= len(fitting) <= 2
    for word in fitting:
        path = plan(Pose(0.0, 0.0, 0.0), 0.0, 0.0, beta, word=word)
        assert _pose_error(path, 0.0, 0.0, beta) == pytest.approx((0.0, 0.0), abs=1e-12)
