"""The `smoothed` reference row: the training actions replayed with Gaussian noise (a kernel density
estimate that ignores the state), its kernel std picked by the training actions alone, leaving each out
in turn (specs/evaluation.md, section 4). Pure NumPy/SciPy.

On Table 1's data this row is stronger than `train` on the metrics that see shape: across h it matches
ndiv on ball and beats it on rope on every metric but coverage (docs/results.md, "A smoothed replay of
the training actions").
"""
from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

# the kernel stds the pick chooses from (normalised box); Table 1's data picks 0.04 (ball), 0.05 (rope), 0.1 (roller)
GRID = (0.003, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.025, 0.03, 0.04, 0.05, 0.07, 0.1, 0.12, 0.15, 0.2, 0.3)


def log_likelihoods(train: np.ndarray, grid=GRID) -> dict:
    """{h: mean log-density of each training action (k, A) under the Gaussian kernel estimate (std h) of
    the others}: leave-one-out likelihood cross-validation. Scoring the 60 validation actions instead
    picked from a flatter, noisier curve (on 500 + 60 draws of N(0, 0.2^2): 0.015-0.03 where leaving one
    out gave 0.07-0.1, and Silverman's rule 0.06)."""
    x = np.asarray(train, np.float64)
    d2 = ((x[:, None, :] - x[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    return {h: float(np.mean(logsumexp(-d2 / (2 * h * h), axis=1) - np.log(len(x) - 1)
                             - x.shape[1] * np.log(np.sqrt(2 * np.pi) * h))) for h in grid}


def pick_std(train: np.ndarray, grid=GRID) -> float:
    """The h of the grid under which the training actions, each left out in turn, are likeliest (the first of ties)."""
    ll = log_likelihoods(train, grid)
    return max(ll, key=ll.get)


def into_box(actions: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """Normalised actions with the periodic dims (angles) wrapped into [-1, 1) and the others clipped to [-1, 1]."""
    return np.where(periodic, np.mod(actions + 1.0, 2.0) - 1.0, np.clip(actions, -1.0, 1.0))


def smoothed(pool: np.ndarray, h: float, n: int, periodic: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """n draws of the kernel density estimate of `pool` (k, A): a pooled action drawn uniformly plus N(0, h^2)."""
    picked = np.asarray(pool, np.float64)[rng.integers(0, len(pool), n)]
    return into_box(picked + h * rng.standard_normal(picked.shape), periodic)


def periodic_dims(region, action_dim: int) -> np.ndarray:
    """(A,) bool: the action dims a hidden set wraps (its `period`; none for a family without one)."""
    return np.asarray(getattr(region, "period", np.zeros(action_dim)), np.float64) > 0
