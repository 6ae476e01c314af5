"""Tests of hybrid.stream: a campaign in chunks equals the campaign in one piece."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid.controller import paper_controller
from hybrid.robot import nominal_robot
from hybrid.simulate import Campaign, simulate
from hybrid.stream import MAX_STREAMED_RUNS, simulate_streamed

CTRL = paper_controller(layout="rsminus")
ROBOT = nominal_robot(CTRL, noise="gauss", amplitude=0.02)
CAMPAIGN = Campaign((0.0, 0.0, math.pi / 6), (4.0, 1.0), runs=300, seed=7, time_limit=40.0)


@pytest.mark.parametrize("chunk_runs", [1, 7, 128, 300, 1000])
def test_a_chunked_campaign_sums_to_the_whole_one(chunk_runs):
    whole = simulate(CTRL, ROBOT, CAMPAIGN)
    seen = []
    summary = simulate_streamed(CTRL, ROBOT, CAMPAIGN, chunk_runs=chunk_runs,
                                progress=lambda done, n: seen.append((done, n)))
    assert summary.runs == whole.runs and summary.reached == int(whole.reached.sum())
    assert 0 < summary.reached < summary.runs  # both outcomes occur: the sums are tested
    assert summary.switch_sum == int(whole.switches[whole.reached].sum())
    assert summary.reach_rate_ci == whole.reach_rate_ci
    assert summary.mean_time == pytest.approx(whole.mean_time, rel=1e-12)
    assert summary.mean_switches == pytest.approx(whole.mean_switches, rel=1e-12)
    streamed, direct = summary.to_dict(), whole.to_dict()
    assert streamed.keys() == direct.keys()
    for key in direct:
        if isinstance(direct[key], float):
            assert streamed[key] == pytest.approx(direct[key], rel=1e-12), key
        else:
            assert streamed[key] == direct[key], key
    assert seen[-1] == (300, 300) and len(seen) == math.ceil(300 / chunk_runs)


def test_the_chunks_start_where_the_campaign_does():
    # a campaign starting at run 100 is the tail of the one starting at run 0
    whole = simulate(CTRL, ROBOT, CAMPAIGN)
    tail = Campaign(CAMPAIGN.start, CAMPAIGN.goal, runs=200, seed=7, time_limit=40.0,
                    first_run=100)
    summary = simulate_streamed(CTRL, ROBOT, tail, chunk_runs=64)
    assert summary.reached == int(whole.reached[100:].sum())
    np.testing.assert_array_equal(summary.first.reached, whole.reached[100:164])


def test_the_first_chunk_keeps_the_recorded_runs():
    recorded = Campaign(CAMPAIGN.start, CAMPAIGN.goal, runs=50, seed=7, time_limit=40.0,
                        record_every=5, record_runs=3)
    summary = simulate_streamed(CTRL, ROBOT, recorded, chunk_runs=20)
    whole = simulate(CTRL, ROBOT, recorded)
    assert summary.first.trajectory is not None
    np.testing.assert_array_equal(summary.first.trajectory, whole.trajectory)


@pytest.mark.parametrize(("runs", "chunk", "match"), [
    (MAX_STREAMED_RUNS + 1, 10, r"^runs must be at most 1e\+10, got 10000000001"),
    (10, 0, r"^chunk_runs "),
])
def test_a_campaign_too_large_or_a_bad_chunk_is_refused(runs, chunk, match):
    campaign = Campaign(CAMPAIGN.start, CAMPAIGN.goal, runs=runs, seed=1)
    with pytest.raises(ValueError, match=match):
        simulate_streamed(CTRL, ROBOT, campaign, chunk_runs=chunk)


@pytest.mark.parametrize(("argv", "says"), [
    (["simulate", "--start", "0,0,0", "--goal", "10,0", "--runs", "1000000000000"],
     "--runs must be in [1, 1e+10]"),
    (["simulate", "--start", "0,0,0", "--goal", "10,0", "--time-limit", "1e12"],
     "--time-limit must be at most 1e+07 samples"),
    (["simulate", "--start", "0,0,0", "--goal", "1e308,0"], "--goal coordinates must be"),
    (["simulate", "--start", "1e10,0,0", "--goal", "10,0"], "--start coordinates must be"),
    (["simulate", "--start", "0,0,0", "--goal", "10,0", "--waypoints", "5,1e300"],
     "--waypoints coordinates must be"),
    (["stability", "--runs", "100000000000"], "--runs must be at most 16777216"),
    (["tune", "--held-out-runs", "100000000000"], "--held-out-runs must be at most"),
])
def test_a_campaign_beyond_the_machine_is_refused_in_one_line(argv, says, capsys):
    from cli_checks import assert_one_line_error, run_cli

    code, out, err = run_cli(argv, capsys)
    assert code == 2 and out == ""
    assert_one_line_error(err, argv[0])
    assert says in err


def test_the_library_refuses_what_it_cannot_represent():
    from hybrid.simulate import MAX_RUNS

    with pytest.raises(ValueError, match=r"^goal coordinates must be within"):
        Campaign((0.0, 0.0, 0.0), (1e308, 0.0))
    with pytest.raises(ValueError, match=r"^time_limit must be at most 1e\+07 samples"):
        simulate(CTRL, ROBOT, Campaign((0.0, 0.0, 0.0), (3.0, 0.0), time_limit=1e12))
    with pytest.raises(ValueError, match=rf"^runs must be at most {MAX_RUNS} in one batch"):
        simulate(CTRL, ROBOT, Campaign((0.0, 0.0, 0.0), (3.0, 0.0), runs=MAX_RUNS + 1))
