"""The compiled engine (hybrid.kernel) against the NumPy engine, run by run, on fixed cases."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hybrid.controller import paper_controller
from hybrid.guards import LAYOUTS
from hybrid.results import SimulationResult
from hybrid.robot import Disturbance, Kick, nominal_robot
from hybrid.schedules import KnotSchedule, PowerSchedule
from hybrid.simulate import Campaign, noise_table, simulate, simulate_batch

numba = pytest.importorskip("numba")

GOAL = (10.0, 0.0)
START = (0.0, 0.0, math.pi / 6)
try:  # numba present, but the kernel may not round as NumPy here (see hybrid.kernel_run)
    simulate(paper_controller(), None, Campaign(START, GOAL, time_limit=1.0), engine="compiled")
except RuntimeError as exc:
    pytest.skip(str(exc), allow_module_level=True)


def same(a: SimulationResult, b: SimulationResult) -> None:
    """Identical outcomes; poses and path lengths within 1e-9."""
    assert np.array_equal(a.reached, b.reached)
    assert np.array_equal(a.time_to_reach, b.time_to_reach, equal_nan=True)
    assert np.array_equal(a.switches, b.switches)
    assert np.array_equal(a.waypoints_reached, b.waypoints_reached)
    np.testing.assert_allclose(b.final_pose, a.final_pose, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(b.path_length, a.path_length, rtol=0.0, atol=1e-9)
    assert (a.steps, a.config) == (b.steps, b.config)


def both(ctrl, jobs, **kwargs) -> list[SimulationResult]:
    """Both engines on ``jobs``; asserts they agree and returns the compiled results."""
    reference = simulate_batch(ctrl, jobs, engine="numpy", **kwargs)
    compiled = simulate_batch(ctrl, jobs, engine="compiled", **kwargs)
    for a, b in zip(reference, compiled, strict=True):
        same(a, b)
    return compiled


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_every_layout_from_every_quadrant(layout) -> None:
    ctrl = paper_controller(layout=layout)
    robot = nominal_robot(ctrl, noise="gauss", amplitude=0.02)
    jobs = [(robot, Campaign((0.0, 0.0, theta), GOAL, runs=12, seed=7, time_limit=120.0))
            for theta in (math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4)]
    results = both(ctrl, jobs)
    assert any(r.reached.any() for r in results)


_EXACT_RUN = ("import math, numpy as np; from hybrid import kernel_run; "
              "from hybrid.controller import paper_controller; "
              "from hybrid.robot import nominal_robot; "
              "from hybrid.simulate import Campaign, simulate; c = paper_controller(); "
              "r = nominal_robot(c, noise='gauss', amplitude={amplitude}); "
              "k = Campaign((0, 0, math.pi / 6), (10, 0), runs={runs}, seed={seed}); "
              "a, b = (simulate(c, r, k, engine=e) for e in ('numpy', 'compiled')); "
              "print(kernel_run._flags()[{flag}], np.array_equal(a.final_pose, b.final_pose), "
              "np.array_equal(a.path_length, b.path_length), "
              "np.array_equal(a.time_to_reach, b.time_to_reach, equal_nan=True))")


def _in_child(env: dict[str, str], **values: object) -> list[str]:
    """_EXACT_RUN's printed words in a fresh process with ``env`` added."""
    import os
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _EXACT_RUN.format(**values)], capture_output=True,
                         text=True, env={**os.environ, **env}, check=True, timeout=300)
    return out.stdout.split()


def test_the_exact_kernel_is_bit_identical() -> None:
    # Not only within 1e-9: without libmvec the kernel rounds every operation as NumPy does.
    from hybrid.kernel_run import EXACT_VARIABLE

    words = _in_child({EXACT_VARIABLE: "1"}, amplitude=0.01, runs=50, seed=2024, flag=2)
    assert words == ["False", "True", "True", "True"]


def test_libmvec_is_used_where_present_and_agrees_to_1e_9() -> None:
    from hybrid import kernel_run, vecmath

    if not vecmath.MVEC_LINKED:
        pytest.skip("no libmvec here: the kernel is the exact one")
    assert kernel_run._flags()[2]
    ctrl = paper_controller()
    both(ctrl, [(nominal_robot(ctrl, noise="gauss", amplitude=0.01),
                 Campaign(START, GOAL, runs=2000, seed=2024))])


@pytest.mark.parametrize("changes", [
    {"schedule": KnotSchedule((0.0, 0.3, 0.8, 1.0), (0.3, 0.2, 0.12, 0.1))},
    {"schedule": KnotSchedule((0.0,), (0.15,))},
    *({"schedule": PowerSchedule(0.1, 0.2, 0.9, e)} for e in (0.0, 0.5, 1.0, 2.0, 3.3)),
    {"hysteresis": 0.05},
    {"layout": "rsminus", "hysteresis": 0.2},
], ids=["knots", "one-knot", *(f"power-{e}" for e in (0.0, 0.5, 1.0, 2.0, 3.3)), "hysteresis",
        "rsminus-hysteresis"])
