"""Stability study and robustness cases."""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.robustness import ROBUSTNESS_CASES, RobustnessCase, case_robot, run_case
from analysis.stability import (
    PAPER_SCENARIO,
    NoiseCondition,
    Scenario,
    condition_seed,
    run_condition,
    run_stability,
)
from analysis.trajectory_domain import trajectory_domain
from hybrid.cli import main
from hybrid.controller import paper_controller
from hybrid.robot import nominal_robot
from hybrid.simulate import Campaign, simulate

START = (0.0, 0.0, math.pi / 6)
GOAL = (10.0, 0.0)
LIMIT = PAPER_SCENARIO.limit


def test_paper_time_limit_is_stated_formula():
    # 4 * (d / slowest speed + one full turn at the slowest yaw rate), paper modes, d = 10.
    assert PAPER_SCENARIO.limit == pytest.approx(4 * (10 / 0.37 + 2 * math.pi / 0.37))
    assert PAPER_SCENARIO.to_dict()["start"] == pytest.approx([0.0, 0.0, math.pi / 6])


@given(st.integers(0, 2**32), st.integers(0, 5), st.integers(0, 50))
@settings(max_examples=50, deadline=None)
def test_condition_seeds_are_deterministic_and_distinct(seed, role, index):
    a = condition_seed(seed, role, index)
    assert a == condition_seed(seed, role, index)
    assert a != condition_seed(seed, role + 1, index)
    assert a != condition_seed(seed, role, index + 1)
    assert 0 <= a < 2**64


@pytest.mark.parametrize("bad", [
    lambda: condition_seed(-1, 0, 0),
    lambda: NoiseCondition("pink", 0.01),
    lambda: NoiseCondition("gauss", -0.1),
    lambda: NoiseCondition("gauss", math.nan),
    lambda: Scenario(start=(0.0, math.inf, 0.0)),
    lambda: Scenario(time_limit=0.0),
    lambda: run_stability(paper_controller(), runs=0),
    lambda: RobustnessCase("x", "latency", 1.5),
    lambda: nominal_robot(paper_controller()).scaled(speed=0.0),
])
def test_bad_input_is_rejected(bad):
    with pytest.raises(ValueError):
        bad()


def test_reach_rate_falls_with_amplitude_beyond_ci():
    study = run_stability(paper_controller(), runs=300, seed=1,
                          conditions=(NoiseCondition("gauss", 0.01), NoiseCondition("gauss", 0.05)))
    low, high = study.rows
    assert high.ci[1] < low.ci[0]
    for row in study.rows:
        assert row.ci[0] <= row.reach_rate <= row.ci[1]
        assert row.reached == round(row.reach_rate * row.runs)


def test_common_random_numbers_across_controllers():
    # "forward" and "rsminus" choose the same mode unless |v| >= pi - v_t (goal behind),
    # (about half of the runs from (0, 0, pi/6) under small noise never see it): with
    # common random numbers those runs are identical in both campaigns, to the last bit
    # of the path length; with another seed no run is.
    cond = NoiseCondition("gauss", 0.01)
    fwd = run_condition(paper_controller(layout="forward"), PAPER_SCENARIO, cond, 100, 5)
    rsm = run_condition(paper_controller(layout="rsminus"), PAPER_SCENARIO, cond, 100, 5)
    other = run_condition(paper_controller(layout="rsminus"), PAPER_SCENARIO, cond, 100, 6)
    assert np.mean(fwd.path_length == rsm.path_length) > 0.3
    assert not np.any(fwd.path_length == other.path_length)
    study = run_stability(paper_controller(), runs=10, seed=3, conditions=(cond,))
    assert study.rows[0].seed == condition_seed(3, 2, 0)


@pytest.mark.parametrize("latency", [1, 3])
def test_latency_executes_the_command_of_l_samples_ago(latency):
    # Noise-free, exact arcs: the heading change over sample k is the yaw rate of the
    # mode chosen at sample k - latency (zero before the first command arrives).
    ctrl = paper_controller(layout="rsminus")
    robot = case_robot(nominal_robot(ctrl, integrator="exact"),
                       RobustnessCase("late", "latency", latency))
    res = simulate(ctrl, robot, Campaign(START, GOAL, time_limit=LIMIT, record_every=1,
                                         record_runs=1))
    assert res.reached.all()
    modes = res.trajectory_modes[0]
    n = round(res.time_to_reach[0] / ctrl.sample_time)
    turn = np.diff(res.trajectory[0, : n + 1, 2])
    rate = {name: m.u2 for name, m in ctrl.modes.items()}
    expected = [0.0 if k < latency else rate[modes[k - latency]] * ctrl.sample_time
                for k in range(n)]
    np.testing.assert_allclose(turn, expected, atol=1e-12)


