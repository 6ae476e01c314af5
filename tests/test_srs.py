"""Tests of the S±RS± closed form: its path reaches the goal; the complete family is never
longer than the paper's RS±R and beats it somewhere."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid.modes import propagate
from hybrid.words import (
    SRS_WORDS,
    free_word_lengths,
    prescribed_word_lengths,
    straight_arc_straight,
)

angles = st.floats(0.0, 2.0 * math.pi, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(alpha=angles, beta=angles, d=st.floats(0.0, 30.0, allow_nan=False))
def test_srs_path_ends_on_the_goal_pose(alpha: float, beta: float, d: float) -> None:
    s1, phi, s2 = (float(v) for v in straight_arc_straight(alpha, beta, d))
    if math.isnan(phi):
        assert abs(math.sin(alpha - beta)) < 1e-8
        return
    pose = propagate(np.array([0.0, 0.0, alpha]), 1.0, 0.0, s1)  # signed straight
    pose = propagate(pose, 1.0, -1.0, phi)  # clockwise unit-radius arc
    pose = propagate(pose, 1.0, 0.0, s2)
    scale = 1.0 + abs(s1) + abs(s2)
    assert math.hypot(pose[0] - d, pose[1]) < 1e-9 * scale
    assert abs(math.remainder(pose[2] - beta, 2 * math.pi)) < 1e-9


def test_family_is_never_longer_than_the_closed_forms_and_beats_them_somewhere() -> None:
    a, b = np.meshgrid(np.linspace(0, 2 * math.pi, 37), np.linspace(0, 2 * math.pi, 37))
    words = prescribed_word_lengths(a, b, 1.0)
    paper = np.minimum(words["RS+R"].length, words["RS-R"].length)
    srs = np.stack([words[w].length for w in SRS_WORDS])
    length = np.minimum(paper, srs.min(axis=0))
    assert np.all(length <= paper)
    better = length < paper - 1e-9
    assert better.any()
    # one S±RS± word fits a query (the signs of its straights name it), two or four where
    # a straight is zero, none where the heading lines are parallel
    s1, phi, s2 = straight_arc_straight(a, b, 1.0)
    zeros = (np.abs(s1) < 1e-12).astype(int) + (np.abs(s2) < 1e-12)
    fitting = np.isfinite(srs).sum(axis=0)
    assert np.all(np.where(np.isnan(phi), fitting == 0, fitting == 2 ** zeros))


lengths = st.floats(0.0, 20.0, allow_nan=False)


def _drive(pose: np.ndarray, word: tuple[tuple[str, float], ...]) -> np.ndarray:
    """Integrate unit-radius segments: S+ / S- straights and clockwise R arcs."""
    moves = {"S+": (1.0, 0.0), "S-": (-1.0, 0.0), "R": (1.0, -1.0)}
    for mode, n in word:
        pose = propagate(pose, *moves[mode], n)
    return pose


@settings(max_examples=100, deadline=None)
@given(theta=angles, p=lengths, q=lengths)
def test_cusp_lemma(theta: float, p: float, q: float) -> None:
    """S+(p) R_π S-(q) ends on the pose of R_π S-(p+q), and S-(p) R_π S+(q) on that of
    R_π S+(p+q), at the same length (docs/optimality.md, step 4)."""
    start = np.array([0.0, 0.0, theta])
    for first, last in (("S+", "S-"), ("S-", "S+")):
        cusp = _drive(start, ((first, p), ("R", math.pi), (last, q)))
        merged = _drive(start, (("R", math.pi), (last, p + q)))
        np.testing.assert_allclose(cusp[:2], merged[:2], atol=1e-9 * (1 + p + q))
        assert abs(math.remainder(cusp[2] - merged[2], 2 * math.pi)) < 1e-12


def _random_queries(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    return (rng.uniform(0, 2 * math.pi, n), rng.uniform(0, 2 * math.pi, n),
            np.exp(rng.uniform(math.log(0.05), math.log(50.0), n)))


def test_strictly_optimal_srs_paths_are_cusp_words_with_an_arc_below_pi() -> None:
    """Where an S±RS± path is strictly shorter than RS±R it is S+RS- or S-RS+ with an arc
    under π, as the maximum principle's heading windows require (step 5)."""
    a, b, d = _random_queries(20_000)
    words = prescribed_word_lengths(a, b, d)
    paper = np.minimum(words["RS+R"].length, words["RS-R"].length)
    for word in SRS_WORDS:
        strict = words[word].length < paper - 1e-9
        if word in ("S+RS+", "S-RS-"):
            assert not strict.any(), word
        else:
            assert strict.sum() > 500  # the cusp words do win, often
            assert np.all(words[word].segments[strict, 1] < math.pi)


def test_free_heading_optimum_ends_as_transversality_requires() -> None:
    """Free heading: a cusp path beats every two-segment word only as S+RS-, and its
    final S- is 2 tan(φ/2) long — the length at which λ_θ reaches 0 (step 7)."""
    a, _, d = _random_queries(2_000)
    words = free_word_lengths(a, d)
    two = np.min(np.stack([words[w].length for w in ("RS+", "RS-", "S+R", "S-R")]), axis=0)
    for word in SRS_WORDS:
        strict = words[word].length < two - 1e-9
        if word != "S+RS-":
            assert not strict.any(), word
            continue
        assert strict.sum() > 100
        _, phi, s2 = words[word].segments[strict].T
        np.testing.assert_allclose(s2, 2 * np.tan(phi / 2), rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("objective", ["length", "time"])
def test_the_compiled_free_srs_search_gives_the_numpy_bits(objective, monkeypatch) -> None:
    # hybrid.free_srs_kernel runs the grid and the golden section of the NumPy search
    # with the same float operations: the same segments, bit for bit.
    import hybrid.free_srs as free_srs
    from hybrid.words import free_word_lengths

    rng = np.random.default_rng(5)
    alpha, d = rng.uniform(-7.0, 7.0, 600), rng.uniform(0.0, 20.0, 600)
    alpha[:4], d[:4] = (0.0, np.pi, -np.pi / 2, 1e-9), (0.0, 1e-9, 2.0, 5.0)
    compiled = free_word_lengths(alpha, d, objective=objective)
    monkeypatch.setattr(free_srs, "_compiled", lambda: None)
    reference = free_word_lengths(alpha, d, objective=objective)
    for word, batch in reference.items():
        assert np.array_equal(compiled[word].segments, batch.segments, equal_nan=True), word
