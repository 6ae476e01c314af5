"""The landscape behind the paper's Fig. 3 and 5 (analysis.landscape)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from analysis.landscape import (
    critical_angles,
    free_heading_optimum,
    increase_summary,
    shortest_word_label,
    sup_increase,
    two_segment_increase,
)
from hybrid.geometry import Pose
from hybrid.planner import plan
from hybrid.words import free_word_lengths


@pytest.mark.parametrize(("alpha", "d"), [(math.pi / 6, 10.0), (7 * math.pi / 6, 10.0),
                                          (1.0, 0.5), (4.0, 3.0)])
def test_critical_angles_separate_constant_label_regions(alpha, d):
    angles = critical_angles(alpha, d)
    assert angles, "the shortest word always changes somewhere on the circle of beta"
    for bc in angles:
        left = shortest_word_label(alpha, bc - 1e-9, d)
        right = shortest_word_label(alpha, bc + 1e-9, d)
        assert left != right
    # Between consecutive critical angles the label is constant.
    edges = [*angles, angles[0] + 2 * math.pi]
    for lo, hi in itertools.pairwise(edges):
        inner = np.linspace(lo, hi, 200)[1:-1]
        assert len(set(shortest_word_label(alpha, inner, d).tolist())) == 1


def test_paper_fig3_regions():
    # Paper §III-B: for (pi/6, 10) both words are optimal on [0, beta_c] and only RS+R
    # above; for (7pi/6, 10) only RS-R on [0, beta_c] and both above.
    a1 = critical_angles(math.pi / 6, 10.0)
    assert shortest_word_label(math.pi / 6, 0.5 * a1[0], 10.0) == 0
    assert shortest_word_label(math.pi / 6, 0.5 * (a1[0] + a1[1]), 10.0) == 1
    a2 = critical_angles(7 * math.pi / 6, 10.0)
    assert shortest_word_label(7 * math.pi / 6, 0.5 * a2[0], 10.0) == -1
    assert shortest_word_label(7 * math.pi / 6, 0.5 * (a2[0] + a2[1]), 10.0) == 0


def test_free_heading_optimum_equals_best_two_segment_word():
    # Two independent computations: a numerical minimisation of the three-segment words
    # over beta, and the closed-form two-segment words.  They must agree.
    alpha = np.linspace(0.0, 2 * math.pi, 97, endpoint=False)
    for d in (0.7, 2.0, 5.0, 20.0):
        opt = free_heading_optimum(alpha, d)
        paper = free_word_lengths(alpha, d, family="paper")
        best = np.min(np.stack([w.length for w in paper.values()]), axis=0)
        np.testing.assert_allclose(opt.length, best, atol=1e-8)


def test_beta_star_attains_the_optimum():
    opt = free_heading_optimum(np.array([0.3, 2.0, 4.5]), 6.0)
    for alpha, beta, length in zip(opt.alpha, opt.beta, opt.length, strict=True):
        path = plan(Pose(0.0, 0.0, float(alpha)), 6.0, 0.0, float(beta))
        assert path.length == pytest.approx(length, abs=1e-8)


def test_two_segment_increase_is_nonnegative():
    alpha = np.linspace(0.0, 2 * math.pi, 120, endpoint=False)
    for rule in ("paper", "best"):
        inc = two_segment_increase(alpha, 5.0, rule)
        assert np.all(inc[np.isfinite(inc)] >= -1e-8)


def test_paper_rule_loses_most_just_below_pi():
    rows = increase_summary([5.0, 10.0, 20.0], n_alpha=360)
    for row in rows:
        assert row["max_increase"] > 1.0
        assert abs(row["argmax_alpha"] - math.pi) < 0.1
        assert row["sup_increase"] > row["max_increase"]  # the grid understates it
    # The loss shrinks as d grows (paper §III-C: "increases when d decreases").
    maxima = [r["sup_increase"] for r in rows]
    assert maxima == sorted(maxima, reverse=True)


@pytest.mark.parametrize("d", [0.3, 1.0, 2.0, 5.0, 20.0])
def test_the_paper_rules_supremum_is_the_limit_below_pi(d: float) -> None:
    """Derived: at α = π the shortest path backs up straight (length d), while RS+ turns
    by π + 2 atan(1/d) first and then drives d; the rule switches to RS- at α = π, so
    sup = π + 2 atan(1/d), approached from below and never reached."""
    sup = sup_increase(d, "paper")
    assert sup.value == pytest.approx(math.pi + 2 * math.atan(1 / d), abs=1e-9)
    assert sup.alpha == math.pi and not sup.attained
    # no point of a fine grid exceeds it ...
    alpha = np.linspace(0.0, 2 * math.pi, 20_000, endpoint=False)
    inc = two_segment_increase(alpha, d, "paper")
    assert inc[np.isfinite(inc)].max() <= sup.value + 1e-9
    # ... and the loss climbs to it like sqrt(pi - alpha): grids understate it
    gaps = [sup.value - float(two_segment_increase(math.pi - 10.0 ** -k, d, "paper"))
            for k in (3, 5, 7, 9)]  # above WRAP_SNAP (1e-10), where arcs snap to 0
    assert all(g > 0 for g in gaps)
    ratios = [a / b for a, b in itertools.pairwise(gaps)]
    assert all(7 < r < 14 for r in ratios), ratios  # 100 times closer: 10 times smaller


@pytest.mark.parametrize("d", [0.3, 2.0, 10.0])
def test_the_best_words_supremum_bounds_a_fine_grid(d: float) -> None:
    sup = sup_increase(d, "best")
    alpha = np.linspace(0.0, 2 * math.pi, 20_000, endpoint=False)
    inc = two_segment_increase(alpha, d, "best")
    top = float(np.max(inc[np.isfinite(inc)]))
    assert top <= sup.value + 1e-9
    near = float(two_segment_increase(sup.alpha - 1e-9 if not sup.attained else sup.alpha, d,
                                      "best"))
    assert sup.value - near < 1e-3  # reached, or approached at the limit point


def test_increase_summary_is_chunked_and_refuses_absurd_grids() -> None:
    # more points than one chunk: the statistics equal those of one direct evaluation
    n = 40_000
    row = increase_summary([2.0], n_alpha=n)[0]
    alpha = np.arange(n) * (2 * math.pi / n)
    inc = two_segment_increase(alpha, 2.0, "paper")
    assert row["max_increase"] == pytest.approx(float(np.max(inc)))
    assert row["mean_increase"] == pytest.approx(float(np.mean(inc)))
    with pytest.raises(ValueError, match="n_alpha must be <= 10,000,000"):
        increase_summary([1.0], n_alpha=360_000_000)


def test_bad_arguments():
    with pytest.raises(ValueError, match="d must be >= 0"):
        critical_angles(0.0, -1.0)
    with pytest.raises(ValueError, match="alpha must be finite"):
        free_heading_optimum(math.nan, 1.0)
    with pytest.raises(ValueError, match="rule"):
        two_segment_increase(0.0, 1.0, "worst")  # type: ignore[arg-type]
