"""The `smoothed` reference row (evaluation/smoothing.py): its likelihood, its kernel pick and its draws."""
from __future__ import annotations

import numpy as np
from scipy.stats import multivariate_normal

from ndiv_train.evaluation import smoothing


def direct_log_likelihood(train: np.ndarray, y: np.ndarray, h: float) -> float:
    """Mean log of the kernel mixture at each y, one Gaussian pdf at a time."""
    cov = h * h * np.eye(train.shape[1])
    return float(np.mean([np.log(np.mean([multivariate_normal.pdf(p, mean=c, cov=cov) for c in train])) for p in y]))


def test_log_likelihoods_equal_the_mixture_of_gaussian_pdfs_of_the_others():
    train = np.random.default_rng(0).uniform(-1, 1, (30, 3))
    ll = smoothing.log_likelihoods(train, grid=(0.1, 0.3))
    for h in (0.1, 0.3):
        direct = np.mean([direct_log_likelihood(np.delete(train, i, 0), train[i:i + 1], h) for i in range(len(train))])
        assert np.isclose(ll[h], direct, rtol=1e-9)


def test_the_pick_follows_the_data_spread():
    # Silverman's rule for normal data, 1.06 sigma n^(-1/5), gives 0.3 sigma at n = 500: 0.006 and 0.06
    for seed in (1, 2, 3):
        x = np.random.default_rng(seed).standard_normal((500, 1))
        assert smoothing.pick_std(0.02 * x) in (0.005, 0.0075)
        assert smoothing.pick_std(0.2 * x) in (0.05, 0.07, 0.1)
    assert smoothing.pick_std(np.zeros((1, 2))) == smoothing.GRID[0]  # nothing to leave out


def test_draws_are_a_pooled_action_plus_the_kernel_noise_wrapped_into_the_box():
    pool = np.array([[0.999, 0.999], [-0.999, -0.999]])
    periodic = np.array([False, True])
    drawn = smoothing.smoothed(pool, 0.05, 4000, periodic, np.random.default_rng(1))
    rng = np.random.default_rng(1)
    raw = pool[rng.integers(0, 2, 4000)] + 0.05 * rng.standard_normal((4000, 2))
    assert np.allclose(drawn[:, 0], np.clip(raw[:, 0], -1, 1), rtol=0, atol=1e-12)  # clipped onto the face
    assert np.allclose(drawn[:, 1], np.mod(raw[:, 1] + 1, 2) - 1, rtol=0, atol=1e-12)  # the angle wraps
    assert (drawn[:, 1] < 1).all() and (drawn[:, 1] >= -1).all() and (drawn[:, 0] == 1.0).mean() > 0.2
    assert (smoothing.periodic_dims(object(), 2) == [False, False]).all()  # a family without a period


def test_past_max_queries_an_even_subset_is_scored_against_every_action(monkeypatch):
    train = np.random.default_rng(4).uniform(-1, 1, (40, 2))
    full = smoothing.log_likelihoods(train, grid=(0.2,))[0.2]
    monkeypatch.setattr(smoothing, "CHUNK", 3)  # blocks of 3 queries give the same sums
    assert np.isclose(smoothing.log_likelihoods(train, grid=(0.2,))[0.2], full, rtol=1e-12)
    monkeypatch.setattr(smoothing, "MAX_QUERIES", 5)  # actions 0, 10, 20, 29, 39, each against the 39 others
    direct = np.mean([direct_log_likelihood(np.delete(train, i, 0), train[i:i + 1], 0.2) for i in (0, 10, 20, 29, 39)])
    assert np.isclose(smoothing.log_likelihoods(train, grid=(0.2,))[0.2], direct, rtol=1e-9)