def test_schedules_and_hysteresis(changes) -> None:
    ctrl = paper_controller(**changes)
    robot = nominal_robot(ctrl, noise="uniform", amplitude=0.03)
    both(ctrl, [(robot, Campaign(START, GOAL, runs=30, seed=3)),
                (robot, Campaign((0.0, 0.0, 2.5), GOAL, runs=10, seed=4, time_limit=90.0))])


@pytest.mark.parametrize("robot_changes", [
    {"latency_frames": 2, "noise": "gauss", "amplitude": 0.02},
    {"integrator": "exact", "noise": "gauss", "amplitude": 0.02},
    {"rmin_mm": 36.0, "noise": "gauss", "amplitude": 0.02},  # noise xy rescaled by 1.2
    {"disturbance": Disturbance((Kick(2.0, 0.3, -0.2, 0.5), Kick(2.0, dy=0.1),
                                 Kick(9.5, dtheta=-1.0)), (0.01, -0.02)),
     "noise": "uniform", "amplitude": 0.01},
], ids=["latency", "exact", "rescaled", "drift-kicks"])
def test_robot_features(robot_changes) -> None:
    ctrl = paper_controller(layout="rsminus")
    both(ctrl, [(nominal_robot(ctrl, **robot_changes), Campaign(START, GOAL, runs=25, seed=5))])


def test_a_scaled_robot() -> None:
    ctrl = paper_controller()
    robot = nominal_robot(ctrl, noise="gauss", amplitude=0.01).scaled(speed=0.85, rmin=1.3)
    both(ctrl, [(robot, Campaign(START, GOAL, runs=25, seed=6))])


def test_waypoints_passed_several_in_one_sample() -> None:
    # The start lies inside the first waypoint's radius (passed at sample 0), and the
    # second waypoint is given twice (both passed at the sample that reaches it).
    ctrl = paper_controller(layout="rsminus")
    robot = nominal_robot(ctrl, noise="gauss", amplitude=0.005)
    waypoints = [(0.1, 0.0), (3.0, 0.0), (3.0, 0.0), (2.9, 0.1), (6.0, -2.0)]
    results = both(ctrl, [(robot, Campaign(START, GOAL, runs=20, seed=8, waypoints=waypoints))])
    assert results[0].reached.all() and (results[0].waypoints_reached == 6).all()


def test_a_batch_of_different_campaigns_with_time_outs() -> None:
    ctrl = paper_controller(layout="rsminus")
    base = nominal_robot(ctrl, noise="gauss", amplitude=0.03)
    jobs = [(base, Campaign((0.0, 0.0, 0.5), GOAL, runs=9, seed=1)),
            (base.scaled(speed=1.2).replace(noise="uniform", amplitude=0.02, latency_frames=2),
             Campaign((0.0, 0.0, 3.0), GOAL, runs=7, seed=2, time_limit=12.0)),
            (base.replace(integrator="exact", latency_frames=1),
             Campaign((1.0, 1.0, -1.0), GOAL, runs=5, seed=3, time_limit=40.0)),
            (base.replace(noise="none"), Campaign((-2.0, 3.0, 2.0), GOAL, runs=3, seed=4))]
    results = both(ctrl, jobs)
    assert not results[1].reached.any()  # 12 s is too short: every run times out
    assert results[0].reached.all()


def test_first_run_chunks_equal_the_whole() -> None:
    ctrl = paper_controller()
    robot = nominal_robot(ctrl, noise="gauss", amplitude=0.02)
    whole = Campaign(START, GOAL, runs=40, seed=11, time_limit=80.0)
    parts = [dataclasses.replace(whole, runs=15), dataclasses.replace(whole, runs=25,
                                                                      first_run=15)]
    for engine in ("numpy", "compiled"):
        full = simulate(ctrl, robot, whole, engine=engine)
        chunks = [simulate(ctrl, robot, part, engine=engine) for part in parts]
        assert chunks[1].config["first_run"] == 15 and "first_run" not in full.config
        for field in ("time_to_reach", "final_pose", "path_length", "switches"):
            joined = np.concatenate([getattr(c, field) for c in chunks])
            assert np.array_equal(joined, getattr(full, field), equal_nan=True), field
    both(ctrl, [(robot, parts[1]), (robot, dataclasses.replace(whole, first_run=3))])


