"""Tests of hybrid.simulate, with python-control as the independent reference."""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from hybrid.controller import paper_controller
from hybrid.simulate import (
    Kick,
    default_time_limit,
    simulate,
    state_noise,
    stream_key,
    wilson_interval,
)

GOAL = (10.0, 0.0)
#: Initial headings spanning the four quadrants (paper §V-A), goal straight along +x.
QUADRANTS = (math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4)


@pytest.mark.parametrize("layout", ["rsminus", "forward"])
@pytest.mark.parametrize("integrator", ["euler", "exact"])
@pytest.mark.parametrize("theta", QUADRANTS)
def test_noise_free_runs_from_every_quadrant_reach(layout, integrator, theta) -> None:
    ctrl = paper_controller(layout=layout)
    result = simulate(ctrl, [0.0, 0.0, theta], GOAL, integrator=integrator)
    assert result.reached.all()
    # It cannot be faster than driving straight to the goal radius at top speed.
    fastest = (10.0 - ctrl.goal_radius) / max(abs(m.u1) for m in ctrl.modes.values())
    assert result.time_to_reach[0] >= fastest - ctrl.sample_time
    assert result.path_length[0] >= 10.0 - ctrl.goal_radius - 1e-9
    assert math.hypot(*(result.final_pose[0, :2] - GOAL)) <= ctrl.goal_radius


@pytest.mark.parametrize("theta", QUADRANTS[:2])
def test_paper_layout_reaches_when_the_goal_starts_on_the_right(theta) -> None:
    assert simulate(paper_controller(), [0.0, 0.0, theta], GOAL).reached.all()


@pytest.mark.parametrize("theta", QUADRANTS[2:])
def test_paper_layout_deadlocks_when_the_goal_starts_on_the_left(theta) -> None:
    # Read literally, Table III backs up (S-) until v = -v_t and then dithers S+/S-
    # along the heading line: both modes move along the same line, so the net
    # progress is zero, the heading never changes, and the goal is never reached.
    result = simulate(paper_controller(), [0.0, 0.0, theta], GOAL, time_limit=300.0)
    assert not result.reached.any()
    assert result.final_pose[0, 2] == pytest.approx(theta, abs=1e-12)
    assert result.path_length[0] > 50.0
    assert result.switches[0] > 500


def test_rsminus_uses_backward_motion_like_rs_minus() -> None:
    # Heading 5pi/4: the back points 45 deg right of the goal -> turn right until the
    # back faces the goal, then S-; the robot ends up moving backwards.
    ctrl = paper_controller(layout="rsminus")
    result = simulate(ctrl, [0.0, 0.0, 5 * math.pi / 4], GOAL, record_every=1, record_runs=1)
    modes = [m for m in result.trajectory_modes[0] if m]
    assert modes[0] == "R" and modes.count("S-") > modes.count("S+")
    assert result.reached[0]


def test_hysteresis_reduces_chatter_and_still_reaches() -> None:
    plain = simulate(paper_controller(layout="rsminus"), [0, 0, math.pi / 6], GOAL)
    held = simulate(paper_controller(layout="rsminus", hysteresis=0.05), [0, 0, math.pi / 6],
                    GOAL)
    assert plain.reached.all() and held.reached.all()
    assert held.switches[0] < plain.switches[0]


# ----------------------------------------------------------------- python-control


def test_cross_check_discrete_closed_loop_with_python_control() -> None:
    """Eq. (20) with noise: our simulator vs control.input_output_response on the
    interconnected nlsys (plant + the same law), fed the same noise.  Tolerance on
    every pose up to the reach time: 1e-9."""
    from analysis.iosys import closed_loop, run_closed_loop

    ctrl = paper_controller(layout="rsminus")
    start, a, seed = [0.0, 0.0, 2.0], 0.02, 11
    ours = simulate(ctrl, start, GOAL, runs=3, noise="gauss", amplitude=a, seed=seed,
                    record_every=1, record_runs=3)
    key = stream_key(seed)
    for run in (1,):   # the shortest of the three (python-control is slow)
        assert ours.reached[run]
        n = round(ours.time_to_reach[run] / ctrl.sample_time)
        noise = np.vstack([a * state_noise(key, [run], k, "gauss") for k in range(n)])
        ref = run_closed_loop(closed_loop(ctrl, GOAL, 10.0), start, noise, ctrl.sample_time)
        assert np.max(np.abs(ref - ours.trajectory[run, : n + 1])) < 1e-9


def test_cross_check_exact_arcs_with_python_control_ode() -> None:
    """Exact-arc ZOH vs python-control's continuous nlsys integrated by solve_ivp over
    each sample: same mode sequence, poses within 1e-7 (R_min units, rad)."""
    from analysis.iosys import run_sampled

    ctrl = paper_controller(layout="rsminus")
    start = [0.0, 0.0, 4.0]
    ours = simulate(ctrl, start, GOAL, integrator="exact", record_every=1, record_runs=1)
    n = round(ours.time_to_reach[0] / ctrl.sample_time)
    poses, modes = run_sampled(ctrl, start, GOAL, n + 5)
    assert modes[-1] == "DONE" and len(modes) == n + 1
    assert list(modes) == list(ours.trajectory_modes[0, : n + 1])
    assert np.max(np.abs(poses - ours.trajectory[0, : n + 1])) < 1e-7


