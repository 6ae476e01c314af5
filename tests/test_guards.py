"""Tests of hybrid.guards: deviation angle, layouts, partition check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid.guards import LAYOUTS, Bound, Cell, Guard, Layout, deviation_angle, layout_from_dict
from hybrid.partition import PartitionError, check_partition
from hybrid.schedules import PAPER_SCHEDULE, KnotSchedule, PowerSchedule

finite = st.floats(-50, 50, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)


# ------------------------------------------------------------------ deviation


def test_deviation_angle_cardinal_directions() -> None:
    pose = [0.0, 0.0, 0.0]  # heading +x, world frame y up
    assert deviation_angle(pose, [5.0, 0.0]) == pytest.approx(0.0)
    assert deviation_angle(pose, [0.0, -5.0]) == pytest.approx(math.pi / 2)   # right
    assert deviation_angle(pose, [0.0, 5.0]) == pytest.approx(-math.pi / 2)   # left
    assert deviation_angle(pose, [-5.0, 0.0]) == pytest.approx(math.pi)       # behind: +pi


@settings(max_examples=200, deadline=None)
@given(finite, finite, angle, finite, finite, angle, finite, finite)
def test_deviation_angle_is_invariant_under_rigid_motion(x, y, th, gx, gy, rot, tx, ty) -> None:
    if math.hypot(gx - x, gy - y) < 1e-3:
        return
    v = float(deviation_angle([x, y, th], [gx, gy]))
    c, s = math.cos(rot), math.sin(rot)
    moved = [c * x - s * y + tx, s * x + c * y + ty, th + rot]
    goal = [c * gx - s * gy + tx, s * gx + c * gy + ty]
    w = float(deviation_angle(moved, goal))
    assert -math.pi < v <= math.pi
    assert math.cos(v - w) == pytest.approx(1.0, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.05, math.pi - 0.05), st.floats(1.0, 20.0))
def test_right_turn_in_place_reduces_positive_deviation(v0, dist) -> None:
    # Goal at bearing 0, robot heading v0 (goal to its right); turning clockwise by
    # a small angle lowers v by exactly that angle.
    before = float(deviation_angle([0.0, 0.0, v0], [dist, 0.0]))
    after = float(deviation_angle([0.0, 0.0, v0 - 0.01], [dist, 0.0]))
    assert before == pytest.approx(v0)
    assert after == pytest.approx(before - 0.01)


def test_deviation_angle_vectorised_and_nan() -> None:
    poses = np.array([[0, 0, 0], [1, 1, math.pi], [np.nan, 0, 0]], dtype=float)
    v = deviation_angle(poses, [[5, 0], [1, 5], [1, 1]])
    assert v.shape == (3,)
    assert v[1] == pytest.approx(math.pi / 2)  # heading -x, goal at +y: to the right
    assert math.isnan(v[2])


# -------------------------------------------------------------------- layouts


def _paper_reference(v: float, vt: float) -> str:
    """Table III, written independently as an if/elif chain."""
    if v > vt:
        return "R"
    if v < -vt:
        return "S-"
    return "S+"


def _rsminus_reference(v: float, vt: float) -> str:
    front = abs(v)                       # angle between front and goal direction
    back = math.pi - abs(v)              # angle between back and goal direction
    if front <= vt:
        return "S+"
    if back <= vt:
        return "S-"
    return "R"


@settings(max_examples=300, deadline=None)
@given(st.floats(0, 2), st.floats(-math.pi, math.pi).filter(lambda x: x > -math.pi))
def test_layouts_agree_with_independent_references(r, v) -> None:
    vt = float(PAPER_SCHEDULE(r))
    for name, ref in (("paper", _paper_reference), ("rsminus", _rsminus_reference)):
        layout = LAYOUTS[name]
        got = layout.mode_names[int(layout.classify(r, v, vt))]
        assert got == ref(v, vt), name


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_builtin_layouts_partition_with_paper_schedule(name) -> None:
    check_partition(LAYOUTS[name], PAPER_SCHEDULE)


@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, 1.5), st.floats(0.0, 1.5), st.floats(0.05, 0.95), st.floats(0, 5))
def test_builtin_layouts_partition_for_any_power_schedule(far, near, knee, n) -> None:
    sched = PowerSchedule(far, near, knee, n)
    for layout in LAYOUTS.values():
        check_partition(layout, sched, n_ratio=41, n_angle=201)


def _replace_guard(layout: Layout, index: int, guard: Guard | None) -> Layout:
    guards = list(layout.guards)
    if guard is None:
        del guards[index]
    else:
        guards[index] = guard
    return Layout("broken", tuple(guards))


def test_partition_check_reports_a_gap() -> None:
    paper = LAYOUTS["paper"]
    broken = _replace_guard(paper, 2, None)   # no S+
    with pytest.raises(PartitionError, match="gap") as info:
        check_partition(broken, PAPER_SCHEDULE)
    r, v = info.value.point
    assert abs(v) <= float(PAPER_SCHEDULE(r)) + 1e-9
    assert info.value.modes == ()


def test_partition_check_finds_an_overlap_on_a_boundary() -> None:
    # R closed at v = v_t also claims the S+ boundary: only the boundary probe sees it.
    r_closed = Guard("R", (Cell(Bound(0, 1, True), Bound(1, 0, True)),))
    broken = _replace_guard(LAYOUTS["paper"], 0, r_closed)
    with pytest.raises(PartitionError, match="overlap") as info:
        check_partition(broken, PAPER_SCHEDULE, n_angle=11)
    r, v = info.value.point
    assert v == pytest.approx(float(PAPER_SCHEDULE(r)))
    assert set(info.value.modes) == {"R", "S+"}


def test_partition_check_finds_a_gap_at_pi() -> None:
    r_open = Guard("R", (Cell(Bound(0, 1, False), Bound(1, 0, False)),))
    broken = _replace_guard(LAYOUTS["paper"], 0, r_open)
    with pytest.raises(PartitionError) as info:
        check_partition(broken, PAPER_SCHEDULE, n_angle=10)
    assert info.value.point[1] == pytest.approx(math.pi)


def test_partition_check_finds_a_gap_in_ratio() -> None:
    # S+ only for r < 0.5: a gap appears for r >= 0.5 at v = 0.
    s_plus = Guard("S+", (Cell(Bound(0, -1, True), Bound(0, 1, True), 0.0, 0.5),))
    broken = _replace_guard(LAYOUTS["paper"], 2, s_plus)
    with pytest.raises(PartitionError) as info:
        check_partition(broken, PAPER_SCHEDULE)
    assert info.value.point[0] >= 0.5


def test_rsminus_fails_when_threshold_reaches_pi_over_2() -> None:
    wide = KnotSchedule((0.0, 1.0), (0.1, 1.5))
    check_partition(LAYOUTS["rsminus"], wide)   # still below pi/2: fine
    overlapping = Layout("wide", LAYOUTS["rsminus"].guards)
    far = Guard("S+", (Cell(Bound(0, -1.1, True), Bound(0, 1.1, True)),))
    with pytest.raises(PartitionError, match="overlap"):
        check_partition(_replace_guard(overlapping, 0, far), wide)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_layout_round_trip(name) -> None:
    assert layout_from_dict(LAYOUTS[name].to_dict()) == LAYOUTS[name]


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.pop("guards"), "layout.guards"),
    (lambda d: d["guards"][0].pop("mode"), r"layout.guards\[0\].mode"),
    (lambda d: d["guards"][1]["cells"][0]["lo"].update(vt="a"), r"layout.guards\[1\].cells\[0\]"),
    (lambda d: d["guards"][1]["cells"][0]["hi"].pop("closed"), r"cells\[0\].hi.closed"),
    (lambda d: d["guards"][2]["cells"][0].update(r_lo=-1.0), r"layout.guards\[2\].cells\[0\]"),
    (lambda d: d["guards"].append(dict(d["guards"][0])), "layout"),
    (lambda d: d.update(colour="red"), "layout.colour"),
])
def test_layout_from_dict_names_the_field(mutate, field) -> None:
    data = LAYOUTS["paper"].to_dict()
    mutate(data)
    with pytest.raises(ValueError, match=field):
        layout_from_dict(data)


def test_partition_check_looks_beyond_large_ratio_limits() -> None:
    # Every guard ends at r = 5: the default grid stops at 3, the check must still
    # find the gap for r >= 5 (including r = inf, s0 = 0 with the robot off the goal).
    guards = tuple(Guard(g.mode, tuple(Cell(c.lo, c.hi, c.r_lo, 5.0) for c in g.cells))
                   for g in LAYOUTS["paper"].guards)
    with pytest.raises(PartitionError, match="gap") as info:
        check_partition(Layout("short", guards), PAPER_SCHEDULE)
    assert info.value.point[0] >= 5.0
    infinite = Layout("inf", LAYOUTS["paper"].guards)
    assert infinite.classify(math.inf, 0.0, 0.1) == 2     # S+ holds r = inf


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_fast_guard_index_equals_guard_by_guard_classification(name) -> None:
    layout = LAYOUTS[name]
    rng = np.random.default_rng(5)
    r = rng.uniform(0, 2, 20000)
    vt = PAPER_SCHEDULE(r)
    v = rng.uniform(-math.pi, math.pi, r.size)
    v[:4000] = np.concatenate([vt[:1000], -vt[1000:2000], math.pi - vt[2000:3000],
                               np.full(1000, math.pi)])           # exact boundaries
    assert np.array_equal(layout.guard_index(r, v, vt), layout.classify(r, v, vt))
    previous = rng.integers(-1, len(layout.guards), r.size)
    wide = layout.membership(r, v, vt, margin=0.05)
    expected = layout.classify(r, v, vt)
    for g in range(len(layout.guards)):
        expected[(previous == g) & wide[g]] = g
    assert np.array_equal(layout.guard_index(r, v, vt, previous, 0.05), expected)
