"""ndiv_train.metrics against closed forms, SciPy and POT."""
import numpy as np
import pytest
from scipy import linalg
from scipy.spatial import distance

from ndiv_train.evaluation import metrics


def test_fd_matches_scipy_sqrtm_formula_on_the_sample_moments():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((500, 3)) @ rng.standard_normal((3, 3))
    y = rng.standard_normal((400, 3)) @ rng.standard_normal((3, 3)) + 0.5
    sx, sy = np.cov(x, rowvar=False), np.cov(y, rowvar=False)
    covmean = linalg.sqrtm(sx @ sy).real
    expected = ((x.mean(0) - y.mean(0)) ** 2).sum() + np.trace(sx + sy - 2 * covmean)
    assert metrics.frechet_distance(x, y) == pytest.approx(expected, rel=1e-9)


def test_fd_of_two_known_gaussians_is_the_squared_closed_form():
    rng = np.random.default_rng(1)
    n = 200_000
    x = rng.normal([0.0, 0.0], [1.0, 2.0], size=(n, 2))
    y = rng.normal([1.0, -1.0], [3.0, 0.5], size=(n, 2))
    # Diagonal covariances: |mu|^2 + sum (sigma_x - sigma_y)^2 = 2 + (4 + 2.25) = 8.25 (squared form).
    assert metrics.frechet_distance(x, y) == pytest.approx(8.25, rel=0.01)
    assert metrics.frechet_distance(x, x) == pytest.approx(0.0, abs=1e-9)


def test_fd_is_finite_for_a_collapsed_sample_and_for_d_above_n():
    rng = np.random.default_rng(2)
    y = rng.standard_normal((1000, 2))
    collapsed = np.full((1000, 2), 3.0)
    expected = ((3.0 - y.mean(0)) ** 2).sum() + np.trace(np.cov(y, rowvar=False))
    assert metrics.frechet_distance(collapsed, y) == pytest.approx(expected, rel=1e-9)
    wide = rng.standard_normal((5, 20))  # rank-deficient covariance
    value = metrics.frechet_distance(wide, rng.standard_normal((5, 20)))
    assert np.isfinite(value) and value > 0


def test_jsd_identical_is_zero_and_disjoint_is_its_maximum_one_in_base_2():
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, size=(5000, 2))
    assert metrics.jensen_shannon(x, x, -1, 1, bins=20) == pytest.approx(0.0, abs=1e-12)
    left = rng.uniform(-1, -0.1, size=(3000, 2))
    right = rng.uniform(0.1, 1, size=(2000, 2))
    assert metrics.jensen_shannon(left, right, -1, 1, bins=20) == pytest.approx(1.0, abs=1e-12)


def test_jsd_agrees_with_scipy_and_keeps_out_of_box_mass_in_edge_bins():
    rng = np.random.default_rng(4)
    x, y = rng.normal(0, 0.4, (4000, 2)), rng.normal(0.2, 0.5, (3000, 2))
    hx = np.histogram2d(*np.clip(x, -1, 1 - 1e-9).T, bins=20, range=[[-1, 1], [-1, 1]])[0].ravel()
    hy = np.histogram2d(*np.clip(y, -1, 1 - 1e-9).T, bins=20, range=[[-1, 1], [-1, 1]])[0].ravel()
    expected = distance.jensenshannon(hx, hy, base=2) ** 2  # scipy returns the square root
    assert metrics.jensen_shannon(x, y, -1, 1, bins=20) == pytest.approx(expected, rel=1e-9)
    outside = np.full((100, 2), 5.0)
    corner = np.full((100, 2), 0.99)
    assert metrics.jensen_shannon(outside, corner, -1, 1) == pytest.approx(0.0, abs=1e-12)


def test_jsd_above_two_dims_is_the_mean_over_coordinate_pairs():
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-1, 1, (3000, 4)), rng.uniform(-1, 1, (3000, 4))
    y[:, 3] = rng.uniform(0, 1, 3000)  # only pairs involving dim 3 differ
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    expected = np.mean([metrics.jensen_shannon(x[:, [i, j]], y[:, [i, j]], -1, 1) for i, j in pairs])
    assert metrics.jensen_shannon(x, y, -1, 1) == pytest.approx(expected, rel=1e-12)
    with_3 = np.mean([metrics.jensen_shannon(x[:, [i, 3]], y[:, [i, 3]], -1, 1) for i in range(3)])
    assert with_3 > 3 * metrics.jensen_shannon(x[:, :3], y[:, :3], -1, 1)


