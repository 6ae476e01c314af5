"""Tests of hybrid.loop: the one closed-loop step and its waypoint and s0 semantics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid.controller import paper_controller
from hybrid.loop import LoopState, Mission, control_step

CTRL = paper_controller(layout="rsminus")
DONE = CTRL.automaton.done_code
SAFE = CTRL.automaton.safe_code


def _step(mission, state, poses):
    return control_step(CTRL, mission, state, np.asarray(poses, dtype=float))


def test_s0_is_the_distance_from_the_start_pose():
    mission = Mission.of((3.0, 4.0))
    state = LoopState.start(mission, np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 1.0]]))
    assert state.s0.tolist() == [5.0, 4.0]
    d = _step(mission, state, [[0.0, 0.0, 0.0], [3.0, 0.0, 1.0]])
    assert d.observation.s_ratio.tolist() == [1.0, 1.0]
    assert d.threshold == pytest.approx(CTRL.threshold(np.ones(2)))


def test_reaching_a_waypoint_moves_on_in_the_same_sample_and_resets_s0():
    mission = Mission.of((10.0, 0.0), waypoints=[(1.0, 0.0)])
    state = LoopState.start(mission, np.array([[0.0, 0.0, 0.0]]))
    _step(mission, state, [[0.0, 0.0, 0.0]])
    d = _step(mission, state, [[0.9, 0.0, 0.0]])  # inside the first goal radius
    assert state.index.tolist() == [1] and state.goals_reached.tolist() == [1]
    assert state.s0 == pytest.approx([9.1])
    assert d.code[0] < DONE and not d.finished[0]      # selected again, for the next goal
    assert d.observation.s == pytest.approx([9.1])


def test_a_pose_inside_several_goal_radii_passes_them_all_at_once():
    mission = Mission.of((0.2, 0.1), waypoints=[(0.1, 0.0), (0.0, 0.1)])
    state = LoopState.start(mission, np.array([[0.0, 0.0, 0.0]]))
    d = _step(mission, state, [[0.0, 0.0, 0.0]])
    assert d.finished.tolist() == [True] and state.goals_reached.tolist() == [3]


def test_lost_tracking_selects_safe_and_resumes():
    mission = Mission.of((10.0, 0.0))
    state = LoopState.start(mission, np.array([[0.0, 0.0, 0.0]]))
    first = _step(mission, state, [[0.0, 0.0, 0.0]]).code[0]
    lost = _step(mission, state, [[math.nan] * 3])
    assert lost.code.tolist() == [SAFE] and not lost.finished[0]  # SAFE is not DONE
    assert state.goals_reached.tolist() == [0]
    assert _step(mission, state, [[0.0, 0.0, 0.0]]).code[0] == first


def test_switches_count_changes_between_actuated_modes_only():
    mission = Mission.of((10.0, 0.0))
    state = LoopState.start(mission, np.array([[0.0, 0.0, 0.0]]))
    ahead, right = [[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.5]]  # goal ahead: S+; goal right: R
    codes = [_step(mission, state, p).code[0] for p in (ahead, [[math.nan] * 3], ahead, right,
                                                         right, ahead)]
    names = [CTRL.automaton.names[c] for c in codes]
    assert names == ["S+", "SAFE", "S+", "R", "R", "S+"]
    assert state.switches.tolist() == [2]


def test_done_is_absorbing_for_the_destination():
    mission = Mission.of((0.1, 0.0))
    state = LoopState.start(mission, np.array([[0.0, 0.0, 0.0]]))
    assert _step(mission, state, [[0.0, 0.0, 0.0]]).finished.tolist() == [True]
    assert _step(mission, state, [[5.0, 0.0, 0.0]]).code.tolist() == [DONE]


def test_mission_length_is_the_polyline():
    m = Mission(np.array([[3.0, 4.0], [3.0, 10.0], [0.0, 0.0]]))
    assert m.length([0.0, 0.0]) == pytest.approx(5 + 6 + math.hypot(3, 10))


def test_bad_missions_are_named():
    with pytest.raises(ValueError, match="goal"):
        Mission.of((1.0, 2.0, 3.0, 4.0))
    with pytest.raises(ValueError, match="heading"):
        Mission(np.zeros((1, 2)), math.inf)
    assert Mission.of((1.0, 2.0, 3.0)).heading == 3.0  # a pose
    with pytest.raises(ValueError, match="waypoints"):
        Mission.of((1.0, 2.0), waypoints=[[math.nan, 0.0]])
    for shape in ((0, 2), (2,), (3, 3), (4, 1), (1, 2, 2)):
        with pytest.raises(ValueError, match=r"^goals must have shape \(K, 2\)"):
            Mission(np.zeros(shape))


def test_goal_indices_are_clipped_to_the_first_and_last_goal():
    m = Mission(np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]))
    np.testing.assert_array_equal(m.goal_of([-1, 0, 1, 2, 3, 7])[:, 0], [1, 1, 2, 3, 3, 3])
    np.testing.assert_array_equal(m.is_final([0, 1, 2, 3]), [False, False, True, True])
    two = Mission(np.array([[1.0, 0.0], [2.0, 0.0]]))  # an even number of goals too
    np.testing.assert_array_equal(two.goal_of([-3, 0, 1, 2, 9])[:, 0], [1, 1, 2, 2, 2])


def test_a_single_waypoint_may_be_given_as_a_flat_pair():
    m = Mission.of((3.0, 0.0), waypoints=(1.0, 2.0))
    np.testing.assert_array_equal(m.goals, [[1.0, 2.0], [3.0, 0.0]])
    np.testing.assert_array_equal(Mission.of((3.0, 0.0), waypoints=[1.0, 2.0, 2.0, 2.0]).goals,
                                  [[1.0, 2.0], [2.0, 2.0], [3.0, 0.0]])
    with pytest.raises(ValueError, match="waypoints"):
        Mission.of((3.0, 0.0), waypoints=(1.0, 2.0, 3.0))


def test_no_hysteresis_carries_over_to_the_next_goal():
    ctrl = paper_controller(layout="rsminus", hysteresis=0.6)
    waypoint, goal = np.array([0.1, 0.0]), np.array([5.0, 0.0])
    mission = Mission(np.array([waypoint, goal]))
    tried = 0
    for mode in range(len(ctrl.mode_names)):  # whichever mode drove to the waypoint
        # a heading where keeping this mode (hysteresis) and choosing afresh differ
        for th in np.linspace(-math.pi, math.pi, 721):
            pose = np.array([[0.0, 0.0, th]])
            obs = ctrl.observe(pose, goal, np.array([5.0]))
            fresh = int(ctrl.automaton.decide(obs, np.array([-1]))[0][0])
            if fresh != int(ctrl.automaton.decide(obs, np.array([mode]))[0][0]):
                break
        else:
            continue
        tried += 1
        state = LoopState.start(mission, pose)
        state.previous[:] = mode
        decision = control_step(ctrl, mission, state, pose)
        assert state.index[0] == 1 and state.s0[0] == pytest.approx(5.0)
        assert int(decision.code[0]) == fresh, ctrl.mode_names[mode]
    assert tried == len(ctrl.mode_names)


def test_goals_must_be_a_table_of_pairs():
    for bad in (np.array([1.0, 2.0]), np.zeros((2, 3)), np.zeros((1, 2, 2))):
        with pytest.raises(ValueError, match="goals"):
            Mission(bad)


def test_the_first_actuated_mode_is_not_a_switch_whichever_it_is():
    mission = Mission.of((10.0, 0.0))
    right = np.array([[0.0, 0.0, 1.5]])  # goal on the right: R from the first sample
    state = LoopState.start(mission, right)
    codes = [_step(mission, state, right).code[0] for _ in range(3)]
    assert [CTRL.automaton.names[c] for c in codes] == ["R"] * 3
    assert state.switches.tolist() == [0]


def test_reaching_the_goal_is_not_a_switch():
    mission = Mission.of((10.0, 0.0))
    state = LoopState.start(mission, np.array([[0.0, 0.0, 0.0]]))
    for pose in ([[0.0, 0.0, 0.0]], [[5.0, 0.0, 0.0]], [[10.0, 0.0, 0.0]], [[10.0, 0.0, 0.0]]):
        decision = _step(mission, state, pose)
    assert decision.finished[0] and state.switches.tolist() == [0]  # S+ all the way, then DONE


def test_the_first_decision_has_no_previous_mode_to_hold():
    # With hysteresis, a mode is held while the pose stays inside the band around its
    # guard; at the first sample no mode is held, whichever pose the run starts from.
    held = CTRL.replace(hysteresis=0.3)
    mission = Mission.of((10.0, 0.0))
    for heading in np.linspace(-math.pi, math.pi, 73):
        pose = np.array([[0.0, 0.0, heading]])
        with_h = control_step(held, mission, LoopState.start(mission, pose), pose)
        plain = control_step(CTRL, mission, LoopState.start(mission, pose), pose)
        assert with_h.code[0] == plain.code[0], heading


def test_the_distance_to_the_goal_is_euclidean_in_both_axes():
    mission = Mission.of((3.0, 5.0))
    pose = np.array([[0.0, 1.0, 0.0], [3.0, -2.0, 1.0]])
    np.testing.assert_allclose(mission.distance(pose, np.zeros(2, dtype=np.intp)), [5.0, 7.0])
    state = LoopState.start(mission, pose)
    decision = control_step(CTRL, mission, state, pose)
    with pytest.raises(AttributeError):
        decision.code = decision.code  # type: ignore[misc]  # a decision is not edited


def test_goals_may_carry_headings_row_by_row():
    m = Mission.of((3.0, 0.0, 1.5), waypoints=[(1.0, 2.0), (2.0, 2.0, -0.5)])
    np.testing.assert_array_equal(m.goals, [[1.0, 2.0], [2.0, 2.0], [3.0, 0.0]])
    np.testing.assert_array_equal(m.headings, [np.nan, -0.5, 1.5])
    np.testing.assert_array_equal(m.heading_of([0, 1, 2, 5]), [np.nan, -0.5, 1.5, 1.5])
    assert Mission.of((3.0, 0.0)).heading_of([0]) is None and math.isnan(Mission.of((1, 2)).heading)
    with pytest.raises(ValueError, match=r"waypoints\[1\] must be"):
        Mission.of((3.0, 0.0), waypoints=[(1.0, 2.0), (2.0, 2.0, math.inf)])