def test_speed_mismatch_scales_the_noise_free_time():
    # Scaling every velocity by f traverses the same curves f times faster; with a
    # 1/15 s sample the reach time scales by 1/f to within a few samples.
    ctrl = paper_controller(layout="rsminus")
    camp = Campaign(START, GOAL, time_limit=LIMIT)
    nominal = simulate(ctrl, None, camp).time_to_reach[0]
    for f in (0.8, 1.2):
        robot = case_robot(nominal_robot(ctrl), RobustnessCase("s", "speed", f))
        t = simulate(ctrl, robot, camp).time_to_reach[0]
        assert abs(t * f - nominal) < 3 * ctrl.sample_time


def test_wind_kick_cases_reach_noise_free_with_rsminus():
    ctrl = paper_controller(layout="rsminus")
    for case in ROBUSTNESS_CASES:
        row = run_case(ctrl, case, runs=4, seed=0, noise=NoiseCondition("none", 0.0))
        assert row.reach_rate == 1.0, case.name


def test_domain_covers_recorded_reaching_runs_and_grows_with_noise():
    ctrl = paper_controller(layout="rsminus")
    nominal = run_condition(ctrl, PAPER_SCENARIO, NoiseCondition("none", 0.0), 1, 0,
                            record_runs=1, record_every=1)
    areas = []
    for amp in (0.01, 0.03):
        cond = NoiseCondition("gauss", amp)
        res = run_condition(ctrl, PAPER_SCENARIO, cond, 150, 2, record_runs=150)
        dom = trajectory_domain(res, nominal, cond, cell=0.1)
        pts = res.trajectory[res.reached[:150]].reshape(-1, 3)
        pts = pts[np.isfinite(pts).all(axis=1)]
        idx = np.floor((pts[:, :2] - np.array(dom.origin)) / dom.cell).astype(int)
        assert dom.occupied[idx[:, 0], idx[:, 1]].all()
        areas.append(dom.area)
    assert areas[1] > 1.5 * areas[0]


def test_stability_command_json():
    out = io.StringIO()
    with redirect_stdout(out):
        code = main(["stability", "--layout", "rsminus", "--runs", "20", "--workers", "1",
                     "--json"])
    assert code == 0
    data = json.loads(out.getvalue())
    assert data["layout"] == "rsminus"
    assert [(r["noise"], r["amplitude"]) for r in data["rates"]] == [
        ("gauss", 0.01), ("gauss", 0.02), ("gauss", 0.03), ("gauss", 0.04), ("gauss", 0.05),
        ("uniform", 0.01)]
    for r in data["rates"]:
        assert r["ci"][0] <= r["reach_rate"] <= r["ci"][1]
    assert data["assumptions"]["goal_radius"] == 0.25


def test_stability_command_on_a_robot_file(tmp_path):
    robot = tmp_path / "late.toml"
    with redirect_stdout(io.StringIO()):
        assert main(["robot", "--out", str(robot), "--latency", "2"]) == 0
    out = io.StringIO()
    with redirect_stdout(out):
        code = main(["stability", "--layout", "rsminus", "--runs", "20", "--workers", "1",
                     "--robot", str(robot), "--json"])
    assert code == 0
    data = json.loads(out.getvalue())
    assert data["robot"]["path"] == str(robot)
    assert data["assumptions"]["latency_frames"] == 2


@pytest.mark.slow
def test_full_paper_study_with_figures(tmp_path):
    out = io.StringIO()
    with redirect_stdout(out):
        code = main(["stability", "--layout", "all", "--runs", "5000", "--out", str(tmp_path),
                     "--json"])
    assert code == 0
    data = json.loads(out.getvalue())
    assert len(data["studies"]) == 3
    assert (tmp_path / "fig9c.png").exists() and (tmp_path / "stability.json").exists()
