"""The best path into a goal disc (hybrid.disc_goals): against a fine grid of the disc's
boundary, the point goal, the distance bound, and the path itself."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid.disc_goals import best_to_disc, time_to_disc
from hybrid.geometry import Pose
from hybrid.modes import PAPER_MODES
from hybrid.planner import plan
from hybrid.words import cost_rates, free_word_lengths, word_cost


def _starts(n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)  # the campaign: goal 1.5-15 R_min, any heading
    return rng.uniform(0.0, 2 * math.pi, n), rng.uniform(1.5, 15.0, n)


def _to_centre(alpha: np.ndarray, d: np.ndarray) -> np.ndarray:
    words = free_word_lengths(alpha, d, objective="time")
    rates = cost_rates("time")
    return np.min(np.stack([np.where(b.feasible, word_cost(w, np.nan_to_num(b.segments),
                                                           rates), np.inf)
                            for w, b in words.items()]), axis=0)


def test_the_disc_is_reached_sooner_than_its_centre_but_not_before_the_distance_allows():
    alpha, d = _starts(40)
    disc = time_to_disc(alpha, d, 0.25)
    centre = _to_centre(alpha, d)
    assert np.all(disc <= centre + 1e-12)
    assert np.median(centre - disc) > 0.5  # about 0.68 s of the 300-start campaign
    fastest = max(PAPER_MODES[m].speed for m in ("S+", "S-", "R"))
    assert np.all(disc >= (d - 0.25) / fastest - 1e-9)


def test_the_search_is_not_beaten_by_a_4096_point_boundary_grid():
    alpha, d = _starts(8)
    found = best_to_disc(alpha, d, 0.5)
    theta = np.arange(4096) * (2 * math.pi / 4096)
    for a, dd, cost in zip(alpha, d, found.cost, strict=True):
        qx, qy = dd + 0.5 * np.cos(theta), 0.5 * np.sin(theta)
        grid = _to_centre(a - np.arctan2(qy, qx), np.hypot(qx, qy))
        assert cost <= grid.min() + 1e-9


def test_the_path_ends_on_the_disc_and_takes_the_reported_time():
    alpha, d = _starts(6)
    found = best_to_disc(alpha, d, 1.0)
    for a, dd, cost, word, th in zip(alpha, d, found.cost, found.word, found.theta, strict=True):
        point = (dd + math.cos(th), math.sin(th))
        path = plan(Pose(0.0, 0.0, float(a)), *point, objective="time")
        end = path.end_pose()
        assert math.hypot(end.x - dd, end.y) == pytest.approx(1.0, abs=1e-9)
        assert path.duration == pytest.approx(cost, rel=1e-9) and path.word == word


def test_inside_the_disc_and_bad_input():
    found = best_to_disc(np.array([0.3, 1.0]), np.array([0.2, 3.0]), 0.5)
    assert found.cost[0] == 0.0 and found.word[0] == "" and np.isnan(found.theta[0])
    assert found.cost[1] > 0.0
    with pytest.raises(ValueError, match="radius must be >= 0"):
        best_to_disc(0.0, 3.0, -1.0)
    with pytest.raises(ValueError, match="alpha must be finite"):
        best_to_disc(math.nan, 3.0, 1.0)
    # a smaller disc takes longer, and radius 0 is the point goal
    small, large = best_to_disc(1.0, 6.0, 0.1).cost, best_to_disc(1.0, 6.0, 1.0).cost
    assert large < small < float(_to_centre(np.array([1.0]), np.array([6.0]))[0]) + 1e-12
