"""The optimality study (analysis.optimality): closed-loop time over the optimal time."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from cli_checks import run_cli

from analysis.optimality import regions, run_optimality, sample_starts
from hybrid.controller import paper_controller
from hybrid.disc_goals import time_to_disc
from hybrid.simulate import Campaign, simulate

RSMINUS = paper_controller(layout="rsminus")


@pytest.fixture(scope="module")
def study():
    return run_optimality(RSMINUS, starts=40, seed=3, amplitude=0.02, runs=6)


def test_no_closed_loop_beats_the_optimum(study) -> None:
    # The sampled loop enters the disc no sooner than the fastest path does (up to the
    # Euler step's error on the arcs, far below 1 %), and rsminus reaches from every start.
    assert np.all(np.isfinite(study.time))
    assert np.all(study.ratio >= 0.99)
    assert np.median(study.ratio) < 1.2
    np.testing.assert_allclose(study.optimal, time_to_disc(study.v, study.d, RSMINUS.goal_radius),
                               rtol=0, atol=1e-12)


def test_a_start_replays_as_a_single_campaign(study) -> None:
    # Each start is the campaign (0, 0, v) -> (d, 0): its worst entry replays.
    worst = study.to_dict(worst=1)["worst"][0]
    start, limit = (0.0, 0.0, math.radians(worst["v_deg"])), study.config["time_limit"]
    one = simulate(RSMINUS, None, Campaign(start, (worst["d"], 0.0), time_limit=limit))
    assert one.time_to_reach[0] == pytest.approx(worst["time_s"], abs=1e-9)


def test_the_result_does_not_depend_on_the_workers(study) -> None:
    again = run_optimality(RSMINUS, starts=40, seed=3, amplitude=0.02, runs=6, workers=2)
    assert again.to_dict() == study.to_dict()
    for field in ("optimal", "time", "noisy_time", "noisy_reach"):
        assert np.array_equal(getattr(again, field), getattr(study, field), equal_nan=True)


def test_the_paper_law_fails_from_the_left_only() -> None:
    # The literal law deadlocks when the goal is on the robot's left (v < 0, beyond the
    # goal-ahead sector), and reaches from the right.
    s = run_optimality(paper_controller(), starts=60, seed=1).to_dict()
    for tag, row in s["by_region"].items():
        if tag.startswith("left"):
            assert row["reach_rate"] == 0.0, tag
        if tag.startswith("right"):
            assert row["reach_rate"] == 1.0, tag
    assert s["worst"][0]["ratio"] is None  # unreached first


def test_regions_and_starts() -> None:
    d, v = np.array([2.0, 8.0, 3.0, 9.0, 1.6]), np.radians([10.0, -170.0, -90.0, 60.0, 45.0])
    assert regions(d, v).tolist() == ["ahead near", "behind far", "left near", "right far",
                                      "ahead near"]
    a, b = sample_starts(500, 7)
    assert np.all((a >= 1.5) & (a <= 15.0)) and np.all((b >= -math.pi) & (b < math.pi))
    assert np.array_equal(sample_starts(500, 7)[0], a)


def test_the_command_prints_the_issue_json(tmp_path, capsys) -> None:
    code, out, _ = run_cli(["optimality", "--layout", "rsminus", "--starts", "20", "--out",
                         str(tmp_path), "--json", "--workers", "1"], capsys)
    assert code == 0
    result = json.loads(out)
    assert set(result["ratio"]) == {"median", "p90", "max"}
    assert result["reach_rate"] == 1.0 and result["worst"] and result["by_region"]
    saved = json.loads((tmp_path / "optimality.json").read_text())
    assert len(saved["all_starts"]) == 20 and (tmp_path / "optimality.png").stat().st_size > 0


@pytest.mark.parametrize(("argv", "message"), [
    (["--amplitude", "0.02"], "needs both --amplitude > 0 and --runs > 0"),
    (["--runs", "5"], "needs both --amplitude > 0 and --runs > 0"),
    (["--starts", "0"], "--starts"),
    (["--layout", "nope"], "--layout must be one of"),
])
def test_bad_arguments_are_one_line(argv, message, capsys) -> None:
    code, out, err = run_cli(["optimality", *argv], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and message in err, err


def test_a_law_without_reverse_is_measured_against_the_robots_fastest_path() -> None:
    # forward drives no S-: the yardstick still lets the robot reverse (the paper's S-).
    forward = paper_controller(layout="forward")
    assert "S-" not in forward.modes
    s = run_optimality(forward, starts=10, seed=2)
    np.testing.assert_allclose(s.optimal, time_to_disc(s.v, s.d, forward.goal_radius),
                               rtol=0, atol=1e-12)
    assert np.all(s.ratio >= 0.99)