# --------------------------------------------------------------------- noise/CRN


def test_gaussian_noise_statistics() -> None:
    z = np.vstack([state_noise(99, np.arange(4000), k, "gauss") for k in range(5)])
    for col in z.T:
        assert stats.kstest(col, "norm").pvalue > 1e-4
    assert np.max(np.abs(np.corrcoef(z.T) - np.eye(3))) < 0.03


def test_uniform_noise_statistics() -> None:
    u = state_noise(5, np.arange(20000), 3, "uniform")
    assert u.min() >= -1.0 and u.max() < 1.0
    for col in u.T:
        assert stats.kstest(col, "uniform", args=(-1, 2)).pvalue > 1e-4


def test_noise_is_a_function_of_key_run_and_step() -> None:
    full = state_noise(7, np.arange(50), 12, "gauss")
    assert np.array_equal(state_noise(7, [31, 4], 12, "gauss"), full[[31, 4]])
    assert not np.allclose(state_noise(7, np.arange(50), 13, "gauss"), full)
    assert not np.allclose(state_noise(8, np.arange(50), 12, "gauss"), full)


def test_common_random_numbers_across_campaign_sizes() -> None:
    ctrl = paper_controller(layout="rsminus")
    small = simulate(ctrl, [0, 0, 1.0], GOAL, runs=5, noise="gauss", amplitude=0.02, seed=3)
    large = simulate(ctrl, [0, 0, 1.0], GOAL, runs=40, noise="gauss", amplitude=0.02, seed=3)
    assert np.array_equal(small.time_to_reach, large.time_to_reach[:5], equal_nan=True)
    assert np.array_equal(small.final_pose, large.final_pose[:5])
    other = simulate(ctrl, [0, 0, 1.0], GOAL, runs=5, noise="gauss", amplitude=0.02, seed=4)
    assert not np.array_equal(other.final_pose, small.final_pose)


def test_generator_seed_is_accepted_and_reproducible() -> None:
    ctrl = paper_controller()
    a = simulate(ctrl, [0, 0, 0.5], GOAL, runs=3, noise="uniform", amplitude=0.01,
                 seed=np.random.default_rng(1), time_limit=20.0)
    b = simulate(ctrl, [0, 0, 0.5], GOAL, runs=3, noise="uniform", amplitude=0.01,
                 seed=np.random.default_rng(1), time_limit=20.0)
    assert np.array_equal(a.final_pose, b.final_pose)


# --------------------------------------------------------------- disturbances


def test_wind_kick_is_recovered_from() -> None:
    ctrl = paper_controller(layout="rsminus")
    calm = simulate(ctrl, [0, 0, math.pi / 6], GOAL)
    gust = Kick(time=8.0, dx=0.5, dy=1.5, dtheta=math.radians(170))
    windy = simulate(ctrl, [0, 0, math.pi / 6], GOAL, kicks=[gust], record_every=1,
                     record_runs=1)
    assert windy.reached.all()
    assert windy.time_to_reach[0] > calm.time_to_reach[0]
    k = math.floor(8.0 / ctrl.sample_time + 1e-9)
    jump = windy.trajectory[0, k + 1] - windy.trajectory[0, k]
    assert jump[1] == pytest.approx(1.5 + 0.37 * ctrl.sample_time * math.sin(
        windy.trajectory[0, k, 2]), abs=1e-12)


def test_constant_drift_is_integrated() -> None:
    ctrl = paper_controller(layout="rsminus")
    still = paper_controller(layout="rsminus")
    drift = (0.0, 0.05)
    moved = simulate(ctrl, [0, 0, 0], GOAL, drift=drift, record_every=1, record_runs=1)
    plain = simulate(still, [0, 0, 0], GOAL, record_every=1, record_runs=1)
    assert moved.reached.all()
    # Heading 0, goal ahead: first step is S+ in both; drift adds vy * dt.
    dy = moved.trajectory[0, 1, 1] - plain.trajectory[0, 1, 1]
    assert dy == pytest.approx(0.05 * ctrl.sample_time)


def test_waypoint_mission_visits_each_goal_in_order() -> None:
    ctrl = paper_controller(layout="rsminus")
    waypoints = [(3.0, 3.0), (6.0, -3.0)]
    result = simulate(ctrl, [0, 0, 0], GOAL, waypoints=waypoints, record_every=1,
                      record_runs=1)
    assert result.reached.all() and result.waypoints_reached[0] == 3
    traj = result.trajectory[0]
    traj = traj[np.isfinite(traj[:, 0])]
    firsts = []
    for goal in (*waypoints, GOAL):
        dist = np.hypot(traj[:, 0] - goal[0], traj[:, 1] - goal[1])
        assert dist.min() <= ctrl.goal_radius
        firsts.append(int(np.argmax(dist <= ctrl.goal_radius)))
    assert firsts == sorted(firsts)


