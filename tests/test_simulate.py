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
from hybrid.loop import Mission
from hybrid.noise import state_noise, stream_key
from hybrid.results import wilson_interval
from hybrid.robot import Disturbance, Kick, nominal_robot
from hybrid.simulate import (
    Campaign,
    default_time_limit,
    noise_table,
    simulate,
    simulate_batch,
)

GOAL = (10.0, 0.0)


def sim(ctrl, start, goal=GOAL, *, noise="none", amplitude=0.0, integrator="euler",
        kicks=(), drift=(0.0, 0.0), latency=0, **campaign):
    """simulate() on the controller's nominal robot with the given plant options."""
    robot = nominal_robot(ctrl, noise=noise, amplitude=amplitude, integrator=integrator,
                          disturbance=Disturbance(tuple(kicks), drift), latency_frames=latency)
    return simulate(ctrl, robot, Campaign(start, goal, **campaign))
#: Initial headings spanning the four quadrants (paper §V-A), goal straight along +x.
QUADRANTS = (math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4)


@pytest.mark.parametrize("layout", ["rsminus", "forward"])
@pytest.mark.parametrize("integrator", ["euler", "exact"])
@pytest.mark.parametrize("theta", QUADRANTS)
def test_noise_free_runs_from_every_quadrant_reach(layout, integrator, theta) -> None:
    ctrl = paper_controller(layout=layout)
    result = sim(ctrl, [0.0, 0.0, theta], GOAL, integrator=integrator)
    assert result.reached.all()
    # It cannot be faster than driving straight to the goal radius at top speed.
    fastest = (10.0 - ctrl.goal_radius) / max(abs(m.u1) for m in ctrl.modes.values())
    assert result.time_to_reach[0] >= fastest - ctrl.sample_time
    assert result.path_length[0] >= 10.0 - ctrl.goal_radius - 1e-9
    assert math.hypot(*(result.final_pose[0, :2] - GOAL)) <= ctrl.goal_radius


@pytest.mark.parametrize("theta", QUADRANTS[:2])
def test_paper_layout_reaches_when_the_goal_starts_on_the_right(theta) -> None:
    assert sim(paper_controller(), [0.0, 0.0, theta], GOAL).reached.all()


@pytest.mark.parametrize("theta", QUADRANTS[2:])
def test_paper_layout_deadlocks_when_the_goal_starts_on_the_left(theta) -> None:
    # Read literally, Table III backs up (S-) until v = -v_t and then dithers S+/S-
    # along the heading line: both modes move along the same line, so the net
    # progress is zero, the heading never changes, and the goal is never reached.
    result = sim(paper_controller(), [0.0, 0.0, theta], GOAL, time_limit=300.0)
    assert not result.reached.any()
    assert result.final_pose[0, 2] == pytest.approx(theta, abs=1e-12)
    assert result.path_length[0] > 50.0
    assert result.switches[0] > 500


def test_rsminus_uses_backward_motion_like_rs_minus() -> None:
    # Heading 5pi/4: the back points 45 deg right of the goal -> turn right until the
    # back faces the goal, then S-; the robot ends up moving backwards.
    ctrl = paper_controller(layout="rsminus")
    result = sim(ctrl, [0.0, 0.0, 5 * math.pi / 4], GOAL, record_every=1, record_runs=1)
    modes = [m for m in result.trajectory_modes[0] if m]
    assert modes[0] == "R" and modes.count("S-") > modes.count("S+")
    assert result.reached[0]


