"""Tests of the S±RS± closed form: its path reaches the goal; the complete family is never
longer than the paper's RS±R and beats it somewhere."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid.modes import propagate
from hybrid.words import SRS_WORDS, prescribed_word_lengths, straight_arc_straight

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
