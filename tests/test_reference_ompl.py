"""Independent references nobody here wrote: OMPL's Reeds–Shepp and Dubins distances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid.geometry import Pose
from hybrid.planner import plan
from hybrid.words import (
    FREE_WORDS,
    TIME_FREE_WORDS,
    free_word_lengths,
    prescribed_word_lengths,
    word_lengths,
)

ob = pytest.importorskip("ompl.base")


class _Space:
    """An OMPL SE(2) curve space with unit turning radius, queried in the planning frame."""

    def __init__(self, space: object) -> None:
        self.space = space
        self.a, self.b, self.c = (space.allocState() for _ in range(3))  # type: ignore[attr-defined]

    def set(self, alpha: float, beta: float, d: float) -> None:
        self.a.setX(0.0), self.a.setY(0.0), self.a.setYaw(alpha)
        self.b.setX(d), self.b.setY(0.0), self.b.setYaw(beta)

    def distance(self, alpha: float, beta: float, d: float) -> float:
        self.set(alpha, beta, d)
        return float(self.space.distance(self.a, self.b))  # type: ignore[attr-defined]

    def headings(self, n: int = 400) -> np.ndarray:
        out = []
        for t in np.linspace(0.0, 1.0, n + 1):
            self.space.interpolate(self.a, self.b, float(t), self.c)  # type: ignore[attr-defined]
            out.append(self.c.getYaw())
        return np.unwrap(out)


@pytest.fixture(scope="module")
def reeds_shepp() -> _Space:
    return _Space(ob.ReedsSheppStateSpace(1.0))


@pytest.fixture(scope="module")
def dubins() -> _Space:
    return _Space(ob.DubinsStateSpace(1.0))


def _queries(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, 2 * math.pi, n), rng.uniform(0, 2 * math.pi, n),
                            rng.uniform(0.0, 15.0, n)])


def test_reeds_shepp_is_a_lower_bound_for_every_prescribed_path(reeds_shepp):
    # Reeds–Shepp cars may also turn left and reverse on arcs, at unit speed: every one
    # of our paths is a Reeds–Shepp path, so the RS optimum can never be longer.
    q = _queries(3000, seed=11)
    words = word_lengths(q[:, 0], q[:, 1], q[:, 2], objective="time")  # every word there is
    for k, (alpha, beta, d) in enumerate(q):
        bound = reeds_shepp.distance(alpha, beta, d)
        for batch in words.values():
            assert bound <= batch.length[k] + 1e-9


def test_reeds_shepp_is_a_lower_bound_for_free_heading_paths(reeds_shepp):
    q = _queries(1500, seed=12)
    for alpha, _, d in q:
        for word in FREE_WORDS + TIME_FREE_WORDS:
            try:
                path = plan(Pose(0.0, 0.0, alpha), d, 0.0, None, word=word, objective="time")
            except ValueError:
                continue
            end = path.end_pose()
            assert reeds_shepp.distance(alpha, end.theta, d) <= path.length + 1e-9


@pytest.mark.parametrize("d", [0.5, 1.0, 3.0, 12.0])
def test_equality_straight_ahead_and_straight_behind(reeds_shepp, d):
    # Ahead: S+ of length d.  Behind: the robot faces away from the goal (alpha = pi)
    # and reverses onto it, S- of length d.  Both are Reeds–Shepp optimal.
    for alpha in (0.0, math.pi):
        rs = reeds_shepp.distance(alpha, alpha, d)
        ours = min(float(b.length) for b in prescribed_word_lengths(alpha, alpha, d).values())
        assert ours == pytest.approx(rs, abs=1e-12)
        assert ours == pytest.approx(d, abs=1e-12)


def test_dubins_lower_bound_and_equality_on_right_only_optima(dubins):
    # RS+R is a Dubins path (forward only), so OMPL's Dubins optimum is a lower bound.
    # Where OMPL's optimal path turns only right (its heading never increases), it is
    # an RSR path and ours must equal it exactly.
    q = _queries(1500, seed=13)
    plus = prescribed_word_lengths(q[:, 0], q[:, 1], q[:, 2])["RS+R"].length
    right_only = 0
    for k, (alpha, beta, d) in enumerate(q):
        bound = dubins.distance(alpha, beta, d)
        assert bound <= plus[k] + 1e-9
        if np.all(np.diff(dubins.headings()) <= 1e-9):
            right_only += 1
            assert plus[k] == pytest.approx(bound, abs=1e-9)
    assert right_only > 200  # the comparison is not vacuous


def test_free_heading_best_word_matches_reeds_shepp_when_rs_goal_is_ours(reeds_shepp):
    # Ahead of the robot (alpha = 0) the best free-heading path is S+ of length d.
    for d in (0.3, 2.0, 9.0):
        best = min(float(b.length) for b in free_word_lengths(0.0, d).values())
        assert best == pytest.approx(reeds_shepp.distance(0.0, 0.0, d), abs=1e-12)
