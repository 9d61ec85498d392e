"""Sample-based distances and scores of specs/evaluation.md, section 2, on (n, d) arrays.

Pure NumPy/SciPy (no torch, no Warp), so they score samples from any framework. Lower is better
for the distances (FD, SW, JSD); higher for the rest.
"""
from __future__ import annotations

import itertools

import numpy as np

DISTANCE_CHUNK = 1024  # rows of the pairwise-distance matrix held in memory at once


def _as_2d(x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return x[:, None] if x.ndim == 1 else x


def _sqrt_psd(matrix: np.ndarray) -> np.ndarray:
    """Symmetric square root of a symmetric PSD matrix; round-off negative eigenvalues clipped to 0."""
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2)
    return (vectors * np.sqrt(np.clip(values, 0.0, None))) @ vectors.T


def frechet_distance(x, y) -> float:
    """Squared Frechet distance |mu_x - mu_y|^2 + tr(S_x + S_y - 2 (S_x S_y)^1/2) of fitted Gaussians.

    tr (S_x S_y)^1/2 is the sum of square roots of the eigenvalues of the symmetric PSD matrix
    S_x^1/2 S_y S_x^1/2 (similar to S_x S_y): always real, finite for singular covariances.
    """
    x, y = _as_2d(x), _as_2d(y)
    mu = x.mean(0) - y.mean(0)
    sx = np.atleast_2d(np.cov(x, rowvar=False))
    sy = np.atleast_2d(np.cov(y, rowvar=False))
    root = _sqrt_psd(sx)
    middle = np.linalg.eigvalsh(root @ sy @ root)
    trace_sqrt = np.sqrt(np.clip(middle, 0.0, None)).sum()
    return float(max(mu @ mu + np.trace(sx) + np.trace(sy) - 2.0 * trace_sqrt, 0.0))


