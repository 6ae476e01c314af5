"""Tests of analysis.verify and the ``softdubins verify`` command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from analysis.ocp import OcpProblem, integrate_word
from analysis.verify import (
    GRIDS,
    RECHECK_TOLERANCE,
    Grid,
    RandomGrid,
    Settings,
    run_verification,
    verify_case,
    verify_free_case,
)
from hybrid.cli import main
from hybrid.modes import PAPER_MODES, propagate
from hybrid.words import parse_word, prescribed_word_lengths

SUMMARY_KEYS = {"planner_optimal", "planner_not_optimal", "solve_failures", "cases",
                "free_cases", "restricted_max_rel_err", "unrestricted_not_optimal",
                "free_heading_not_optimal", "seconds"}
CLAIM_KEYS = {"alpha", "beta", "d", "closed_word", "closed_length", "best_sequence",
              "best_length"}


def _drive(alpha: float, word: str, lengths: list[float]) -> np.ndarray:
    """Integrate a claimed sequence from the planning-frame start, independently."""
    pose = np.array([0.0, 0.0, alpha])
    letters = ("S+", "S-", "R")
    rest = word
    for length in lengths:
        letter = next(x for x in letters if rest.startswith(x))
        rest = rest[len(letter):]
        mode = PAPER_MODES[letter]
        pose = propagate(pose, mode.u1, mode.u2, length / mode.speed)
    return pose


def test_a_case_where_the_closed_form_is_beaten() -> None:
    alpha, beta, d = 0.0, 5 * math.pi / 3, 1.0
    case = verify_case(alpha, beta, d)
    assert case.not_optimal  # the paper's RS±R is beaten ...
    assert case.best_sequence == "S+RS-"
    assert case.closed_word in ("RS+R", "RS-R")
    assert case.planner_word == "S+RS-" and not case.planner_not_optimal  # ... the planner not
    assert case.planner_length == pytest.approx(case.best_length, rel=1e-9)
    assert case.solve_failures == ()
    assert max(case.restricted_rel_err.values()) <= 1e-6
    end = _drive(alpha, case.best_sequence, list(case.best_lengths))
    assert math.hypot(end[0] - d, end[1]) < RECHECK_TOLERANCE
    assert abs(math.remainder(end[2] - beta, 2 * math.pi)) < RECHECK_TOLERANCE
    assert case.best_length == pytest.approx(sum(case.best_lengths))


def test_a_case_where_the_closed_form_is_optimal() -> None:
    case = verify_case(0.0, 0.0, 5.0)
    assert not case.not_optimal
    assert case.best_cost == pytest.approx(5.0, rel=1e-8)
    assert case.closed_length == pytest.approx(5.0)


def test_free_heading_case_matches_a_two_segment_word() -> None:
    case = verify_free_case(math.pi / 2, 5.0)
    assert case.beta is None
    assert max(case.restricted_rel_err.values()) <= 1e-6
    assert case.best_cost <= case.closed_cost + 1e-6


def test_time_objective_prefers_time() -> None:
    case = verify_case(math.pi, math.pi, 5.0, Settings(objective="time"))
    assert case.best_sequence == "S-"
    assert case.best_cost == pytest.approx(5.0 / 0.41, rel=1e-8)


@pytest.fixture(scope="module")
def mini_report():  # type: ignore[no-untyped-def]
    return run_verification(Grid("mini", 2, (1.0,)), processes=1)


def test_mini_grid_report(mini_report) -> None:  # type: ignore[no-untyped-def]
    report = mini_report
    assert report.cases == 4 and len(report.free) == 2
    assert report.restricted_max_rel_err <= 1e-6
    assert report.recheck_failures == []
    summary = report.summary()
    assert set(summary) == SUMMARY_KEYS
    for claim in summary["unrestricted_not_optimal"]:
        assert set(claim) == CLAIM_KEYS
        assert claim["best_length"] < claim["closed_length"]
    # every claim re-checks against an independent integration of its lengths
    for case in report.not_optimal():
        problem = OcpProblem(case.alpha, case.d, case.beta)
        letters = []
        rest = case.best_sequence
        while rest:
            letter = next(x for x in ("S+", "S-", "R") if rest.startswith(x))
            letters.append(letter)
            rest = rest[len(letter):]
        durations = [n / PAPER_MODES[x].speed for x, n in zip(letters, case.best_lengths,
                                                              strict=True)]
        assert problem.end_error(integrate_word(problem, letters, durations)) < 1e-6
    closed = prescribed_word_lengths(np.array([c.alpha for c in report.prescribed]),
                                     np.array([c.beta for c in report.prescribed]), 1.0)
    shortest = np.minimum(closed["RS+R"].length, closed["RS-R"].length)
    best = np.array([c.best_length for c in report.prescribed])
    assert np.all(best <= shortest + 1e-6)
    assert report.to_markdown().startswith("# Verification")
    # the numerical optimum is the planner's: the complete family min(RS+R, RS-R, SRS)
    assert report.planner_optimal() == {"prescribed": 4, "free": 2}
    assert report.solver_missed() == [] and report.solve_failures() == []
    assert report.to_markdown().split("\n")[2].startswith("- planner optimal in 6 of 6 cases")
    json.dumps(report.summary())


def test_gap_figure(mini_report) -> None:  # type: ignore[no-untyped-def]
    from analysis.study_figures import plot_verification_gap

    fig = plot_verification_gap(mini_report)
    assert len(fig.axes) == 2  # one panel and its colour bar


def test_grids_and_bad_arguments() -> None:
    assert GRIDS["default"].n_angles == 12
    assert GRIDS["default"].distances == (1.0, 2.0, 5.0, 10.0, 20.0)
    assert len(GRIDS["default"].prescribed_cases()) == 720
    with pytest.raises(ValueError, match="grid"):
        run_verification("huge")
    with pytest.raises(ValueError, match="objective"):
        Settings(objective="fuel")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="processes"):
        run_verification("small", processes=0)


def test_closed_word_choice_under_time_uses_mode_speeds() -> None:
    case = verify_case(2.0, 1.0, 3.0, Settings(objective="time"))
    lengths = prescribed_word_lengths(2.0, 1.0, 3.0)
    segs = lengths[case.closed_word].segments
    time = sum(n / PAPER_MODES[x].speed for x, n in zip(parse_word(case.closed_word), segs,
                                                       strict=True))
    assert case.closed_cost == pytest.approx(time)


@pytest.mark.slow
def test_small_grid_command(capsys: pytest.CaptureFixture[str], tmp_path) -> None:  # type: ignore[no-untyped-def]
    code = main(["verify", "--grid", "small", "--json", "--out", str(tmp_path)])
    out = capsys.readouterr()
    assert code == 0
    summary = json.loads(out.out)
    assert set(summary) == SUMMARY_KEYS
    assert summary["cases"] == 32 and summary["free_cases"] == 8
    assert summary["planner_optimal"] == {"prescribed": 32, "free": 8}
    assert summary["planner_not_optimal"] == [] and summary["solve_failures"] == []
    assert summary["restricted_max_rel_err"] <= 1e-6
    for claim in summary["unrestricted_not_optimal"] + summary["free_heading_not_optimal"]:
        assert set(claim) == CLAIM_KEYS
    assert "verify:" in out.err  # progress on the terminal
    assert (tmp_path / "gap_map.png").stat().st_size > 0
    full = json.loads((tmp_path / "report.json").read_text())
    assert full["recheck_failures"] == []


def test_random_grid_is_reproducible_and_log_uniform() -> None:
    grid = RandomGrid(240, seed=1)
    cases = grid.prescribed_cases()
    assert cases == RandomGrid(240, seed=1).prescribed_cases()
    assert cases != RandomGrid(240, seed=2).prescribed_cases()
    d = np.array([c[2] for c in cases])
    assert d.min() >= 0.05 and d.max() <= 50.0
    # log-uniform: about half of the draws below the geometric mean sqrt(0.05 * 50) = 1.58
    assert 0.4 < np.mean(d < math.sqrt(0.05 * 50.0)) < 0.6
    assert len(grid.free_cases()) == 20
    assert grid.free_cases()[1] == (cases[12][0], cases[12][2])
    with pytest.raises(ValueError, match="cases"):
        RandomGrid(0)


def test_random_grid_command_checks_the_planner(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["verify", "--grid", "random", "--cases", "12", "--seed", "1", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0
    assert summary["cases"] == 12 and summary["free_cases"] == 1
    assert summary["planner_optimal"] == {"prescribed": 12, "free": 1}
    assert summary["solve_failures"] == []
    assert main(["verify", "--grid", "random", "--cases", "0"]) == 2
    assert "--cases" in capsys.readouterr().err


def test_a_long_feasible_word_is_solved_from_its_closed_form() -> None:
    # Nearly parallel heading lines: the S+RS+ straights are 228 and 218 R_min long,
    # beyond the solver's default bound on a segment; found by the random grid.
    case = verify_case(0.8422, 4.0296, 16.0575)
    assert case.solve_failures == ()
    assert max(case.restricted_rel_err.values()) <= 1e-6


def test_time_objective_checks_the_planners_fastest_family() -> None:
    # A free-heading start where the fastest path is the cusp word S-RS+ (13.886 s) and
    # the best two-segment word takes 14.104 s: the verifier's search finds it.
    case = verify_free_case(2.2764479911589937, 3.1456799880266346, Settings(objective="time"))
    assert case.planner_word == "S-RS+" and not case.planner_not_optimal
    assert case.best_cost == pytest.approx(case.planner_cost, rel=1e-7)
    assert case.closed_cost > case.planner_cost + 0.2  # the paper's two-segment words
    assert case.solve_failures == () and max(case.restricted_rel_err.values()) <= 1e-6


def test_gap_figure_of_a_random_grid_is_one_scatter_panel() -> None:
    from analysis.study_figures import plot_verification_gap

    # every random case has its own d: one panel of points, not one map per d (ten
    # thousand 10⁴ × 10⁴ maps exhausted the memory of a --grid random --out run)
    report = run_verification(RandomGrid(16, seed=2), processes=1)
    fig = plot_verification_gap(report)
    assert len(fig.axes) == 2 and len(fig.axes[0].collections[0].get_offsets()) == 16


def test_a_time_only_candidate_beaten_inside_its_own_word_is_no_disagreement() -> None:
    # Free S-RS+RS- at alpha = 2.884, d = 17.66 (the random time grid, seed 0): the
    # maximum principle's candidate takes 59.14 s, while the restricted problem finds the
    # word's degenerate member S-RS+ (53.02 s, the planner's answer) — a cheaper member
    # of the same word, not an error of the closed form (it was reported as 0.115).
    case = verify_free_case(2.8842126356565574, 17.661552964107777, Settings(objective="time"))
    assert case.restricted_rel_err["S-RS+RS-"] == 0.0
    assert max(case.restricted_rel_err.values()) <= 1e-6
    assert case.planner_word == "S-RS+" and not case.planner_not_optimal
