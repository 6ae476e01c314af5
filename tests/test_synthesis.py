"""The synthesis layout (hybrid.synthesis, hybrid.synthesis_table): table, rule, law, file."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.optimality import run_optimality
from hybrid.controller import paper_controller
from hybrid.controller_file import controller_from_dict, load_controller, save_controller
from hybrid.disc_goals import time_to_disc
from hybrid.geometry import wrap_pi
from hybrid.modes import PAPER_MODES, propagate
from hybrid.robot import nominal_robot
from hybrid.simulate import Campaign, simulate
from hybrid.synthesis import SynthesisGrid, SynthesisLayout, successors
from hybrid.synthesis_table import build_values, rule_q_values, synthesis_layout

SYNTHESIS = paper_controller(layout="synthesis")
LAYOUT = SYNTHESIS.layout
DT = SYNTHESIS.sample_time
RHO = SYNTHESIS.goal_radius


def test_the_table_holds_the_planners_times_at_its_nodes() -> None:
    # The shipped table is a cache of the planner: recompute 16 nodes drawn at random.
    rng = np.random.default_rng(4)
    i = rng.integers(0, LAYOUT.grid.n_d, 16)
    j = rng.integers(0, LAYOUT.grid.n_v, 16)
    d, v = LAYOUT.grid.distances(RHO)[i], LAYOUT.grid.deviations()[j]
    np.testing.assert_allclose(LAYOUT.values[i, j], time_to_disc(v, d, RHO), rtol=1e-9)
    assert np.all(LAYOUT.optimal_time(np.full(5, RHO), np.linspace(-3, 3, 5)) == 0.0)


def test_a_small_table_is_built_from_the_planner() -> None:
    grid = SynthesisGrid(n_d=3, n_v=8, d_max=4.0)
    values = build_values(PAPER_MODES, RHO, grid)
    d, v = np.meshgrid(grid.distances(RHO), grid.deviations(), indexing="ij")
    np.testing.assert_allclose(values, time_to_disc(v, d, RHO), rtol=1e-9)
    layout = SynthesisLayout(values, RHO, {m: (PAPER_MODES[m].u1, PAPER_MODES[m].u2)
                                           for m in ("S+", "S-", "R")}, grid)
    # at the nodes the interpolation returns the nodes' values
    np.testing.assert_allclose(layout.optimal_time(d, v), values, rtol=1e-12)


def test_the_table_chooses_as_the_rule_does() -> None:
    # The rule (the planner at the exact successors) against the table's interpolation,
    # at 60 observations drawn at random: the same mode, or one the rule values within
    # 0.02 s (a third of a sample) of its best.
    rng = np.random.default_rng(11)
    s, v = rng.uniform(0.5, 15.0, 60), rng.uniform(-math.pi, math.pi, 60)
    velocities = np.array([[m.u1, m.u2] for m in PAPER_MODES])
    table = np.argmin(LAYOUT.q_values(s, v, velocities, DT), axis=0)
    rule = rule_q_values(s, v, PAPER_MODES, RHO, DT)
    regret = rule[table, np.arange(s.size)] - rule.min(axis=0)
    assert np.mean(table == np.argmin(rule, axis=0)) >= 0.9
    assert regret.max() <= 0.02


def test_successors_follow_the_modes() -> None:
    # Forward from v = 0 shortens the distance by u1·Δt; R from the goal ahead turns it right.
    s1, v1 = successors(np.array([5.0]), np.array([0.0]), 0.37, 0.0, DT)
    assert s1[0] == pytest.approx(5.0 - 0.37 * DT) and v1[0] == pytest.approx(0.0, abs=1e-15)
    _, v2 = successors(np.array([5.0]), np.array([0.0]), 0.37, -0.37, DT)
    assert v2[0] < 0.0


def test_noise_free_it_reaches_from_every_start_near_the_optimum() -> None:
    study = run_optimality(SYNTHESIS, starts=60, seed=5)
    assert np.all(np.isfinite(study.time))
    assert np.median(study.ratio) <= 1.02 and study.ratio.max() <= 1.2
    assert study.ratio.min() >= 0.99


def test_dwell_holds_every_mode_for_its_samples() -> None:
    ctrl = SYNTHESIS.replace(layout=LAYOUT.replace(dwell=6))
    robot = nominal_robot(ctrl, noise="gauss", amplitude=0.03)
    res = simulate(ctrl, robot, Campaign((0.0, 0.0, 2.0), (6.0, 0.0), runs=8, seed=2,
                                         record_runs=8, record_every=1))
    assert res.reached.all()
    for modes in res.trajectory_modes:
        actuated = [len(list(g)) for m, g in itertools.groupby(modes) if m not in ("", "DONE")]
        assert len(actuated) > 1 and min(actuated[:-1]) >= 6  # the last one DONE may cut


def test_hysteresis_and_spread_cut_the_switches_under_noise() -> None:
    robot = nominal_robot(SYNTHESIS, noise="gauss", amplitude=0.02)
    campaign = Campaign((0.0, 0.0, -2.5), (8.0, 0.0), runs=200, seed=9)
    plain = simulate(SYNTHESIS, robot, campaign)
    damped = SYNTHESIS.replace(layout=LAYOUT.replace(hysteresis=0.01, spread=0.1))
    calm = simulate(damped, robot, campaign)
    assert calm.reach_rate == 1.0 and plain.reach_rate == 1.0
    assert calm.mean_switches < 0.7 * plain.mean_switches


def test_the_file_holds_the_whole_law(tmp_path) -> None:
    ctrl = SYNTHESIS.replace(layout=LAYOUT.replace(hysteresis=0.01, spread=0.1, dwell=2))
    back = load_controller(save_controller(ctrl, tmp_path / "syn.toml"))
    assert back.content_hash == ctrl.content_hash
    assert back.layout.to_dict() == ctrl.layout.to_dict()
    assert ctrl.content_hash not in (SYNTHESIS.content_hash,
                                     SYNTHESIS.replace(layout=LAYOUT.replace(dwell=3)).content_hash)
    pose = np.array([[0.0, 0.0, 2.9], [1.0, 2.0, -1.0]])
    goal, s0 = np.array([6.0, 0.0]), np.array([6.0, 5.0])
    assert (back.select(back.observe(pose, goal, s0)).tolist()
            == ctrl.select(ctrl.observe(pose, goal, s0)).tolist())


def test_a_table_for_other_modes_or_radius_is_refused() -> None:
    data = SYNTHESIS.to_dict()
    data["modes"]["S-"]["u1"] = -0.5
    with pytest.raises(ValueError, match=r"computed for S- at \(u1, u2\)"):
        controller_from_dict(data, verify_hash=False)
    with pytest.raises(ValueError, match=r"computed for goal radius 0\.25"):
        SYNTHESIS.replace(goal_radius=0.3)
    data = SYNTHESIS.to_dict()
    data["layout"]["values"] = data["layout"]["values"][:-1]
    with pytest.raises(ValueError, match=r"layout.values must have shape \(48, 180\)"):
        controller_from_dict(data, verify_hash=False)
    data["layout"]["values"] = [[-1.0] * 180] * 48
    with pytest.raises(ValueError, match=r"layout\.values must be finite and >= 0"):
        controller_from_dict(data, verify_hash=False)


def test_threshold_hysteresis_is_refused_with_the_synthesis() -> None:
    with pytest.raises(ValueError, match=r"layout.hysteresis, s"):
        SYNTHESIS.replace(hysteresis=0.1)


def test_the_compiled_engine_says_why_it_cannot_run_it() -> None:
    campaign = Campaign((0.0, 0.0, 0.5), (5.0, 0.0), runs=4, seed=0)
    with pytest.raises(RuntimeError, match="not the synthesis table"):
        simulate(SYNTHESIS, None, campaign, engine="compiled")
    assert simulate(SYNTHESIS, None, campaign).reach_rate == 1.0  # auto: NumPy


def test_a_table_is_computed_once_and_cached(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    grid = SynthesisGrid(n_d=2, n_v=8, d_max=2.0)
    first = synthesis_layout(PAPER_MODES, RHO, grid)
    assert len(list((tmp_path / "softdubins" / "synthesis").glob("*.npy"))) == 1
    monkeypatch.setattr("hybrid.synthesis_table.build_values", pytest.fail)
    np.testing.assert_array_equal(synthesis_layout(PAPER_MODES, RHO, grid).values, first.values)


def test_the_compiled_choice_is_the_numpy_choice(monkeypatch) -> None:
    # 4000 observations (near the rim too), previous modes and dwell counts at random,
    # every parameter on: the same guard wherever the NumPy Q values do not tie.
    rng = np.random.default_rng(8)
    n = 4000
    s = np.concatenate([rng.uniform(0.2, 40.0, n // 2), RHO + rng.exponential(0.05, n // 2)])
    v = rng.uniform(-math.pi, math.pi, n)
    prev, held = rng.integers(-1, 3, n), rng.integers(0, 5, n)
    velocities = np.array([[m.u1, m.u2] for m in PAPER_MODES])
    layout = LAYOUT.replace(spread=0.12, hysteresis=0.004, dwell=2)
    compiled = layout.guard_index(s, v, velocities, DT, prev, held)
    monkeypatch.setenv("SOFTDUBINS_SYNTHESIS", "numpy")
    reference = layout.guard_index(s, v, velocities, DT, prev, held)
    q = layout.q_values(s, v, velocities, DT)
    low = np.sort(q, axis=0)
    margin = q[np.clip(prev, 0, None), np.arange(n)] - low[0] - layout.hysteresis
    tie = (low[1] - low[0] < 1e-9) | (np.abs(margin) < 1e-9)
    assert np.mean(compiled == reference) > 0.99
    assert np.all((compiled == reference) | tie)


def test_on_a_robot_the_table_is_the_planners_for_its_speeds(tmp_path, monkeypatch) -> None:
    from hybrid.controller import ModeSpec, planner_modes
    from hybrid.robot_modes import on_robot

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    grid = SynthesisGrid(n_d=3, n_v=8, d_max=3.0)
    small = SYNTHESIS.replace(layout=synthesis_layout(PAPER_MODES, RHO, grid, dwell=2))
    faster = {n: ModeSpec(n, 1.2 * m.u1, 1.2 * m.u2, m.frequency_hz)
              for n, m in SYNTHESIS.modes.items()}
    robot = nominal_robot(SYNTHESIS.replace(layout="rsminus", modes=faster))
    ctrl = on_robot(small, robot)
    assert ctrl.layout.dwell == 2 and ctrl.layout.grid == grid
    assert ctrl.layout.speeds["S-"] == pytest.approx((1.2 * -0.41, 0.0))
    d, v = np.meshgrid(grid.distances(RHO), grid.deviations(), indexing="ij")
    np.testing.assert_allclose(ctrl.layout.values, time_to_disc(
        v, d, RHO, modes=planner_modes(faster)),
        rtol=1e-9)


# ------------------------------------------------------------------ pose goals

POSES = [((0.0, 0.0, 0.5), (6.0, 0.0, 0.0)), ((0.0, 0.0, 2.0), (5.0, 3.0, -1.0)),
         ((0.0, 0.0, -2.5), (4.0, -2.0, 2.0)), ((1.0, 1.0, 3.0), (-4.0, 2.0, math.pi)),
         ((0.0, 0.0, 0.0), (0.0, 3.0, -math.pi / 2)),
         # from `optimality --pose --starts 300 --seed 0`: each came within tolerance with
         # a line just missing the disc, one R sample short of the edge, and chattered S+/S-
         ((0.0, 0.0, math.radians(105.190637)), (13.514130, 0.0, math.radians(8.458822))),
         ((0.0, 0.0, math.radians(-94.210437)), (11.195367, 0.0, math.radians(-151.135280))),
         ((0.0, 0.0, math.radians(-54.151297)), (11.857211, 0.0, math.radians(-162.103673))),
         # `--seed 2 --starts 1000`: lines that graze the disc, crossed between two samples
         ((0.0, 0.0, math.radians(-125.835265)), (1.945744, 0.0, math.radians(55.202350))),
         ((0.0, 0.0, math.radians(86.371820)), (10.889537, 0.0, math.radians(79.146163)))]


@pytest.mark.parametrize(("start", "goal"), POSES)
def test_a_pose_goal_is_reached_within_the_heading_tolerance(start, goal) -> None:
    from hybrid.disc_goals import time_to_pose
    from hybrid.geometry import wrap_pi

    res = simulate(SYNTHESIS, None, Campaign(start, goal))
    x, y, theta = res.final_pose[0]
    assert res.reached[0]
    assert math.hypot(goal[0] - x, goal[1] - y) <= RHO
    assert abs(float(wrap_pi(theta - goal[2]))) <= SYNTHESIS.heading_tolerance
    # against the fastest path to the exact pose (planning frame: bearing 0)
    bearing = math.atan2(goal[1] - start[1], goal[0] - start[0])
    optimal = time_to_pose(start[2] - bearing, goal[2] - bearing,
                           math.hypot(goal[0] - start[0], goal[1] - start[1]))
    assert res.time_to_reach[0] <= 1.2 * float(optimal) + DT


@pytest.mark.parametrize(("start", "goal"), [
    ((0.0, 0.0, math.radians(-41.103151)), (11.592322, 0.0, math.radians(-113.941931))),
    ((0.0, 0.0, math.radians(-99.218133)), (12.495020, 0.0, math.radians(-158.681797)))])
def test_a_layout_tuned_for_noise_still_arrives_at_a_pose(start, goal) -> None:
    # the spread (heading average) of a tuned file is for points: averaged over headings
    # +-17 deg, these starts of `optimality --pose --seed 0` never entered the 5 deg window
    tuned = SYNTHESIS.replace(layout=SYNTHESIS.layout.replace(spread=0.177, hysteresis=0.0098,
                                                              dwell=3))
    res = simulate(tuned, None, Campaign(start, goal))
    assert res.reached[0]
    assert abs(float(wrap_pi(res.final_pose[0][2] - goal[2]))) <= tuned.heading_tolerance


@settings(max_examples=200)
@given(st.floats(-10.0, 10.0), st.floats(math.radians(0.5), math.radians(30.0)),
       st.floats(0.005, 0.3))
def test_the_heading_lattice_is_what_whole_r_samples_reach(error, tolerance, step) -> None:
    from hybrid.geometry import wrap_pi
    from hybrid.synthesis import LATTICE_HEADINGS, heading_lattice

    final, turns = heading_lattice(np.array([error]), tolerance, step)
    ok = np.isfinite(final[:, 0])
    if np.isnan(turns[ok, 0]).any():  # the step jumps the window: aim at the goal's heading
        assert step > 2 * tolerance and final[ok, 0].tolist() == [0.0]
        return
    assert (np.abs(final[ok, 0]) <= tolerance).all()
    assert (turns[ok, 0] >= 0).all() and (turns[ok, 0] == np.round(turns[ok, 0])).all()
    np.testing.assert_allclose(wrap_pi(error - turns[ok, 0] * step - final[ok, 0]), 0.0,
                               atol=1e-9)
    assert final.shape[0] <= 2 * LATTICE_HEADINGS
    if math.floor(2.0 * tolerance / step) + 1 <= LATTICE_HEADINGS:  # not thinned: all of it
        ks = np.arange(math.ceil((abs(error) + 2 * math.pi + tolerance) / step) + 1)
        inside = np.abs(wrap_pi(error - ks * step)) <= tolerance * (1 - 1e-9)
        first_loop = ks[inside][ks[inside] * step <= wrap_pi(error) + 2 * math.pi + tolerance]
        assert set(first_loop.tolist()) <= set(turns[ok, 0].tolist())


def test_a_line_turn_line_time_is_a_path_that_enters_the_disc() -> None:
    # walk the path it times: its first line, k samples of R, then the last line
    from hybrid.synthesis import line_turn_line

    rng = np.random.default_rng(3)
    s, v = rng.uniform(0.5, 8.0, 2000), rng.uniform(-math.pi, math.pi, 2000)
    turns = rng.integers(0, 60, (1, 2000)).astype(float)
    time, first = (x[0] for x in line_turn_line(s, v, turns, DT, PAPER_MODES, RHO))
    found = np.isfinite(time)
    assert 0.5 < found.mean() < 1.0  # most, not all: k = 0 cannot move its line sideways
    forward, backward, right = PAPER_MODES
    for i in np.flatnonzero(found):
        line = forward if first[i] >= 0 else backward
        pose = propagate(np.array([0.0, 0.0, v[i]]), line.u1, 0.0, first[i] / line.u1)
        for _ in range(int(turns[0, i])):
            pose = propagate(pose, right.u1, right.u2, DT)
        rest = time[i] - turns[0, i] * DT - first[i] / line.u1
        assert rest >= -1e-9
        ahead = (s[i] - pose[0]) * math.cos(pose[2]) - pose[1] * math.sin(pose[2])
        last = forward if ahead > 0 else backward
        end = propagate(pose, last.u1, 0.0, rest)
        # into the disc with the margin of half a step (the rest of it: k samples' drift)
        assert math.hypot(end[0] - s[i], end[1]) <= RHO - 0.5 * abs(last.u1) * DT + 1e-9


def test_threshold_layouts_refuse_a_goal_heading() -> None:
    with pytest.raises(ValueError, match="'rsminus' steers to points, not headings"):
        simulate(paper_controller(layout="rsminus"), None, Campaign((0, 0, 0), (5, 0, 1.0)))
    with pytest.raises(ValueError, match="steers to points"):
        paper_controller().check_goal_heading(np.array([np.nan, 0.3]))


def test_a_heading_window_narrower_than_a_sample_of_r_is_refused() -> None:
    # one R sample turns 0.37/15 rad = 1.41 deg: a window of +-0.5 deg is stepped over
    narrow = SYNTHESIS.replace(heading_tolerance=math.radians(0.5))
    with pytest.raises(ValueError, match=r"heading_tolerance 0.5 deg is less than half the "
                                         r"turn of one sample of R \(1.41 deg"):
        simulate(narrow, None, Campaign((0, 0, 0), (5, 0, 1.0)))
    simulate(narrow, None, Campaign((0, 0, 0), (5, 0)))  # a point goal does not need it
    assert SYNTHESIS.replace(heading_tolerance=math.radians(0.71)).steers_headings


def test_the_heading_error_is_observed_and_the_tolerance_is_in_the_file(tmp_path) -> None:
    obs = SYNTHESIS.observe(np.array([[0.0, 0.0, 3.0]]), (5.0, 0.0), 5.0, -3.0)
    assert obs.heading_error[0] == pytest.approx(6.0 - 2 * math.pi)
    assert SYNTHESIS.observe(np.zeros((1, 3)), (5.0, 0.0), 5.0).heading_error is None
    # the default tolerance leaves a file (and its hash) as it was; another is stored
    assert "heading_tolerance" not in SYNTHESIS.content()
    strict = SYNTHESIS.replace(heading_tolerance=math.radians(2.0))
    back = load_controller(save_controller(strict, tmp_path / "strict.toml"))
    assert back.heading_tolerance == strict.heading_tolerance
    assert back.content_hash == strict.content_hash != SYNTHESIS.content_hash
    with pytest.raises(ValueError, match="heading_tolerance"):
        SYNTHESIS.replace(heading_tolerance=0.0)


def test_a_pose_study_replays_with_its_heading() -> None:
    from hybrid.disc_goals import time_to_pose

    study = run_optimality(SYNTHESIS, starts=12, seed=1, pose=True)
    np.testing.assert_allclose(study.optimal, time_to_pose(study.v, study.phi, study.d))
    worst = study.to_dict(worst=1)["worst"][0]
    goal = (worst["d"], 0.0, math.radians(worst["phi_deg"]))
    assert f",{worst['phi_deg']:.6f} --runs 1" in worst["replay"]
    one = simulate(SYNTHESIS, None, Campaign((0.0, 0.0, math.radians(worst["v_deg"])), goal,
                                             time_limit=study.config["time_limit"]))
    assert one.time_to_reach[0] == pytest.approx(worst["time_s"], abs=1e-9, nan_ok=True)
    assert np.mean(np.isfinite(study.time)) >= 0.9 and np.nanmedian(study.ratio) <= 1.05


def test_waypoints_with_headings_are_passed_at_them() -> None:
    # the maze with a heading at each goal: every waypoint is passed within the tolerance
    # (the run moves on only then), and it takes longer than the same maze without them
    waypoints = [(0.5, 4.0, 0.0), (4.5, 4.5, -math.pi / 2)]
    start, goal = (0.0, 0.0, math.pi / 2), (6.0, 0.5, -math.pi / 2)
    res = simulate(SYNTHESIS, None, Campaign(start, goal, waypoints=waypoints, record_runs=1,
                                             record_every=1))
    free = simulate(SYNTHESIS, None, Campaign(start, goal[:2],
                                              waypoints=[w[:2] for w in waypoints]))
    assert res.reached[0] and res.waypoints_reached[0] == 3
    assert res.time_to_reach[0] > free.time_to_reach[0]
    assert Campaign(start, goal, waypoints=[(0.5, 4.0), (4.5, 4.5, 1.0)]).mission.headings \
        .tolist()[1:] == [1.0, -math.pi / 2]
    with pytest.raises(ValueError, match="steers to points"):
        simulate(paper_controller(layout="rsminus"), None,
                 Campaign(start, goal[:2], waypoints=waypoints))
