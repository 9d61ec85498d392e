"""The losses against hand-computed values, and the ndiv gradient against finite differences."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ndiv_train.train.losses import (d_hinge_loss, g_hinge_loss, kl_standard_normal, l2_loss, mode_seeking_loss,
                               ndiv_loss, ndiv_loss_fused, pairwise_distance, row_normalized, vae_loss)


def test_pairwise_distance_values():
    x = torch.tensor([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]])
    expected = torch.tensor([[0.0, 5.0, 1.0], [5.0, 0.0, math.sqrt(18.0)], [1.0, math.sqrt(18.0), 0.0]])
    assert torch.allclose(pairwise_distance(x), expected)


def test_ndiv_loss_hand_computed():
    # z = 0, 1, 3 -> rows [0,1,3]/4, [1,0,2]/3, [3,2,0]/5; a = 0, 1, 1 -> rows [0,1,1]/2, [1,0,0], [1,0,0]
    # relu(0.8 Dz - Da) off the diagonal: 0.6-0.5 = 0.1, 0.8*2/3 - 0 = 8/15, 0.8*0.4 - 0 = 0.32, all else < 0
    z = torch.tensor([[0.0], [1.0], [3.0]])
    a = torch.tensor([[0.0], [1.0], [1.0]])
    expected = (0.1 + 8.0 / 15.0 + 0.32) / 6.0
    assert ndiv_loss(z, a, alpha=0.8).item() == pytest.approx(expected, rel=1e-6)
    assert ndiv_loss(z, z, alpha=0.8).item() == 0.0  # a copy of the latent spread: alpha < 1, nothing to push


def test_ndiv_loss_batches_states_as_a_mean():
    torch.manual_seed(0)
    z, a = torch.rand(3, 8, 4), torch.rand(3, 8, 2)
    per_state = torch.stack([ndiv_loss(z[k], a[k]) for k in range(3)])
    assert torch.allclose(ndiv_loss(z, a), per_state.mean())


def test_identical_samples_give_finite_loss_and_gradient():
    z = torch.rand(6, 3)
    a = torch.zeros(6, 2, requires_grad=True)  # a fully collapsed generator
    loss = ndiv_loss(z, a)
    loss.backward()
    assert torch.isfinite(loss) and loss.item() > 0
    assert torch.isfinite(a.grad).all()
    zeros = torch.zeros(4, 2, requires_grad=True)
    ndiv_loss(zeros.detach(), zeros).backward()
    assert torch.isfinite(zeros.grad).all()


def _formula_with_constant_normaliser(z: np.ndarray, a: np.ndarray, a_norm: np.ndarray, alpha: float) -> float:
    """The loss of the seed in float64 NumPy, with a's row sums frozen at `a_norm`."""
    def dist(x):
        return np.sqrt(((x[:, None] - x[None]) ** 2).sum(-1))

    dz = dist(z) / dist(z).sum(1, keepdims=True)
    da = dist(a) / a_norm
    n = len(z)
    h = np.maximum(alpha * dz - da, 0.0)
    return float((h.sum() - np.trace(h)) / (n * n - n))