def test_jsd_by_bin_splits_jensen_shannon_over_its_histogram_bins():
    rng = np.random.default_rng(9)
    x, y = rng.normal(0, 0.3, (2000, 2)), rng.uniform(-1, 1, (3000, 2))
    p, q, share = metrics.jsd_by_bin(x, y, -1, 1, 20)
    assert p.shape == q.shape == share.shape == (400,) and p.sum() == pytest.approx(1) and q.sum() == pytest.approx(1)
    assert (share >= 0).all() and share.sum() == pytest.approx(metrics.jensen_shannon(x, y, -1, 1, 20), abs=1e-12)
    assert share[(p > 0) & (q == 0)] == pytest.approx(0.5 * p[(p > 0) & (q == 0)])  # a bin only x fills: p/2
    with pytest.raises(ValueError, match="at most 2"):
        metrics.jsd_by_bin(rng.uniform(size=(10, 3)), rng.uniform(size=(10, 3)), 0, 1)


def test_sliced_wasserstein_closed_forms_and_pot():
    rng = np.random.default_rng(6)
    x = rng.standard_normal((3000, 1))
    assert metrics.sliced_wasserstein(x, x + 0.7) == pytest.approx(0.7, rel=1e-9)  # 1-D: exact W2
    x2 = rng.standard_normal((2000, 2))
    shift = np.array([0.6, -0.8])
    # A translation t: SW2^2 = E_theta (theta . t)^2 = |t|^2 / d, so SW2 = 1 / sqrt(2) here.
    assert metrics.sliced_wasserstein(x2, x2 + shift, projections=4000) == pytest.approx(2 ** -0.5, rel=0.03)
    assert metrics.sliced_wasserstein(x2, x2) == pytest.approx(0.0, abs=1e-12)


def test_one_dimensional_w2_of_unequal_samples_matches_pot():
    import ot  # POT (dev extra): an independent reference implementation
    rng = np.random.default_rng(6)
    u, v = rng.standard_normal(700), rng.normal(0.3, 2.0, 450)  # unequal sizes
    w2_squared = ot.wasserstein_1d(u, v, p=2)
    assert metrics.sliced_wasserstein(u, v) ** 2 == pytest.approx(float(w2_squared), rel=1e-6)


def _naive_balls(queries, centers, k):
    radii = np.sort(distance.cdist(centers, centers), axis=1)[:, k]
    return distance.cdist(queries, centers) <= radii[None]


def test_coverage_density_precision_recall_match_their_definitions():
    rng = np.random.default_rng(7)
    real, fake = rng.standard_normal((300, 2)), rng.normal(0.5, 0.7, (250, 2))
    inside = _naive_balls(fake, real, 5)  # (fake, real)
    coverage, density = metrics.coverage_density(real, fake, k=5)
    assert density == pytest.approx(inside.sum() / (5 * len(fake)))
    assert coverage == pytest.approx(inside.any(axis=0).mean())
    precision, recall = metrics.precision_recall(real, fake, k=3)
    assert precision == pytest.approx(_naive_balls(fake, real, 3).any(axis=1).mean())
    assert recall == pytest.approx(_naive_balls(real, fake, 3).any(axis=1).mean())
    together = metrics.manifold_scores(real, fake)
    assert together == {"coverage": coverage, "density": density, "precision": precision, "recall": recall}
    far = real + 100.0
    assert metrics.coverage_density(real, far) == (0.0, 0.0)
    assert metrics.precision_recall(real, far) == (0.0, 0.0)
    assert metrics.precision_recall(real, real) == (1.0, 1.0)


def test_validity_and_mode_coverage_use_the_share_threshold():
    truth = np.repeat(np.arange(4), 250)  # four equal components
    labels = np.concatenate([np.zeros(600, int), np.ones(380, int), np.full(15, 2), np.full(5, -1)])
    assert metrics.validity(labels) == pytest.approx(0.995)
    # component 2 has 15 < 0.1 * 1000 * 0.25 = 25 samples, component 3 none: two of four hit
    assert metrics.mode_coverage(labels, truth, 4) == (0.5, 2)
    assert metrics.mode_coverage(truth, truth, 4) == (1.0, 4)
