"""Tests of analysis.ocp: known answers, transcriptions agree, restricted vs closed form."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from analysis.ocp import (
    Collocation,
    OcpProblem,
    Shooting,
    canonical_words,
    combinatorial_integral_approximation,
    elementary_lower_bound,
    enumerate_words,
    integrate_word,
    solve_relaxed,
    solve_unrestricted,
    solve_word,
)
from analysis.ocp.problem import END_TOLERANCE
from hybrid.words import free_word_lengths, parse_word, prescribed_word_lengths

angles = st.floats(0.0, 2.0 * math.pi, allow_nan=False)
distances = st.floats(1.0, 20.0, allow_nan=False)


def srs_reference(alpha: float, beta: float, d: float) -> float:
    """Length of the straight-arc-straight path (independent reference, linear algebra).

    The straights run along the start and goal heading lines (either direction);
    the arc turns clockwise by mod(α - β, 2π) with radius 1.
    """
    phi = (alpha - beta) % (2.0 * math.pi)
    arc = np.array([math.sin(alpha) - math.sin(beta), math.cos(beta) - math.cos(alpha)])
    lines = np.array([[math.cos(alpha), math.cos(beta)], [math.sin(alpha), math.sin(beta)]])
    if abs(np.linalg.det(lines)) < 1e-9:
        return math.inf
    s1, s2 = np.linalg.solve(lines, np.array([d, 0.0]) - arc)
    return abs(s1) + phi + abs(s2)


# --------------------------------------------------------------------------- known answers


@pytest.mark.parametrize("d", [1.0, 5.0, 20.0])
def test_goal_straight_ahead_is_forward_of_length_d(d: float) -> None:
    result = solve_unrestricted(OcpProblem(0.0, d, 0.0))
    assert result.best is not None
    assert result.best.name == "S+"
    assert result.upper_bound == pytest.approx(d, rel=1e-8)
    # d is also the certified lower bound: the answer is proven optimal
    assert result.certified_lower_bound == pytest.approx(d)


@pytest.mark.parametrize("d", [1.0, 5.0])
def test_goal_straight_behind_is_backward_of_length_d(d: float) -> None:
    result = solve_unrestricted(OcpProblem(math.pi, d, math.pi))
    assert result.best is not None
    assert result.best.name == "S-"
    assert result.upper_bound == pytest.approx(d, rel=1e-8)


@pytest.mark.parametrize("phi", [math.pi / 3, math.pi / 2, 2 * math.pi / 3, math.pi])
def test_pure_turn_reaches_the_certified_lower_bound(phi: float) -> None:
    # An R arc of angle phi from heading phi/2 has its chord along +x, length 2 sin(phi/2).
    problem = OcpProblem(phi / 2, 2.0 * math.sin(phi / 2), -phi / 2)
    result = solve_unrestricted(problem)
    assert result.best is not None
    assert result.best.name == "R"
    assert result.upper_bound == pytest.approx(phi, rel=1e-8)
    assert elementary_lower_bound(problem) == pytest.approx(phi)


def test_fastest_straight_behind_uses_the_faster_backward_mode() -> None:
    result = solve_unrestricted(OcpProblem(math.pi, 5.0, math.pi, objective="time"))
    assert result.best is not None and result.best.name == "S-"
    assert result.upper_bound == pytest.approx(5.0 / 0.41, rel=1e-8)


# --------------------------------------------------------------------------- transcriptions


@pytest.mark.parametrize(("word", "problem"), [
    ("RS+R", OcpProblem(0.3, 4.0, 5.5)),
    ("RS-R", OcpProblem(0.3, 4.0, 5.5)),
    ("S+RS-", OcpProblem(0.0, 1.0, 5 * math.pi / 3)),
])
def test_two_transcriptions_agree_on_a_restricted_problem(word: str, problem: OcpProblem) -> None:
    shooting = solve_word(problem, word, transcription=Shooting())
    colloc = solve_word(problem, word, transcription=Collocation(intervals=8, degree=3))
    assert shooting is not None and colloc is not None
    assert colloc.cost == pytest.approx(shooting.cost, rel=1e-5)
    assert np.allclose(colloc.lengths, shooting.lengths, atol=1e-4)


def test_two_transcriptions_agree_on_the_relaxed_problem() -> None:
    problem = OcpProblem(0.0, 2.0, 5.5)
    warm = solve_word(problem, "S+RS-")
    assert warm is not None
    a = solve_relaxed(problem, intervals=12, transcription=Shooting(), warm=[warm])
    b = solve_relaxed(problem, intervals=12, transcription=Collocation(intervals=2), warm=[warm])
    assert a is not None and b is not None
    assert b.value == pytest.approx(a.value, rel=1e-4)


def test_collocation_time_objective_agrees() -> None:
    problem = OcpProblem(2.0, 3.0, 1.0, objective="time")
    a = solve_word(problem, "RS-R")
    b = solve_word(problem, "RS-R", transcription=Collocation(intervals=8))
    assert a is not None and b is not None
    assert b.cost == pytest.approx(a.cost, rel=1e-5)


# --------------------------------------------------------------------------- restricted


@settings(max_examples=12, deadline=None)
@given(alpha=angles, beta=angles, d=distances)
def test_restricted_prescribed_words_match_the_closed_form(alpha: float, beta: float,
                                                          d: float) -> None:
    closed = prescribed_word_lengths(alpha, beta, d)
    # The length jumps by 2π where an arc wraps (t or q -> 0 or 2π); within the end
    # tolerance of the numerical solution the shorter branch is legitimately reachable,
    # so agreement is a property of the poses away from those jumps.
    arcs = np.concatenate([closed[w].segments[[0, 2]] for w in ("RS+R", "RS-R")])
    assume(np.all(np.minimum(arcs, 2 * math.pi - arcs) > 1e-3))
    problem = OcpProblem(alpha, d, beta)
    for word in ("RS+R", "RS-R"):
        sol = solve_word(problem, word, starts=3)
        assert sol is not None
        assert sum(sol.lengths) == pytest.approx(float(closed[word].length), rel=1e-6)
        end = integrate_word(problem, sol.word, sol.durations)
        assert problem.end_error(end) < 1e-7


@settings(max_examples=10, deadline=None)
@given(alpha=angles, d=distances)
# Drawn by earlier random runs, where random guesses of the free turn failed: RS- was
# not found (2.5, 9.0625) or found 2π too long (2.625, 11), RS+ missed (4.5646, 0.6223).
@example(alpha=2.5, d=9.0625)
@example(alpha=2.625, d=11.0)
@example(alpha=4.564568314368394, d=0.6222885281427977)
@example(alpha=2.4509106934531997, d=41.980580823643834)
def test_restricted_free_words_match_the_closed_form(alpha: float, d: float) -> None:
    # The solver's own guesses only (no closed-form warm start): an independent check
    # of the two-segment closed forms.
    closed = free_word_lengths(alpha, d, family="paper")
    problem = OcpProblem(alpha, d)
    for word, batch in closed.items():
        sol = solve_word(problem, parse_word(word), starts=3)
        if not np.isfinite(batch.length):
            assert sol is None
        else:
            assert sol is not None
            assert sum(sol.lengths) == pytest.approx(float(batch.length), rel=1e-6)


@pytest.mark.parametrize(("alpha", "d"), [(5.75, 4.0), (6.0, 8.0), (5.625, 5.0)])
def test_restricted_rs_plus_with_a_nearly_full_first_arc(alpha: float, d: float) -> None:
    # Cases found by random exploration of the property test above, kept as fixed cases:
    # with random guesses of the free turn, RS+ with a first arc near 2π was missed or
    # found 2π too long; the guesses spread evenly over (0, 2π) find it.
    closed = float(free_word_lengths(alpha, d)["RS+"].length)
    sol = solve_word(OcpProblem(alpha, d), parse_word("RS+"), starts=3)
    assert sol is not None and sum(sol.lengths) == pytest.approx(closed, rel=1e-6)


def test_time_objective_scales_segment_by_its_speed() -> None:
    problem = OcpProblem(0.0, 3.0, 0.0, objective="time")
    sol = solve_word(problem, "RS+R")
    assert sol is not None and sol.cost == pytest.approx(3.0 / 0.37)
    assert sol.compact().name == "S+"


def test_too_short_word_is_rejected() -> None:
    with pytest.raises(ValueError, match="segments"):
        solve_word(OcpProblem(0.0, 3.0, 0.0), "S+")


# --------------------------------------------------------------------------- unrestricted


@pytest.mark.parametrize(("alpha", "beta", "d"), [
    (0.0, 5 * math.pi / 3, 1.0),   # small right turn: forward, turn, back up
    (math.pi / 2, 0.0, 5.0),
    (2.41, 6.26, 20.0),
])
def test_straight_arc_straight_beats_the_closed_form(alpha: float, beta: float, d: float) -> None:
    closed = prescribed_word_lengths(alpha, beta, d)
    shortest_closed = min(float(closed["RS+R"].length), float(closed["RS-R"].length))
    reference = srs_reference(alpha, beta, d)
    assert reference < shortest_closed - 1.0
    result = solve_unrestricted(OcpProblem(alpha, d, beta))
    assert result.upper_bound == pytest.approx(reference, rel=1e-7)
    assert result.best is not None and len(result.best.word) == 3
    assert result.best.word[1] == "R" and result.best.word[0] != result.best.word[2]


@settings(max_examples=8, deadline=None)
@given(alpha=angles, beta=angles, d=st.sampled_from([1.0, 2.0, 5.0]))
@example(alpha=1e-9, beta=0.0, d=1.0)
def test_enumeration_is_never_worse_than_every_known_word(alpha: float, beta: float,
                                                          d: float) -> None:
    closed = prescribed_word_lengths(alpha, beta, d)
    known = min(float(closed["RS+R"].length), float(closed["RS-R"].length),
                srs_reference(alpha, beta, d))
    best, _ = enumerate_words(OcpProblem(alpha, d, beta))
    assert best is not None
    assert best.cost <= known + 1e-6 * known
    # A solution may stop END_TOLERANCE short of the goal, so it may undercut the bound
    # by that much (seen: 0.99999996 against 1 at alpha = 1e-9, beta = 0, d = 1).
    assert best.cost >= elementary_lower_bound(OcpProblem(alpha, d, beta)) - 2 * END_TOLERANCE


def test_relaxed_value_is_near_the_best_word_on_its_grid() -> None:
    result = solve_unrestricted(OcpProblem(0.0, 1.0, 5 * math.pi / 3))
    assert result.relaxed is not None
    # the grid restricts the relaxed controls: its value is close to, not far below, the word
    assert abs(result.gap) < 0.05 * result.upper_bound


# --------------------------------------------------------------------------- CIA and words


def test_cia_returns_an_integral_input_unchanged() -> None:
    choice = np.array([0] * 6 + [2] * 5 + [1] * 5)
    weights = np.eye(3)[choice]
    out = combinatorial_integral_approximation(weights, 0.5, min_dwell=2, max_switches=2)
    assert np.array_equal(out, choice)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 1000), dwell=st.integers(1, 3), switches=st.integers(1, 4))
def test_cia_respects_switches_and_dwell(seed: int, dwell: int, switches: int) -> None:
    weights = np.random.default_rng(seed).dirichlet(np.ones(3), 10)
    out = combinatorial_integral_approximation(weights, 0.1, min_dwell=dwell,
                                               max_switches=switches)
    changes = np.flatnonzero(out[1:] != out[:-1]) + 1
    assert len(changes) <= switches
    runs = np.diff(np.concatenate([[0], changes, [len(out)]]))
    assert np.all(runs[1:-1] >= dwell) if len(runs) > 2 else True


def test_canonical_words_are_alternating() -> None:
    words = canonical_words(5)
    assert len(words) == len(set(words))
    for word in words:
        for a, b in itertools.pairwise(word):
            assert a != b and "R" in (a, b)
    assert ("R", "S+", "R") in words and ("S-", "R", "S+") in words


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("kwargs", [
    {"alpha": math.nan, "d": 1.0}, {"alpha": 0.0, "d": -1.0}, {"alpha": 0.0, "d": math.inf},
    {"alpha": 0.0, "d": 1.0, "beta": math.nan}, {"alpha": 0.0, "d": 1.0, "objective": "fuel"},
])
def test_bad_problem_raises_value_error(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        OcpProblem(**kwargs)


def test_bad_word_and_solver_raise() -> None:
    problem = OcpProblem(0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="word"):
        solve_word(problem, "RL")
    with pytest.raises(ValueError, match="solver"):
        solve_word(problem, "RS+R", solver="snopt")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="weights"):
        combinatorial_integral_approximation(np.ones((4, 2)), 0.1)
