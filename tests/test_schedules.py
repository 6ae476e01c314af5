"""Tests of hybrid.schedules: eq. (19), the power and knot families, schedule files."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid.schedules import (
    PAPER_EXPONENT,
    PAPER_SCHEDULE,
    KnotSchedule,
    PowerSchedule,
    schedule_from_dict,
)


def test_paper_schedule_boundary_conditions_of_eq19() -> None:
    # The text: v_t = 0.2 at s/s0 = 0 and 0.1 at 0.9; 0.1 on (0.9, 1].
    assert PAPER_SCHEDULE(0.0) == pytest.approx(0.2)
    assert PAPER_SCHEDULE(0.9) == pytest.approx(0.1)
    assert np.allclose(PAPER_SCHEDULE([0.9001, 0.95, 1.0, 1.7]), 0.1)
    assert math.isclose(PAPER_EXPONENT, math.log10(2.0), rel_tol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 0.9))
def test_paper_schedule_matches_eq19_formula(r) -> None:
    expected = 0.2 * math.exp(math.log(2) / math.log(10) * math.log1p(-r)) if r < 1 else 0.0
    assert float(PAPER_SCHEDULE(r)) == pytest.approx(expected, rel=1e-12)


def test_paper_schedule_is_continuous_and_monotone() -> None:
    r = np.linspace(0, 1.5, 30001)
    vt = PAPER_SCHEDULE(r)
    assert np.all(np.diff(vt) <= 1e-15)
    assert np.max(np.abs(np.diff(vt))) < 1e-3


@settings(max_examples=100, deadline=None)
@given(st.floats(0.01, 1.0), st.floats(1.0, 3.0), st.floats(0.05, 0.95))
def test_continuous_member_of_the_family(far, gain, knee) -> None:
    near = min(far * gain, 1.5)
    sched = PowerSchedule.continuous(far, near, knee)
    assert float(sched(knee)) == pytest.approx(far, rel=1e-9)
    assert float(sched(0.0)) == pytest.approx(near)


def test_paper_is_the_continuous_member() -> None:
    assert PowerSchedule.continuous(0.1, 0.2, 0.9).exponent == pytest.approx(PAPER_EXPONENT)


def test_knot_schedule_interpolates_and_holds() -> None:
    sched = KnotSchedule((0.0, 0.5, 1.0), (0.3, 0.2, 0.1))
    assert np.allclose(sched([0.0, 0.25, 0.5, 1.0, 2.0]), [0.3, 0.25, 0.2, 0.1, 0.1])


@pytest.mark.parametrize("kwargs", [
    {"far": -0.1}, {"near": 2.0}, {"knee": 1.0}, {"knee": 0.0}, {"exponent": -1.0},
    {"far": math.nan},
])
def test_power_schedule_rejects_bad_parameters(kwargs) -> None:
    name = next(iter(kwargs))
    with pytest.raises(ValueError, match=name):
        PowerSchedule(**kwargs)


@pytest.mark.parametrize("ratios, values", [((0.1, 0.5), (0.1, 0.1)), ((0.0, 0.5, 0.5), (0.1,) * 3),
                                            ((0.0,), (2.0,)), ((0.0, 1.0), (0.1,))])
def test_knot_schedule_rejects_bad_knots(ratios, values) -> None:
    with pytest.raises(ValueError):
        KnotSchedule(ratios, values)


@pytest.mark.parametrize("data, field", [
    ({"kind": "spline"}, "schedule.kind"),
    ({"kind": "power", "far": 0.1, "near": 0.2, "knee": 0.9}, "schedule.exponent"),
    ({"kind": "power", "far": "x", "near": 0.2, "knee": 0.9, "exponent": 1}, "schedule.far"),
    ({"kind": "knots", "ratios": [0.0], "values": [0.1], "extra": 1}, "schedule.extra"),
    ({"kind": "knots", "ratios": 0.0, "values": [0.1]}, "schedule.ratios"),
])
def test_schedule_from_dict_names_the_field(data, field) -> None:
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        schedule_from_dict(data)


def test_schedules_round_trip() -> None:
    for sched in (PAPER_SCHEDULE, KnotSchedule((0.0, 0.4), (0.25, 0.1))):
        assert schedule_from_dict(sched.to_dict()) == sched
