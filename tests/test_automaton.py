"""Tests of hybrid.automaton: observation, priorities, DONE/SAFE, hysteresis, missions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hybrid.automaton import DONE, SAFE, Automaton, observe
from hybrid.guards import LAYOUTS, Bound, Cell, Guard, Layout
from hybrid.partition import PartitionError
from hybrid.schedules import PAPER_SCHEDULE

MODES = ("S+", "S-", "R")


def automaton(layout: str = "paper", **kw) -> Automaton:
    return Automaton(MODES, LAYOUTS[layout], PAPER_SCHEDULE, kw.pop("goal_radius", 0.25), **kw)


def names(a: Automaton, obs, previous=None) -> list[str]:
    prev = None if previous is None else a.codes_of(previous)
    return list(a.names_of(a.select_codes(obs, prev)).ravel())


def test_observe_fields() -> None:
    obs = observe([[0, 0, 0], [3, 4, 0]], [6, 8], 10.0)
    assert np.allclose(obs.s, [10.0, 5.0])
    assert np.allclose(obs.s_ratio, [1.0, 0.5])
    assert np.allclose(obs.v, -math.atan2(8, 6))
    assert obs.valid.all()


def test_observe_invalid_entries() -> None:
    obs = observe([[np.nan, 0, 0], [0, 0, np.inf], [0, 0, 0], [0, 0, 0]],
                  [[1, 0], [1, 0], [np.nan, 0], [1, 0]], [1.0, 1.0, 1.0, -1.0])
    assert not obs.valid.any()
    assert np.isnan(obs.s).all()


def test_observe_zero_s0() -> None:
    obs = observe([[0, 0, 0], [1, 0, 0]], [0, 0], 0.0)
    assert obs.valid.all()
    assert obs.s_ratio[0] == 0.0 and math.isinf(obs.s_ratio[1])


def test_observe_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match="pose"):
        observe([0, 0], [1, 0], 1.0)
    with pytest.raises(ValueError, match="goal_xy"):
        observe([0, 0, 0], [1, 0, 0], 1.0)


def test_priority_safe_over_done_over_guards() -> None:
    a = automaton()
    obs = observe([[np.nan, 0, 0], [9.9, 0, 2.0], [0, 0, 2.0]], [10, 0], 10.0)
    assert names(a, obs) == [SAFE, DONE, "R"]


def test_done_is_absorbing_and_safe_is_not() -> None:
    a = automaton()
    far = observe([[0, 0, 0], [0, 0, 0]], [10, 0], 10.0)
    assert names(a, far, [DONE, SAFE]) == [DONE, "S+"]


@settings(max_examples=200, deadline=None)
@given(st.floats(-20, 20), st.floats(-20, 20), st.floats(-7, 7))
@example(2.0, 1e-15, 1e-15)     # goal dead behind: v was -π, outside every guard
def test_done_exactly_inside_goal_radius(x, y, th) -> None:
    a = automaton(goal_radius=0.5)
    obs = observe([x, y, th], [0.0, 0.0], 10.0)
    chosen = names(a, obs)[0]
    assert (chosen == DONE) == (math.hypot(x, y) <= 0.5)
    assert chosen in a.names and chosen != SAFE


def test_hysteresis_holds_previous_mode_near_boundary() -> None:
    a = automaton(hysteresis=0.05)
    vt = float(PAPER_SCHEDULE(1.0))        # 0.1 rad at the start distance
    poses = [[0, 0, vt + 0.02], [0, 0, vt + 0.08]]   # goal at bearing 0: v = theta
    obs = observe(poses, [10, 0], 10.0)
    assert names(a, obs) == ["R", "R"]
    assert names(a, obs, ["S+", "S+"]) == ["S+", "R"]    # inside/outside v_t + h
    assert names(automaton(), obs, ["S+", "S+"]) == ["R", "R"]   # no hysteresis


def test_automaton_rejects_unknown_and_reserved_modes() -> None:
    with pytest.raises(ValueError, match="not among the modes"):
        Automaton(("S+", "R"), LAYOUTS["paper"], PAPER_SCHEDULE, 0.25)
    reserved = Layout("x", (Guard(DONE, (Cell(Bound(-1, 0, False), Bound(1, 0, True)),)),))
    with pytest.raises(ValueError, match="reserved"):
        Automaton((DONE,), reserved, PAPER_SCHEDULE, 0.25)


@pytest.mark.parametrize("kw, field", [({"goal_radius": 0.0}, "goal_radius"),
                                       ({"goal_radius": math.nan}, "goal_radius"),
                                       ({"hysteresis": -0.1}, "hysteresis"),
                                       ({"hysteresis": 2.0}, "hysteresis")])
def test_automaton_rejects_bad_numbers(kw, field) -> None:
    with pytest.raises(ValueError, match=field):
        automaton(**kw)


def test_automaton_runs_the_partition_check() -> None:
    gap = Layout("gap", LAYOUTS["paper"].guards[:2])
    with pytest.raises(PartitionError):
        Automaton(MODES, gap, PAPER_SCHEDULE, 0.25)


def test_codes_round_trip() -> None:
    a = automaton()
    assert list(a.names_of(a.codes_of(["R", DONE, SAFE, "S+"]))) == ["R", DONE, SAFE, "S+"]
    assert list(a.codes_of([None, "", "X"])) == [-1, -1, -1]