def _w2_squared_1d(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Squared W2 between the columns of u (n, p) and v (m, p), exact for empirical distributions."""
    u, v = np.sort(u, axis=0), np.sort(v, axis=0)
    if len(u) == len(v):
        return ((u - v) ** 2).mean(0)
    # Quantile functions are step functions; integrate their squared difference on the merged levels.
    levels = np.union1d(np.arange(1, len(u) + 1) / len(u), np.arange(1, len(v) + 1) / len(v))
    widths = np.diff(np.concatenate([[0.0], levels]))
    mid = levels - widths / 2
    iu = np.minimum((mid * len(u)).astype(int), len(u) - 1)
    iv = np.minimum((mid * len(v)).astype(int), len(v) - 1)
    return (widths[:, None] * (u[iu] - v[iv]) ** 2).sum(0)


def sliced_wasserstein(x, y, projections: int = 256, seed: int = 0) -> float:
    """Sliced 2-Wasserstein distance (not squared), over `projections` fixed random unit directions."""
    x, y = _as_2d(x), _as_2d(y)
    d = x.shape[1]
    if d == 1:
        return float(np.sqrt(_w2_squared_1d(x, y)[0]))
    directions = np.random.default_rng(seed).standard_normal((d, projections))
    directions /= np.linalg.norm(directions, axis=0, keepdims=True)
    return float(np.sqrt(_w2_squared_1d(x @ directions, y @ directions).mean()))


def histogram(x: np.ndarray, low: np.ndarray, high: np.ndarray, bins: int) -> np.ndarray:
    """Normalised histogram on a bins^d grid; samples outside the box land in the edge bins."""
    cells = np.floor((x - low) / (high - low) * bins).astype(np.int64)
    cells = np.clip(cells, 0, bins - 1)
    flat = np.ravel_multi_index(tuple(cells.T), (bins,) * x.shape[1])
    counts = np.bincount(flat, minlength=bins ** x.shape[1]).astype(np.float64)
    return counts / counts.sum()


def _kl_terms(a: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Per bin a log2(a / m), 0 where a = 0 (0 log 0 = 0; where a > 0 the mixture m is > 0 too, so no
    epsilon is needed)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(a > 0, a * np.log2(a / m), 0.0)


def jsd_of_histograms(p: np.ndarray, q: np.ndarray) -> float:
    """JSD (log base 2) of two normalised histograms on the same grid."""
    m = 0.5 * (p + q)
    kl = lambda a: float(_kl_terms(a, m)[a > 0].sum())
    return max(0.5 * kl(p) + 0.5 * kl(q), 0.0)


def jsd_by_bin(x, y, low, high, bins: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For d <= 2: the histograms p, q of `jensen_shannon` (flat, bins^d) and each bin's share of it."""
    x, y = _as_2d(x), _as_2d(y)
    if x.shape[1] > 2:
        raise ValueError(f"jsd_by_bin needs at most 2 dimensions, got {x.shape[1]}")
    p, q = histogram(x, low, high, bins), histogram(y, low, high, bins)
    m = 0.5 * (p + q)
    return p, q, 0.5 * (_kl_terms(p, m) + _kl_terms(q, m))


def jensen_shannon(x, y, low, high, bins: int = 20) -> float:
    """JSD (log base 2, in [0, 1]) of histograms over [low, high]; for d > 2 the mean over 2-D pairs."""
    x, y = _as_2d(x), _as_2d(y)
    d = x.shape[1]
    low = np.broadcast_to(np.asarray(low, np.float64), (d,))
    high = np.broadcast_to(np.asarray(high, np.float64), (d,))
    groups = [list(range(d))] if d <= 2 else [list(p) for p in itertools.combinations(range(d), 2)]
    values = [jsd_of_histograms(histogram(x[:, g], low[g], high[g], bins), histogram(y[:, g], low[g], high[g], bins))
              for g in groups]
    return float(np.mean(values))


def _kth_neighbour_radius(points: np.ndarray, k: int) -> np.ndarray:
    """Distance from each point to its k-th nearest other point."""
    from scipy.spatial import cKDTree

    distances, _ = cKDTree(points).query(points, k=k + 1)
    return distances[:, k]


def _ball_counts(queries: np.ndarray, centers: np.ndarray, *radii: np.ndarray) -> list[np.ndarray]:
    """Per radii array: for each query, how many balls B(centers_i, radii_i) contain it.

    Chunked brute force; one distance pass serves every radii array (the costly part at n = 10,000).
    """
    counts = [np.empty(len(queries), np.int64) for _ in radii]
    c2 = (centers ** 2).sum(1)
    r2 = [r[None] ** 2 + 1e-12 for r in radii]
    for start in range(0, len(queries), DISTANCE_CHUNK):
        q = queries[start:start + DISTANCE_CHUNK]
        d2 = (q ** 2).sum(1)[:, None] + c2[None] - 2.0 * q @ centers.T
        for out, bound in zip(counts, r2):
            out[start:start + len(q)] = (d2 <= bound).sum(1)
    return counts


def coverage_density(real, fake, k: int = 5) -> tuple[float, float]:
    """(coverage, density) of Naeem et al. 2020 with k-NN balls around the real samples."""
    real, fake = _as_2d(real), _as_2d(fake)
    from scipy.spatial import cKDTree

    radii = _kth_neighbour_radius(real, k)
    density = _ball_counts(fake, real, radii)[0].sum() / (k * len(fake))
    nearest_fake, _ = cKDTree(fake).query(real, k=1)
    coverage = float((nearest_fake <= radii + 1e-12).mean())
    return coverage, float(density)


def precision_recall(real, fake, k: int = 3) -> tuple[float, float]:
    """(precision, recall) of Kynkaanniemi et al. 2019: each side inside the other's k-NN manifold."""
    real, fake = _as_2d(real), _as_2d(fake)
    precision = (_ball_counts(fake, real, _kth_neighbour_radius(real, k))[0] > 0).mean()
    recall = (_ball_counts(real, fake, _kth_neighbour_radius(fake, k))[0] > 0).mean()
    return float(precision), float(recall)


def manifold_scores(real, fake, k_density: int = 5, k_precision: int = 3) -> dict:
    """coverage_density and precision_recall together, sharing the real-ball distance pass."""
    real, fake = _as_2d(real), _as_2d(fake)
    from scipy.spatial import cKDTree

    r_density, r_precision = _kth_neighbour_radius(real, k_density), _kth_neighbour_radius(real, k_precision)
    in_density, in_precision = _ball_counts(fake, real, r_density, r_precision)
    nearest_fake, _ = cKDTree(fake).query(real, k=1)
    recall = (_ball_counts(real, fake, _kth_neighbour_radius(fake, k_precision))[0] > 0).mean()
    return {"coverage": float((nearest_fake <= r_density + 1e-12).mean()),
            "density": float(in_density.sum() / (k_density * len(fake))),
            "precision": float((in_precision > 0).mean()), "recall": float(recall)}


def validity(labels: np.ndarray) -> float:
    """Fraction of samples inside the valid set, from their component labels (-1 = outside)."""
    return float((np.asarray(labels) >= 0).mean())


def mode_coverage(labels, truth_labels, num_components: int, share: float = 0.1) -> tuple[float, int]:
    """(fraction, count) of components receiving >= max(1, share * n * p_k) samples, p_k from the truth."""
    labels, truth_labels = np.asarray(labels), np.asarray(truth_labels)
    counts = np.bincount(labels[labels >= 0], minlength=num_components)[:num_components]
    truth = np.bincount(truth_labels[truth_labels >= 0], minlength=num_components)[:num_components]
    needed = np.maximum(1.0, share * len(labels) * truth / max(truth.sum(), 1))
    hit = int((counts >= needed).sum())
    return hit / num_components, hit