def test_the_thread_count_does_not_change_the_runs() -> None:
    ctrl = paper_controller()
    jobs = [(nominal_robot(ctrl, noise="gauss", amplitude=0.02),
             Campaign(START, GOAL, runs=700, seed=12, time_limit=60.0))]
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = simulate_batch(ctrl, jobs, engine="compiled")[0]
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = simulate_batch(ctrl, jobs, engine="compiled")[0]
    finally:
        numba.set_num_threads(threads)
    for field in ("time_to_reach", "final_pose", "path_length", "switches", "waypoints_reached"):
        assert np.array_equal(getattr(one, field), getattr(many, field), equal_nan=True), field


def test_a_noise_table_is_read_by_the_kernel() -> None:
    ctrl = paper_controller(layout="rsminus")
    base = nominal_robot(ctrl, noise="gauss", amplitude=0.03)
    jobs = [(base, Campaign((0.0, 0.0, 0.5), GOAL, runs=6, seed=1, time_limit=60.0)),
            (base.replace(noise="uniform", amplitude=0.05, latency_frames=1),
             Campaign((0.0, 0.0, 3.0), GOAL, runs=3, seed=2, time_limit=60.0))]
    table = noise_table(ctrl, jobs)
    read = both(ctrl, jobs, noise=table)
    for a, b in zip(read, simulate_batch(ctrl, jobs, engine="compiled"), strict=True):
        same(a, b)


def test_engine_choice() -> None:
    ctrl = paper_controller()
    recorded = Campaign(START, GOAL, runs=2, seed=1, time_limit=5.0, record_every=2,
                        record_runs=1)
    assert simulate(ctrl, None, recorded, engine="compiled").trajectory is not None
    with pytest.raises(ValueError, match="engine must be one of"):
        simulate(ctrl, None, recorded, engine="fast")
    with pytest.raises(ValueError, match="first_run"):
        Campaign(START, GOAL, first_run=-1)


def _steps_in_child() -> int:
    return simulate(paper_controller(), None, Campaign(START, GOAL, runs=3, time_limit=5.0),
                    engine="compiled").steps


def test_a_process_forked_after_the_kernel_ran_runs_it_too() -> None:
    # The studies' local pools fork; GNU OpenMP would abort such a child (hybrid.kernel_run).
    import multiprocessing

    parent = _steps_in_child()
    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.apply_async(_steps_in_child).get(timeout=120) == parent


def test_with_numpys_avx512_off_the_kernel_rounds_as_the_c_library() -> None:
    # Then NumPy calls the C library for arctan2, power and log1p, and so does the kernel.
    from hybrid.kernel_run import EXACT_VARIABLE
    from hybrid.vecmath import numpy_cpu_features

    off = [f for f, on in numpy_cpu_features().items() if on and f.startswith(("AVX512", "X86_V4"))]
    if not off:
        pytest.skip("NumPy does not use AVX-512 here: the C library path is the one tested")
    words = _in_child({"NPY_DISABLE_CPU_FEATURES": " ".join(off), EXACT_VARIABLE: "1"},
                      amplitude=0.02, runs=20, seed=5, flag=0)
    assert words == ["False", "True", "True", "True"]


def test_per_run_starts_and_goals() -> None:
    rng = np.random.default_rng(8)
    n = 200
    starts = np.column_stack([rng.uniform(-8.0, 8.0, (n, 2)), rng.uniform(-4.0, 4.0, n)])
    ctrl = paper_controller(layout="rsminus", hysteresis=0.05)
    robot = nominal_robot(ctrl, noise="uniform", amplitude=0.03)
    both(ctrl, [(robot, Campaign(starts, rng.uniform(-9.0, 9.0, (n, 2)), runs=n, seed=4)),
                (robot, Campaign(starts[:50], (3.0, -2.0), runs=50, seed=6))])


def test_the_kernel_records_the_trajectories_of_the_numpy_engine() -> None:
    # record_runs: the same recorded samples, modes and times; poses within 1e-9.
    ctrl = paper_controller()
    robot = nominal_robot(ctrl, noise="gauss", amplitude=0.02)
    jobs = [(robot, Campaign(START, GOAL, runs=300, seed=4, record_runs=40, record_every=3)),
            (robot, Campaign((0.0, 0.0, 2.0), GOAL, runs=20, seed=5)),
            (robot, Campaign((1.0, 0.0, 2.0), GOAL, runs=20, seed=6, record_runs=50,
                             record_every=1))]
    for a, b in zip(simulate_batch(ctrl, jobs, engine="numpy"), both(ctrl, jobs), strict=True):
        assert (a.trajectory is None) == (b.trajectory is None)
        if a.trajectory is None:
            continue
        assert np.array_equal(np.isnan(a.trajectory), np.isnan(b.trajectory))
        np.testing.assert_allclose(b.trajectory, a.trajectory, rtol=0.0, atol=1e-9)
        assert np.array_equal(a.trajectory_modes, b.trajectory_modes)
        assert np.array_equal(a.trajectory_time, b.trajectory_time)
