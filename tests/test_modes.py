"""Modes and their exact kinematics (hybrid.modes), checked against numerical integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from hybrid.modes import BACKWARD, FORWARD, PAPER_MODES, RIGHT, Mode, ModeSet, propagate


def test_paper_mode_velocities():
    assert (FORWARD.u1, FORWARD.u2) == (0.37, 0.0)
    assert (BACKWARD.u1, BACKWARD.u2) == (-0.41, 0.0)
    # Right turn: clockwise in the y-up world frame.
    assert (RIGHT.u1, RIGHT.u2) == (0.37, -0.37)
    assert PAPER_MODES.rmin == pytest.approx(1.0)
    assert [m.name for m in PAPER_MODES] == ["S+", "S-", "R"]


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-5, 5), st.floats(-5, 5), st.floats(-7, 7),
    st.sampled_from([FORWARD, BACKWARD, RIGHT, Mode("X", 0.5, 2.0), Mode("T", 0.0, 1.0)]),
    st.floats(0.0, 20.0),
)
def test_propagate_matches_ode_integration(x, y, th, mode, dt):
    exact = propagate([x, y, th], mode.u1, mode.u2, dt)

    def rhs(_t: float, s: np.ndarray) -> list[float]:
        return [mode.u1 * math.cos(s[2]), mode.u1 * math.sin(s[2]), mode.u2]

    ref = solve_ivp(rhs, (0.0, dt), [x, y, th], rtol=1e-11, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(exact, ref, atol=1e-8)


def test_propagate_broadcasts():
    poses = np.zeros((4, 3))
    out = propagate(poses, np.array([0.37, -0.41, 0.37, 0.0]), np.array([0, 0, -0.37, 0]), 1.0)
    assert out.shape == (4, 3)
    assert out[1, 0] == pytest.approx(-0.41)
    assert out[2, 2] == pytest.approx(-0.37)


def test_right_turn_is_clockwise_with_centre_on_the_right():
    # A quarter turn from heading +x ends at (1, -1) with heading -pi/2.
    end = propagate([0.0, 0.0, 0.0], RIGHT.u1, RIGHT.u2, (math.pi / 2) / 0.37)
    np.testing.assert_allclose(end, [1.0, -1.0, -math.pi / 2], atol=1e-12)


def test_mode_set_validation():
    with pytest.raises(ValueError, match="right"):
        ModeSet(right=Mode("R", 0.37, 0.37))
    with pytest.raises(ValueError, match="backward"):
        ModeSet(backward=Mode("S-", 0.41, 0.0))
    with pytest.raises(ValueError, match="u1 must be finite"):
        Mode("S+", math.nan, 0.0)
    with pytest.raises(KeyError, match="no mode named"):
        PAPER_MODES["L"]
    with pytest.raises(ValueError, match="does not move"):
        Mode("T", 0.0, 1.0).duration(1.0)