def _numeric_gradient(z: np.ndarray, a0: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central differences of the formula in a, its row sums frozen at a0's (as the detach does)."""
    frozen = np.sqrt(((a0[:, None] - a0[None]) ** 2).sum(-1)).sum(1, keepdims=True)
    numeric = np.zeros_like(a0)
    for idx in np.ndindex(a0.shape):
        up, down = a0.copy(), a0.copy()
        up[idx] += eps
        down[idx] -= eps
        numeric[idx] = (_formula_with_constant_normaliser(z, up, frozen, 0.8)
                        - _formula_with_constant_normaliser(z, down, frozen, 0.8)) / (2 * eps)
    return numeric


@pytest.mark.parametrize("loss", [ndiv_loss, ndiv_loss_fused])
def test_gradient_equals_the_formula_with_a_constant_normaliser(loss):
    rng = np.random.default_rng(1)
    z = rng.random((5, 3))
    a0 = rng.normal(size=(5, 2)) * 0.3
    a = torch.tensor(a0, requires_grad=True)
    loss(torch.tensor(z), a, alpha=0.8).backward()
    numeric = _numeric_gradient(z, a0)
    assert np.abs(numeric).max() > 1e-3  # the check is not vacuous
    np.testing.assert_allclose(a.grad.numpy(), numeric, atol=1e-7)
    # ... and differs from the gradient with the normaliser differentiated (so detach matters)
    b = torch.tensor(a0, requires_grad=True)
    d = pairwise_distance(b)
    da = d / d.sum(-1, keepdim=True)
    dz = row_normalized(pairwise_distance(torch.tensor(z)))
    mask = ~torch.eye(5, dtype=torch.bool)
    (torch.relu(0.8 * dz - da) * mask).sum().div(20).backward()
    assert not np.allclose(b.grad.numpy(), numeric, atol=1e-5)


@pytest.mark.parametrize("shape", [(7, 2), (3, 9, 2), (2, 2, 6, 3)])
def test_fused_ndiv_loss_equals_the_reference_in_value_and_gradient(shape):
    torch.manual_seed(0)
    z = torch.rand(*shape[:-1], 4, dtype=torch.float64)
    a0 = torch.randn(*shape, dtype=torch.float64) * 0.4
    a0[..., 1, :] = a0[..., 0, :]  # two identical samples: a zero distance, no gradient through it
    values, grads = [], []
    for loss in (ndiv_loss, ndiv_loss_fused):
        a = a0.clone().requires_grad_()
        value = loss(z, a, alpha=0.8)
        (3.0 * value).backward()  # a non-unit upstream gradient
        values.append(value.item())
        grads.append(a.grad)
    assert values[0] > 0 and values[1] == pytest.approx(values[0], rel=1e-12)
    assert grads[0].abs().max() > 1e-3  # the check is not vacuous
    torch.testing.assert_close(grads[1], grads[0], rtol=1e-10, atol=1e-12)


def test_fused_ndiv_loss_of_a_collapsed_generator_is_finite():
    a = torch.zeros(5, 2, requires_grad=True)
    loss = ndiv_loss_fused(torch.rand(5, 3), a)
    loss.backward()
    assert loss.item() > 0 and torch.equal(a.grad, torch.zeros(5, 2))
    with pytest.raises(ValueError, match="N >= 2"):
        ndiv_loss_fused(torch.rand(1, 2), torch.rand(1, 2))


def test_hinge_losses_hand_computed():
    real, fake = torch.tensor([2.0, 0.5]), torch.tensor([-2.0, 0.0])
    assert d_hinge_loss(real, fake).item() == pytest.approx((0 + 0.5) / 2 + (0 + 1.0) / 2)
    assert g_hinge_loss(fake).item() == pytest.approx(1.0)


def test_kl_and_reconstruction_hand_computed():
    assert kl_standard_normal(torch.zeros(3, 2), torch.zeros(3, 2)).item() == 0.0
    mu, logvar = torch.tensor([[1.0, 2.0]]), torch.tensor([[0.0, math.log(4.0)]])
    # per dim 0.5 * (var + mu^2 - 1 - log var): 0.5 * 1 + 0.5 * (4 + 4 - 1 - log 4)
    assert kl_standard_normal(mu, logvar).item() == pytest.approx(0.5 + 0.5 * (7.0 - math.log(4.0)))
    assert l2_loss(torch.tensor([1.0, 3.0]), torch.tensor([0.0, 0.0])).item() == pytest.approx(5.0)
    total, rec, kl = vae_loss(torch.tensor([[1.0, 1.0]]), torch.zeros(1, 2), mu, logvar, kl_weight=0.5)
    assert rec.item() == pytest.approx(2.0) and total.item() == pytest.approx(2.0 + 0.5 * kl.item())


def test_ndiv_loss_rejects_a_single_sample():
    with pytest.raises(ValueError):
        ndiv_loss(torch.rand(1, 2), torch.rand(1, 2))


def test_mode_seeking_loss_hand_computed():
    # pairs (0, 2) and (1, 3): |da| = 1 and 3 over |dz| = 0.5 and 0.5 -> ratios 2 and 6, mean 4
    z = torch.tensor([[0.0], [0.5], [0.5], [1.0]])
    a = torch.tensor([[0.0], [0.0], [1.0], [3.0]])
    assert mode_seeking_loss(z, a, eps=0.0).item() == pytest.approx(0.25)
