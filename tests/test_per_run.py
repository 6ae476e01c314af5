"""Campaigns whose runs have their own starts and goals (hybrid.simulate.Campaign)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid.controller import paper_controller
from hybrid.robot import nominal_robot
from hybrid.simulate import Campaign, default_time_limit, simulate, simulate_batch
from hybrid.stream import simulate_streamed

CTRL = paper_controller(layout="rsminus")
ROBOT = nominal_robot(CTRL, noise="gauss", amplitude=0.02)
RNG = np.random.default_rng(15)
N = 60
STARTS = np.column_stack([RNG.uniform(-6.0, 6.0, (N, 2)), RNG.uniform(-math.pi, math.pi, N)])
GOALS = RNG.uniform(-9.0, 9.0, (N, 2))


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_each_run_is_its_own_campaign(engine) -> None:
    # Run i of the per-run campaign is the one-run campaign from start i to goal i with
    # the noise of run i (first_run) and the same time limit.
    camp = Campaign(STARTS, GOALS, runs=N, seed=3)
    whole = simulate(CTRL, ROBOT, camp, engine=engine)
    assert whole.reached.mean() > 0.9
    for i in (0, 17, N - 1):
        one = simulate(CTRL, ROBOT, Campaign(STARTS[i], GOALS[i], runs=1, seed=3, first_run=i,
                                             time_limit=camp.limit(CTRL)), engine=engine)
        assert np.array_equal(one.time_to_reach, whole.time_to_reach[i:i + 1], equal_nan=True)
        np.testing.assert_allclose(one.final_pose[0], whole.final_pose[i], atol=1e-9, rtol=0.0)
    ends = whole.final_pose[whole.reached, :2] - GOALS[whole.reached]
    assert np.all(np.hypot(ends[:, 0], ends[:, 1]) <= CTRL.goal_radius)


def test_shared_rows_equal_a_shared_start() -> None:
    shared = Campaign((1.0, -2.0, 0.3), (8.0, 1.0), runs=40, seed=9)
    rows = Campaign(np.tile([1.0, -2.0, 0.3], (40, 1)), np.tile([8.0, 1.0], (40, 1)), runs=40,
                    seed=9)
    a, b = (simulate(CTRL, ROBOT, c, engine="numpy") for c in (shared, rows))
    assert np.array_equal(a.final_pose, b.final_pose)
    assert np.array_equal(a.time_to_reach, b.time_to_reach, equal_nan=True)
    assert b.config["start"] == "per run" and b.config["goals"] == "per run"
    assert b.to_evidence()["conditions"]["goal"] == "per run"


def test_the_default_time_limit_is_that_of_the_longest_run() -> None:
    camp = Campaign(STARTS, GOALS, runs=N)
    gap = np.hypot(*(GOALS - STARTS[:, :2]).T)
    far = int(np.argmax(gap))
    assert camp.limit(CTRL) == default_time_limit(CTRL, STARTS[far, :2],
                                                  Campaign(STARTS[far], GOALS[far]).mission)
    wp = Campaign(STARTS, (5.0, 5.0), runs=N, waypoints=[(0.0, 9.0)])
    assert wp.limit(CTRL) == pytest.approx(max(
        default_time_limit(CTRL, s[:2], wp.mission) for s in STARTS), rel=1e-12)


def test_streamed_in_chunks_equals_whole() -> None:
    camp = Campaign(STARTS, GOALS, runs=N, seed=5)
    whole = simulate(CTRL, ROBOT, camp)
    streamed = simulate_streamed(CTRL, ROBOT, camp, chunk_runs=17)
    assert streamed.reached == int(whole.reached.sum())
    assert streamed.time_sum == pytest.approx(float(whole.time_to_reach[whole.reached].sum()))


def test_a_batch_mixes_shared_and_per_run_goals() -> None:
    jobs = [(ROBOT, Campaign(STARTS[:10], GOALS[:10], runs=10, seed=1)),
            (ROBOT, Campaign((0.0, 0.0, 0.0), (4.0, 4.0), runs=5, seed=2))]
    numpy_results = simulate_batch(CTRL, jobs, engine="numpy")
    for (_, camp), got in zip(jobs, numpy_results, strict=True):
        alone = simulate(CTRL, ROBOT, camp, engine="numpy")
        np.testing.assert_allclose(got.final_pose, alone.final_pose, atol=1e-12, rtol=0.0)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"start": np.zeros((5, 3)), "goal": (1.0, 1.0), "runs": 4},
     r"shape \(4, 3\), got shape \(5, 3\)"),
    ({"start": (0.0, 0.0, 0.0), "goal": np.zeros((3, 2)), "runs": 3, "waypoints": [(1.0, 1.0)]},
     "waypoints need one shared goal"),
    ({"start": np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]), "goal": (1.0, 1.0), "runs": 2},
     r"start must be finite, got \[nan, 0.0, 0.0\] in row 1"),
    ({"start": np.zeros((2, 3)), "goal": np.array([[1e10, 0.0], [0.0, 0.0]]), "runs": 2},
     "goal coordinates must be within"),
    ({"start": np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1e308]]), "goal": (1.0, 1.0), "runs": 2},
     r"start heading must be within ±1e\+06 rad, got 1e\+308"),
    ({"start": (0.0, 0.0, 0.0), "goal": (1.0, 1.0, -1e10)},
     r"goal heading must be within ±1e\+06 rad, got -10000000000.0"),
    ({"start": (0.0, 0.0, 0.0), "goal": (1.0, 1.0), "waypoints": [(0.5, 0.5, 1e9)]},
     r"waypoint headings must be within"),
    ({"start": np.zeros((2, 2)), "goal": (1.0, 1.0), "runs": 2}, r"shape \(2, 3\)"),
    ({"start": [[0.0, 0.0, 0.0], [1.0, 2.0]], "goal": (1.0, 1.0), "runs": 2},
     r"start must be \(x, y, theta\)"),
])
def test_bad_per_run_input_is_named(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        Campaign(**kwargs)


def test_a_per_run_goal_batch_refuses_waypoints() -> None:
    jobs = [(ROBOT, Campaign(STARTS[:3], GOALS[:3], runs=3)),
            (ROBOT, Campaign((0.0, 0.0, 0.0), (4.0, 4.0), waypoints=[(2.0, 0.0)]))]
    with pytest.raises(ValueError, match="one goal per run cannot have waypoints"):
        simulate_batch(CTRL, jobs)
