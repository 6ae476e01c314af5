"""The time objective: the words only it needs (hybrid.time_words), the fastest path of
the planner, and the numerical search that must find what the closed forms find."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.ocp import OcpProblem, enumerate_words
from hybrid.geometry import Pose, wrap_pi
from hybrid.modes import PAPER_MODES, propagate
from hybrid.planner import plan
from hybrid.time_words import cusp_angle
from hybrid.words import (
    PAPER_FREE_WORDS,
    TIME_FREE_WORDS,
    TIME_PRESCRIBED_WORDS,
    cost_rates,
    free_word_lengths,
    parse_word,
    word_cost,
    word_lengths,
)

coord = st.floats(-30.0, 30.0, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)
DELTA = math.acos(0.37 / 0.41)


def _drive(alpha: float, word: str, segments: np.ndarray) -> np.ndarray:
    """Integrate unit-radius segments from the planning-frame start, independently."""
    moves = {"S+": (1.0, 0.0), "S-": (-1.0, 0.0), "R": (1.0, -1.0)}
    pose = np.array([0.0, 0.0, alpha])
    for mode, n in zip(parse_word(word), segments, strict=True):
        pose = propagate(pose, *moves[mode], float(n))
    return pose


def test_the_cusp_angle_of_the_papers_speeds() -> None:
    assert cusp_angle(PAPER_MODES) == pytest.approx(DELTA) == pytest.approx(math.radians(25.52),
                                                                          abs=1e-3)


@settings(max_examples=400, deadline=None)
@given(alpha=st.floats(0.0, 2 * math.pi), beta=st.floats(0.0, 2 * math.pi),
       d=st.floats(0.05, 50.0), word=st.sampled_from(TIME_PRESCRIBED_WORDS + TIME_FREE_WORDS))
def test_time_words_end_on_the_goal_with_their_fixed_arcs(alpha, beta, d, word) -> None:
    free = word in TIME_FREE_WORDS
    batch = word_lengths(alpha, None if free else beta, d, objective="time")[word]
    if not np.isfinite(batch.length):
        return
    end = _drive(alpha, word, batch.segments)
    scale = 1.0 + float(batch.length)
    assert math.hypot(end[0] - d, end[1]) < 1e-9 * scale
    if not free:
        assert abs(math.remainder(end[2] - beta, 2 * math.pi)) < 1e-9 * scale
    arcs = batch.segments[[k for k, m in enumerate(parse_word(word)) if m == "R"]]
    assert np.any(np.isclose(arcs, math.pi - DELTA))  # the arc next to an S- is π - δ
    assert np.all(arcs <= math.pi - DELTA + 1e-12)  # and the other stays in its window
    if free:  # transversality fixes the last S-
        tail = (1 / 0.41 + 1 / 0.37) * 0.37 / math.sin(DELTA)
        assert batch.segments[-1] == pytest.approx(tail)


@settings(max_examples=300, deadline=None)
@given(coord, coord, angle, coord, coord, st.one_of(st.none(), angle))
def test_the_fastest_path_is_never_slower_than_the_shortest(x, y, th, gx, gy, phi) -> None:
    fastest = plan(Pose(x, y, th), gx, gy, phi, objective="time")
    shortest = plan(Pose(x, y, th), gx, gy, phi)
    assert fastest.duration <= shortest.duration * (1 + 1e-12)
    assert fastest.length >= shortest.length * (1 - 1e-12)
    end = fastest.end_pose()
    d = math.hypot(gx - x, gy - y)
    assert math.hypot(end.x - gx, end.y - gy) <= 1e-9 * max(1.0, d + fastest.length)
    if phi is not None:
        assert abs(float(wrap_pi(end.theta - phi))) <= 1e-9 * max(1.0, fastest.length)


def _free_starts(n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """The issue's campaign: goal 1.5-15 R_min away, heading uniform (fixed seed)."""
    rng = np.random.default_rng(0)
    return rng.uniform(0.0, 2 * math.pi, n), rng.uniform(1.5, 15.0, n)


def _fastest_times(alpha: np.ndarray, d: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    rates = cost_rates("time")
    words = free_word_lengths(alpha, d, objective="time")
    times = {w: np.where(b.feasible, word_cost(w, np.nan_to_num(b.segments), rates), np.inf)
             for w, b in words.items()}
    return times, np.min(np.stack(list(times.values())), axis=0)


def test_cusp_words_are_faster_than_every_two_segment_word_from_some_starts() -> None:
    alpha, d = _free_starts()
    times, best = _fastest_times(alpha, d)
    two = np.min(np.stack([times[w] for w in PAPER_FREE_WORDS]), axis=0)
    faster = two - best > 1e-9
    assert 20 <= faster.sum() <= 45  # 32 of these 300 starts
    assert (two - best).max() > 2.8  # by up to 4.2 s
    winners = {w for w, t in times.items() if np.any(faster & (t <= best + 1e-12))}
    assert winners == {"S-RS+", "S+RS-"}
    # the maximum principle in time: their arc is π - δ (an S- next to the arc) ...
    s_minus_first = free_word_lengths(alpha, d, objective="time")["S-RS+"]
    wins = faster & (times["S-RS+"] <= best + 1e-12)
    np.testing.assert_allclose(s_minus_first.segments[wins, 1], math.pi - DELTA, atol=1e-9)


@pytest.mark.parametrize(("alpha", "d"), [
    (2.2764479911589937, 3.1456799880266346),
    (2.556928441765936, 12.396767056262114),
    (6.16900929244083, 5.304679435518798),
])
def test_the_enumeration_finds_the_fastest_cusp_word(alpha: float, d: float) -> None:
    # Three of the 31 starts whose S-RS+ or S+RS- the SQP-based enumeration missed (it
    # found 1 of 32); IPOPT on the short words finds every one.
    _, best = _fastest_times(np.array([alpha]), np.array([d]))
    found, _ = enumerate_words(OcpProblem(alpha, d, None, "time"))
    assert found is not None and found.cost == pytest.approx(float(best[0]), rel=1e-7)


def test_batch_equals_scalar_under_the_time_objective() -> None:
    # more than 8 free queries take the vectorised search, up to 8 the scalar one
    rng = np.random.default_rng(5)
    alpha, beta = rng.uniform(0, 2 * math.pi, 40), rng.uniform(0, 2 * math.pi, 40)
    d = np.exp(rng.uniform(math.log(0.05), math.log(50.0), 40))
    for heading in (beta, None):
        batch = word_lengths(alpha, heading, d, objective="time")
        for k in range(0, 40, 7):
            one = word_lengths(float(alpha[k]), None if heading is None else float(beta[k]),
                               float(d[k]), objective="time")
            assert set(one) == set(batch)
            for w, b in one.items():
                np.testing.assert_allclose(b.segments, batch[w].segments[k], rtol=1e-9,
                                           atol=1e-9, equal_nan=True, err_msg=w)
