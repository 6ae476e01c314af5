"""Tests of hybrid.noise: the counter-based noise streams."""

from __future__ import annotations

import numpy as np
from scipy import stats

from hybrid.noise import state_noise


def test_gaussian_noise_statistics() -> None:
    z = np.vstack([state_noise(99, np.arange(4000), k, "gauss") for k in range(5)])
    for col in z.T:
        assert stats.kstest(col, "norm").pvalue > 1e-4
    assert np.max(np.abs(np.corrcoef(z.T) - np.eye(3))) < 0.03


def test_uniform_noise_statistics() -> None:
    u = state_noise(5, np.arange(20000), 3, "uniform")
    assert u.min() >= -1.0 and u.max() < 1.0
    for col in u.T:
        assert stats.kstest(col, "uniform", args=(-1, 2)).pvalue > 1e-4


def test_noise_is_a_function_of_key_run_and_step() -> None:
    full = state_noise(7, np.arange(50), 12, "gauss")
    assert np.array_equal(state_noise(7, [31, 4], 12, "gauss"), full[[31, 4]])
    assert not np.allclose(state_noise(7, np.arange(50), 13, "gauss"), full)
    assert not np.allclose(state_noise(8, np.arange(50), 12, "gauss"), full)
