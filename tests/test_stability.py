"""Stability study, batched campaigns and robustness cases."""

from __future__ import annotations

import io
import itertools
import json
import math
from contextlib import redirect_stdout

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.batchsim import NoiseGroup, simulate_groups
from analysis.robustness import (
    ROBUSTNESS_CASES,
    RobustnessCase,
    mismatched_plant,
    run_case,
)
from analysis.stability import (
    PAPER_SCENARIO,
    NoiseCondition,
    Scenario,
    condition_seed,
    run_condition,
    run_stability,
    trajectory_domain,
)
from hybrid.cli import main
from hybrid.controller import paper_controller
from hybrid.simulate import simulate, state_noise, stream_key

START = (0.0, 0.0, math.pi / 6)
GOAL = (10.0, 0.0)
LIMIT = PAPER_SCENARIO.limit


def _reference_delayed(ctrl, latency, noise, amplitude, seed, run):
    """One run in a scalar loop with an explicit list of past poses (independent reference)."""
    key = stream_key(seed)
    dt = ctrl.sample_time
    n_steps = math.ceil(LIMIT / dt - 1e-9)
    poses = [np.array(START)]
    s0 = math.hypot(GOAL[0] - START[0], GOAL[1] - START[1])
    prev = None
    modes: list[str] = []
    vel = {n: (m.u1, m.u2) for n, m in ctrl.modes.items()}
    for k in range(n_steps + 1):
        seen = poses[max(k - latency, 0)]
        obs = ctrl.observe(seen[None, :], np.array(GOAL), np.array([s0]))
        mode = str(ctrl.select(obs, None if prev is None else np.array([prev]))[0])
        if mode == "DONE":
            return k * dt, modes
        if k == n_steps:
            return math.nan, modes
        modes.append(mode)
        prev = mode
        x, y, th = poses[-1]
        u1, u2 = vel.get(mode, (0.0, 0.0))
        new = np.array([x + u1 * math.cos(th) * dt, y + u1 * math.sin(th) * dt, th + u2 * dt])
        if noise != "none":
            new = new + amplitude * state_noise(key, [run], k, noise)[0]
        poses.append(new)
    return math.nan, modes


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
    lambda: mismatched_plant(paper_controller(), speed=0.0),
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


@pytest.mark.parametrize("layout", ["paper", "rsminus"])
def test_batched_groups_reproduce_simulate_run_by_run(layout):
    ctrl = paper_controller(layout=layout)
    groups = [NoiseGroup("gauss", 0.03, 11), NoiseGroup("uniform", 0.01, 12),
              NoiseGroup("none", 0.0, 13)]
    batched = simulate_groups(ctrl, START, GOAL, groups, runs=40, time_limit=LIMIT)
    for res, g in zip(batched, groups, strict=True):
        ref = simulate(ctrl, START, GOAL, runs=40, noise=g.noise, amplitude=g.amplitude,
                       seed=g.seed, time_limit=LIMIT)
        assert np.array_equal(res.reached, ref.reached)
        assert np.array_equal(res.time_to_reach, ref.time_to_reach, equal_nan=True)
        assert np.array_equal(res.switches, ref.switches)
        np.testing.assert_allclose(res.path_length, ref.path_length, rtol=1e-12)
        np.testing.assert_array_equal(res.final_pose, ref.final_pose)


@pytest.mark.parametrize("latency", [1, 3])
def test_delayed_observation_matches_scalar_reference(latency):
    ctrl = paper_controller(layout="rsminus")
    res = simulate_groups(ctrl, START, GOAL, [NoiseGroup("gauss", 0.02, 7)], runs=4,
                          time_limit=LIMIT, latency=latency)[0]
    for run in range(4):
        t, modes = _reference_delayed(ctrl, latency, "gauss", 0.02, 7, run)
        switches = sum(1 for a, b in itertools.pairwise(modes) if a != b)
        assert res.time_to_reach[run] == pytest.approx(t, nan_ok=True)
        assert res.switches[run] == switches


def test_speed_mismatch_scales_the_noise_free_time():
    # Scaling every velocity by f traverses the same curves f times faster; with a
    # 1/15 s sample the reach time scales by 1/f to within a few samples.
    ctrl = paper_controller(layout="rsminus")
    nominal = simulate(ctrl, START, GOAL, time_limit=LIMIT).time_to_reach[0]
    for f in (0.8, 1.2):
        plant = mismatched_plant(ctrl, speed=f)
        t = simulate(plant, START, GOAL, time_limit=LIMIT).time_to_reach[0]
        assert abs(t * f - nominal) < 3 * ctrl.sample_time


def test_rmin_mismatch_changes_only_the_arc_radius():
    ctrl = paper_controller()
    plant = mismatched_plant(ctrl, rmin=1.2)
    r = plant.modes["R"]
    assert r.u1 / abs(r.u2) == pytest.approx(1.2 * ctrl.modes["R"].u1 / abs(ctrl.modes["R"].u2))
    assert plant.modes["S+"].u1 == ctrl.modes["S+"].u1
    assert plant.layout == ctrl.layout and plant.schedule == ctrl.schedule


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