def test_hysteresis_reduces_chatter_and_still_reaches() -> None:
    plain = sim(paper_controller(layout="rsminus"), [0, 0, math.pi / 6], GOAL)
    held = sim(paper_controller(layout="rsminus", hysteresis=0.05), [0, 0, math.pi / 6],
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
    ours = sim(ctrl, start, GOAL, runs=3, noise="gauss", amplitude=a, seed=seed,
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
    ours = sim(ctrl, start, GOAL, integrator="exact", record_every=1, record_runs=1)
    n = round(ours.time_to_reach[0] / ctrl.sample_time)
    poses, modes = run_sampled(ctrl, start, GOAL, n + 5)
    assert modes[-1] == "DONE" and len(modes) == n + 1
    assert list(modes) == list(ours.trajectory_modes[0, : n + 1])
    assert np.max(np.abs(poses - ours.trajectory[0, : n + 1])) < 1e-7


# --------------------------------------------------------------------- noise/CRN


def test_common_random_numbers_across_campaign_sizes() -> None:
    ctrl = paper_controller(layout="rsminus")
    small = sim(ctrl, [0, 0, 1.0], GOAL, runs=5, noise="gauss", amplitude=0.02, seed=3)
    large = sim(ctrl, [0, 0, 1.0], GOAL, runs=40, noise="gauss", amplitude=0.02, seed=3)
    assert np.array_equal(small.time_to_reach, large.time_to_reach[:5], equal_nan=True)
    assert np.array_equal(small.final_pose, large.final_pose[:5])
    other = sim(ctrl, [0, 0, 1.0], GOAL, runs=5, noise="gauss", amplitude=0.02, seed=4)
    assert not np.array_equal(other.final_pose, small.final_pose)


def test_generator_seed_is_accepted_and_reproducible() -> None:
    ctrl = paper_controller()
    a = sim(ctrl, [0, 0, 0.5], GOAL, runs=3, noise="uniform", amplitude=0.01,
                 seed=np.random.default_rng(1), time_limit=20.0)
    b = sim(ctrl, [0, 0, 0.5], GOAL, runs=3, noise="uniform", amplitude=0.01,
                 seed=np.random.default_rng(1), time_limit=20.0)
    assert np.array_equal(a.final_pose, b.final_pose)


# --------------------------------------------------------------- disturbances


def test_wind_kick_is_recovered_from() -> None:
    ctrl = paper_controller(layout="rsminus")
    calm = sim(ctrl, [0, 0, math.pi / 6], GOAL)
    gust = Kick(time=8.0, dx=0.5, dy=1.5, dtheta=math.radians(170))
    windy = sim(ctrl, [0, 0, math.pi / 6], GOAL, kicks=[gust], record_every=1,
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
    moved = sim(ctrl, [0, 0, 0], GOAL, drift=drift, record_every=1, record_runs=1)
    plain = sim(still, [0, 0, 0], GOAL, record_every=1, record_runs=1)
    assert moved.reached.all()
    # Heading 0, goal ahead: first step is S+ in both; drift adds vy * dt.
    dy = moved.trajectory[0, 1, 1] - plain.trajectory[0, 1, 1]
    assert dy == pytest.approx(0.05 * ctrl.sample_time)


def test_waypoint_mission_visits_each_goal_in_order() -> None:
    ctrl = paper_controller(layout="rsminus")
    waypoints = [(3.0, 3.0), (6.0, -3.0)]
    result = sim(ctrl, [0, 0, 0], GOAL, waypoints=waypoints, record_every=1,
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
    result = sim(ctrl, [0, 0, math.pi / 6], GOAL, runs=50, noise="gauss", amplitude=0.03,
                      seed=0, time_limit=60.0)
    assert result.steps <= math.ceil(60.0 / ctrl.sample_time)
    assert np.all(np.isnan(result.time_to_reach[~result.reached]))
    assert np.all(result.time_to_reach[result.reached] <= 60.0)
    d = result.to_dict(per_run=True)
    json.dumps(d, allow_nan=False)
    assert d["runs"] == 50 and d["reach_rate"] == pytest.approx(result.reached.mean())
    assert d["reach_rate_ci"][0] <= d["reach_rate"] <= d["reach_rate_ci"][1]


def test_default_time_limit_formula() -> None:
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
        sim(paper_controller(), [0, 0, 0], GOAL, **kwargs)


def test_bad_start_and_goal() -> None:
    with pytest.raises(ValueError, match="start"):
        sim(paper_controller(), [0, 0], GOAL)
    with pytest.raises(ValueError, match="goal"):
        sim(paper_controller(), [0, 0, 0], [1, 2, 3])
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
                              "mean_switches", "layout", "goal_radius", "time_limit", "robot"}
    assert out["runs"] == 20 and out["layout"] == "rsminus"
    assert out["robot"]["path"] is None and out["robot"]["name"] == "paper-rsminus-nominal"


def _cli_json(argv):
    from hybrid.cli import main

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main([*argv, "--json"]) == 0
    return json.loads(buf.getvalue())


def test_cli_robot_files_drive_simulate(tmp_path) -> None:
    nominal, slow = tmp_path / "nominal.toml", tmp_path / "slow.toml"
    made = _cli_json(["robot", "--out", str(nominal)])
    _cli_json(["robot", "--out", str(slow), "--speed-scale", "0.8"])
    run = ["simulate", "--start", "0,0,30", "--deg", "--goal", "10,0", "--runs", "200"]
    default = _cli_json(run)
    from_file = _cli_json([*run, "--robot", str(nominal)])
    slower = _cli_json([*run, "--robot", str(slow)])
    # The written nominal robot is the command line's default robot, number for number.
    assert from_file["robot"] == {"path": str(nominal), "content_hash": made["content_hash"],
                                  "name": made["name"]}
    assert from_file["robot"]["content_hash"] == default["robot"]["content_hash"]
    assert {k: v for k, v in from_file.items() if k != "robot"} == \
        {k: v for k, v in default.items() if k != "robot"}
    # Noise-free, a robot at 0.8 x the speeds takes 1/0.8 x as long (to a sample or two).
    calm = [*run, "--runs", "1", "--amplitude", "0", "--integrator", "exact"]
    ratio = _cli_json([*calm, "--robot", str(slow)])["mean_time"] / _cli_json(calm)["mean_time"]
    assert ratio == pytest.approx(1 / 0.8, rel=0.01)
    assert slower["robot"]["path"] == str(slow)


def test_cli_controller_file_and_plot(tmp_path) -> None:
    from hybrid.cli import main
    from hybrid.controller_file import save_controller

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
    from hybrid.controller_file import load_controller, save_controller

    ctrl = paper_controller(layout="rsminus")
    result = sim(ctrl, [0, 0, 0.5], GOAL, runs=30, noise="gauss", amplitude=0.02, seed=9)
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
    from hybrid.cli import LAYOUT_CHOICES
    from hybrid.controller import LAYOUT_NAMES

    assert LAYOUT_CHOICES == LAYOUT_NAMES


# ------------------------------------------------------------------ robot apart


def test_a_slower_robot_takes_proportionally_longer() -> None:
    # Noise-free exact arcs: a robot at 0.8 x the speeds follows the same path in
    # 1/0.8 x the time (up to one sample, where DONE is seen).
    ctrl = paper_controller(layout="rsminus")
    robot = nominal_robot(ctrl, integrator="exact")
    camp = Campaign([0, 0, math.pi / 6], GOAL)
    fast = simulate(ctrl, robot, camp)
    slow = simulate(ctrl, robot.scaled(speed=0.8), camp)
    assert fast.reached.all() and slow.reached.all()
    assert slow.time_to_reach[0] == pytest.approx(fast.time_to_reach[0] / 0.8,
                                                  abs=2 * ctrl.sample_time)
    assert slow.config["robot"]["content_hash"] != fast.config["robot"]["content_hash"]
    assert slow.config["controller_hash"] == fast.config["controller_hash"]


def test_latency_delays_the_first_motion_and_the_commands() -> None:
    ctrl = paper_controller(layout="rsminus")
    camp = Campaign([0, 0, math.pi / 6], GOAL, record_every=1, record_runs=1)
    late = simulate(ctrl, nominal_robot(ctrl, latency_frames=3), camp)
    on_time = simulate(ctrl, nominal_robot(ctrl), camp)
    # The robot stands still until its first command arrives, three samples later.
    assert np.array_equal(late.trajectory[0, :4], np.repeat([[0, 0, math.pi / 6]], 4, axis=0))
    assert not np.array_equal(on_time.trajectory[0, 1], on_time.trajectory[0, 0])
    assert late.reached.all() and late.config["latency"] == 3


def test_a_batch_equals_its_campaigns_run_alone() -> None:
    ctrl = paper_controller(layout="rsminus")
    base = nominal_robot(ctrl, noise="gauss", amplitude=0.03)
    jobs = [(base, Campaign([0, 0, 0.5], GOAL, runs=7, seed=1)),
            (base.scaled(speed=1.2).replace(noise="uniform", amplitude=0.02, latency_frames=2),
             Campaign([0, 0, 3.0], GOAL, runs=5, seed=2, time_limit=60.0)),
            (base.replace(integrator="exact"), Campaign([1, 1, -1.0], GOAL, runs=4, seed=3))]
    together = simulate_batch(ctrl, jobs)
    for (robot, camp), res in zip(jobs, together, strict=True):
        alone = simulate(ctrl, robot, camp)
        assert np.array_equal(alone.time_to_reach, res.time_to_reach, equal_nan=True)
        assert np.array_equal(alone.final_pose, res.final_pose)
        assert np.array_equal(alone.switches, res.switches)
        assert alone.config == {**res.config, "time_limit": alone.config["time_limit"]}


def test_a_precomputed_noise_table_gives_the_same_runs() -> None:
    ctrl = paper_controller(layout="rsminus")
    base = nominal_robot(ctrl, noise="gauss", amplitude=0.03)
    jobs = [(base, Campaign([0, 0, 0.5], GOAL, runs=6, seed=1, time_limit=80.0)),
            (base.replace(noise="uniform", amplitude=0.05), Campaign([0, 0, 3.0], GOAL, runs=3,
                                                                     seed=2, time_limit=80.0))]
    drawn = simulate_batch(ctrl, jobs, engine="numpy")
    read = simulate_batch(ctrl, jobs, noise=noise_table(ctrl, jobs), engine="numpy")
    for a, b in zip(drawn, read, strict=True):
        assert np.array_equal(a.final_pose, b.final_pose)
        assert np.array_equal(a.time_to_reach, b.time_to_reach, equal_nan=True)
    with pytest.raises(ValueError, match="noise must be the noise_table"):
        simulate_batch(ctrl, jobs[:1], noise=noise_table(ctrl, jobs))


def test_a_robot_in_other_length_units_moves_the_same_in_mm() -> None:
    # The same physical robot described in 60 mm units (u1 halved) moves like the
    # nominal one in the controller's 30 mm frame.
    ctrl = paper_controller(layout="rsminus")
    nominal = nominal_robot(ctrl)
    from hybrid.robot import Motion
    coarse = nominal.replace(rmin_mm=2 * ctrl.rmin_mm, motions={
        n: Motion(m.frequency_hz, m.u1 / 2, m.u2) for n, m in nominal.motions.items()})
    camp = Campaign([0, 0, 1.0], GOAL)
    a, b = simulate(ctrl, nominal, camp), simulate(ctrl, coarse, camp)
    assert np.allclose(a.final_pose, b.final_pose, atol=1e-12)


def test_a_robot_without_the_controllers_frequencies_is_refused() -> None:
    ctrl = paper_controller()
    other = paper_controller(frequencies={"R": 55.0})
    with pytest.raises(ValueError, match="no motion at 55 Hz"):
        simulate(other, nominal_robot(ctrl), Campaign([0, 0, 0], GOAL))


def test_cli_a_response_table_at_the_mode_frequencies_is_the_nominal_robot(tmp_path) -> None:
    # The paper's modes as a measured table (mm/s): S- 10 Hz, S+ 30 Hz, R 50 Hz, R_min 30.
    table = tmp_path / "table.toml"
    made = _cli_json(["robot", "--out", str(table), "--rmin-mm", "30", "--response",
                      "10,-12.3,0;30,11.1,0;50,11.1,-0.37"])
    assert made["robot"]["motions"] == {} and len(made["robot"]["response"]) == 3
    run = ["simulate", "--start", "0,0,30", "--deg", "--goal", "10,0", "--runs", "100"]
    default, from_table = _cli_json(run), _cli_json([*run, "--robot", str(table)])
    assert from_table["reach_rate"] == default["reach_rate"]
    assert from_table["mean_time"] == pytest.approx(default["mean_time"], abs=1e-9)
    assert from_table["mean_switches"] == pytest.approx(default["mean_switches"], abs=1e-9)
