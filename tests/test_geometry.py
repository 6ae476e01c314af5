"""Angles, poses and the planning frame (hybrid.geometry)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hybrid.geometry import TWO_PI, Pose, mod2pi, planning_frame, wrap_pi

finite = st.floats(-1e6, 1e6, allow_nan=False)


@given(finite)
def test_mod2pi_range_and_congruence(x):
    r = float(mod2pi(x))
    assert 0.0 <= r < TWO_PI
    assert math.isclose(math.sin(r), math.sin(x), abs_tol=1e-9)
    assert math.isclose(math.cos(r), math.cos(x), abs_tol=1e-9)


def test_mod2pi_snaps_values_just_below_two_pi():
    assert mod2pi(TWO_PI - 1e-15) == 0.0
    assert mod2pi(-1e-17) == 0.0
    assert mod2pi(TWO_PI - 1e-6) == pytest.approx(TWO_PI - 1e-6)


@given(finite)
def test_wrap_pi_range_and_congruence(x):
    w = float(wrap_pi(x))
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(x), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(x), abs_tol=1e-9)


def test_wrap_pi_keeps_pi():
    assert wrap_pi(math.pi) == pytest.approx(math.pi)
    assert wrap_pi(-math.pi) == pytest.approx(math.pi)


@pytest.mark.parametrize("ulps", [1, 2, 3])
def test_wrap_pi_one_ulp_above_pi_stays_in_range(ulps):
    """π + 1 ulp once rounded to exactly -π (found by a fresh CI install's examples)."""
    x = float(np.nextafter(math.pi, 4.0))
    for _ in range(ulps - 1):
        x = float(np.nextafter(x, 4.0))
    for angle in (x, -x, x + TWO_PI, x - 3 * TWO_PI):
        assert -math.pi < float(wrap_pi(angle)) <= math.pi


def test_planning_frame_matches_paper_eq4_eq5():
    frame = planning_frame(Pose(1.0, 1.0, 0.5), 4.0, 5.0, 2.0, rmin=2.0)
    gamma = math.atan2(4.0, 3.0)
    assert frame.d == pytest.approx(2.5)
    assert frame.gamma == pytest.approx(gamma)
    assert frame.alpha == pytest.approx((0.5 - gamma) % TWO_PI)
    assert frame.beta == pytest.approx((2.0 - gamma) % TWO_PI)


def test_planning_frame_at_zero_distance_uses_world_axis():
    frame = planning_frame(Pose(1.0, 1.0, 0.5), 1.0, 1.0, -0.5)
    assert frame.d == 0.0 and frame.gamma == 0.0
    assert frame.beta == pytest.approx(TWO_PI - 0.5)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_pose_rejects_non_finite(bad):
    with pytest.raises(ValueError, match="x must be finite"):
        Pose(bad, 0.0, 0.0)


def test_pose_rejects_non_numbers_and_bad_arrays():
    with pytest.raises(TypeError, match="y must be a real number"):
        Pose(0.0, "north", 0.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="3 elements"):
        Pose.from_array([1.0, 2.0])
    assert Pose.from_array(np.array([1.0, 2.0, 3.0])) == Pose(1.0, 2.0, 3.0)


def test_planning_frame_rejects_bad_rmin():
    with pytest.raises(ValueError, match="rmin must be > 0"):
        planning_frame(Pose(0, 0, 0), 1.0, 0.0, 0.0, rmin=0.0)