# ------------------------------------------------------------- results, options


def test_result_summary_and_limits() -> None:
    ctrl = paper_controller()
    result = simulate(ctrl, [0, 0, math.pi / 6], GOAL, runs=50, noise="gauss", amplitude=0.03,
                      seed=0, time_limit=60.0)
    assert result.steps <= math.ceil(60.0 / ctrl.sample_time)
    assert np.all(np.isnan(result.time_to_reach[~result.reached]))
    assert np.all(result.time_to_reach[result.reached] <= 60.0)
    d = result.to_dict(per_run=True)
    json.dumps(d, allow_nan=False)
    assert d["runs"] == 50 and d["reach_rate"] == pytest.approx(result.reached.mean())
    assert d["reach_rate_ci"][0] <= d["reach_rate"] <= d["reach_rate_ci"][1]


def test_default_time_limit_formula() -> None:
    from hybrid.automaton import Mission

    ctrl = paper_controller()
    limit = default_time_limit(ctrl, [0, 0], Mission(np.array([GOAL])))
    assert limit == pytest.approx(4 * (10 / 0.37 + 2 * math.pi / 0.37))


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 3000), st.data())
def test_wilson_interval_matches_scipy(n, data) -> None:
    k = data.draw(st.integers(0, n))
    lo, hi = wilson_interval(k, n)
    ref = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert lo == pytest.approx(ref.low, abs=1e-9) and hi == pytest.approx(ref.high, abs=1e-9)


@pytest.mark.parametrize("kwargs, field", [
    ({"noise": "pink"}, "noise"), ({"integrator": "rk4"}, "integrator"), ({"runs": 0}, "runs"),
    ({"amplitude": -1.0}, "amplitude"), ({"time_limit": 0.0}, "time_limit"),
    ({"drift": (1, 2, 3)}, "drift"), ({"waypoints": [[np.nan, 0]]}, "waypoints"),
])
def test_bad_options_are_rejected(kwargs, field) -> None:
    with pytest.raises(ValueError, match=field):
        simulate(paper_controller(), [0, 0, 0], GOAL, **kwargs)


def test_bad_start_and_goal() -> None:
    with pytest.raises(ValueError, match="start"):
        simulate(paper_controller(), [0, 0], GOAL)
    with pytest.raises(ValueError, match="goal"):
        simulate(paper_controller(), [0, 0, 0], [1, 2, 3])
    with pytest.raises(ValueError, match=r"kick\.time"):
        Kick(time=-1.0)


def test_cli_json_keys_exactly() -> None:
    from analysis.simulate_cli import JSON_KEYS
    from hybrid.cli import main

    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["simulate", "--start", "0,0,0.5236", "--goal", "10,0", "--runs", "20",
                     "--layout", "rsminus", "--json"])
    assert code == 0
    out = json.loads(buf.getvalue())
    assert tuple(out) == JSON_KEYS
    assert set(JSON_KEYS) == {"runs", "reach_rate", "reach_rate_ci", "mean_time",
                              "mean_switches", "layout", "goal_radius", "time_limit"}
    assert out["runs"] == 20 and out["layout"] == "rsminus"


def test_cli_controller_file_and_plot(tmp_path) -> None:
    from hybrid.cli import main
    from hybrid.controller import save_controller

    path = save_controller(paper_controller(layout="forward"), tmp_path / "c.toml")
    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["simulate", "--start", "0,0,30", "--deg", "--goal", "10,0", "--runs", "10",
                     "--controller", str(path), "--goal-radius", "0.4",
                     "--plot", str(tmp_path / "f.png")])
    assert code == 0
    text = buf.getvalue()
    assert "layout        forward" in text and "goal radius   0.4" in text
    assert (tmp_path / "f.png").stat().st_size > 1000


def test_evidence_record_goes_into_a_controller_file(tmp_path) -> None:
    from hybrid.controller import load_controller, save_controller

    ctrl = paper_controller(layout="rsminus")
    result = simulate(ctrl, [0, 0, 0.5], GOAL, runs=30, noise="gauss", amplitude=0.02, seed=9)
    record = result.to_evidence()
    assert record["value"] == result.reach_rate and record["runs"] == 30
    with_evidence = ctrl.replace(evidence=(record,))
    back = load_controller(save_controller(with_evidence, tmp_path / "c.toml"))
    assert back.evidence[0]["conditions"]["amplitude"] == 0.02
    assert back.evidence[0]["ci"] == list(result.reach_rate_ci)


def test_model_layer_imports_no_plotting_or_control() -> None:
    import subprocess
    import sys

    code = ("import sys, hybrid.simulate, hybrid.controller; "
            "bad = [m for m in ('matplotlib', 'control', 'analysis', 'hardware', 'scipy') "
            "if m in sys.modules]; print(bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_cli_layout_choices_are_the_builtin_layouts() -> None:
    from analysis.simulate_cli import LAYOUT_NAMES
    from hybrid.guards import LAYOUTS

    assert set(LAYOUT_NAMES) == set(LAYOUTS)
