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
MAX_QUERIES = 1000  # actions scored for the pick (all of them up to this; a 600-sample file has 540)
MAX_POOL = 20000  # actions the pick's estimate is made of (the row itself draws from all of them)
CHUNK = 256  # queries per distance block: 256 x k doubles


def log_likelihoods(train: np.ndarray, grid=GRID) -> dict:
    """{h: mean log-density of each training action (k, A) under the Gaussian kernel estimate (std h) of
    the others}: leave-one-out likelihood cross-validation. Scoring the 60 validation actions instead
    picked from a flatter, noisier curve (on 500 + 60 draws of N(0, 0.2^2): 0.015-0.03 where leaving one
    out gave 0.07-0.1, and Silverman's rule 0.06). Past MAX_POOL actions the estimate is made of an evenly
    spaced MAX_POOL of them (its h then a little wider than all of them would pick), and past MAX_QUERIES
    an evenly spaced MAX_QUERIES of those are scored, in chunks: memory O(CHUNK MAX_POOL); 0.2 s for 540
    actions here, 15 s for 100,000 (beside another job)."""
    x = np.asarray(train, np.float64)
    x = x[evenly(len(x), MAX_POOL)]
    queries = evenly(len(x), MAX_QUERIES)
    total = {h: 0.0 for h in grid}
    for i in range(0, len(queries), CHUNK):
        q = queries[i:i + CHUNK]
        d2 = ((x[q, None, :] - x[None]) ** 2).sum(-1)
        d2[np.arange(len(q)), q] = np.inf  # each query left out of its own estimate
        for h in grid:
            total[h] += float(np.sum(logsumexp(-d2 / (2 * h * h), axis=1)))
    const = lambda h: np.log(len(x) - 1) + x.shape[1] * np.log(np.sqrt(2 * np.pi) * h)  # noqa: E731
    return {h: total[h] / len(queries) - const(h) for h in grid}


def evenly(k: int, m: int) -> np.ndarray:
    """min(k, m) indices spread evenly over range(k), first and last included."""
    return np.unique(np.linspace(0, k - 1, min(k, m)).round().astype(int))


def pick_std(train: np.ndarray, grid=GRID) -> float:
    """The h of the grid under which the training actions, each left out in turn, are likeliest (the first of
    ties; the grid's first h when there are fewer than two actions to leave out)."""
    if len(train) < 2:
        return grid[0]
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
