"""The losses of the seed (Liu et al., CVPR 2019), written exactly; unit-tested in tests/test_losses.py."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def pairwise_distance(x: torch.Tensor) -> torch.Tensor:
    """Euclidean distances (..., N, N) between the rows of x (..., N, d).

    sqrt has an infinite derivative at 0 (the diagonal, identical samples); there the distance is
    set to 0 with a zero gradient, so identical samples never produce NaN.
    """
    squared = (x.unsqueeze(-2) - x.unsqueeze(-3)).pow(2).sum(-1)
    positive = squared > 0
    return torch.where(positive, torch.sqrt(torch.where(positive, squared, torch.ones_like(squared))), 0.0)


def row_normalized(d: torch.Tensor) -> torch.Tensor:
    """Each row divided by its own row sum, the sum DETACHED (a constant in back-prop); all-zero rows stay 0."""
    norm = d.sum(-1, keepdim=True).detach()
    return d / norm.clamp_min(torch.finfo(d.dtype).tiny)


def _pair_count(z: torch.Tensor, a: torch.Tensor) -> int:
    """N, the samples of each state, checked: the ndiv loss compares pairs of matching z and a."""
    n = z.shape[-2]
    if n < 2 or a.shape[-2] != n:
        raise ValueError(f"ndiv_loss needs N >= 2 matching samples, got z {tuple(z.shape)} and a {tuple(a.shape)}")
    return n


def ndiv_loss(z: torch.Tensor, a: torch.Tensor, alpha: float = 0.8) -> torch.Tensor:
    """Normalized diversification: mean over i != j of relu(alpha * Dz_ij - Da_ij).

    z (..., N, dz) latents and a (..., N, da) generated actions of ONE state per leading index;
    the loss is averaged over the N^2 - N off-diagonal pairs and over the leading (state) dims.
    """
    n = _pair_count(z, a)
    dz = row_normalized(pairwise_distance(z))
    da = row_normalized(pairwise_distance(a))
    off_diagonal = ~torch.eye(n, dtype=torch.bool, device=z.device)
    hinge = F.relu(alpha * dz - da) * off_diagonal
    return hinge.sum((-2, -1)).div(n * n - n).mean()


def _distances(x: torch.Tensor) -> torch.Tensor:
    """pairwise_distance without autograd, one (..., N, N) pass per coordinate (no (N, N, d) tensor)."""
    squared = None
    for k in range(x.shape[-1]):
        diff = x[..., :, None, k] - x[..., None, :, k]
        squared = diff * diff if squared is None else squared.addcmul_(diff, diff)
    return squared.sqrt_()


class _FusedNdiv(torch.autograd.Function):
    """ndiv_loss with its gradient written out. With c_ij = [alpha Dz_ij - Da_ij > 0] / rowsum_i(Da)
    (the row sum a constant, as in ndiv_loss), dL/dDa_ij = -c_ij / ((N^2 - N) B), and through
    Da_ij = |a_i - a_j|: dL/da_i = -(a_i sum_j w_ij - sum_j w_ij a_j) / ((N^2 - N) B) with
    w_ij = (c_ij + c_ji) / Da_ij (0 where Da_ij = 0: identical samples get no gradient, as in ndiv_loss)."""

    @staticmethod
    def forward(ctx, z, a, alpha):
        tiny = torch.finfo(a.dtype).tiny
        dz = row_normalized(_distances(z))
        da = _distances(a)
        norm = da.sum(-1, keepdim=True).clamp_min(tiny)
        hinge = dz.mul_(alpha).sub_(da / norm)  # alpha Dz - Da, row-normalised; 0 on the diagonal
        active = hinge > 0
        n = a.shape[-2]
        ctx.scale = 1.0 / ((n * n - n) * (a.numel() // (n * a.shape[-1])))
        ctx.save_for_backward(a, da, active, norm)
        return hinge.clamp_min_(0).sum() * ctx.scale

    @staticmethod
    def backward(ctx, grad_out):
        a, da, active, norm = ctx.saved_tensors
        c = active / norm
        w = c + c.transpose(-1, -2)
        positive = da > 0
        w = torch.where(positive, w / torch.where(positive, da, 1.0), 0.0)
        grad = a * w.sum(-1, keepdim=True) - w @ a
        return None, grad * (-grad_out * ctx.scale), None


def ndiv_loss_fused(z: torch.Tensor, a: torch.Tensor, alpha: float = 0.8) -> torch.Tensor:
    """ndiv_loss, its value and gradient, in about a quarter of the time at N = 512 (tests/test_losses.py
    checks both against ndiv_loss and the gradient against finite differences). Not bit-identical:
    the gradient is summed in another order (relative differences ~1e-6)."""
    _pair_count(z, a)
    return _FusedNdiv.apply(z.detach(), a, float(alpha))


def mode_seeking_loss(z: torch.Tensor, a: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """MSGAN (Mao et al., CVPR 2019): 1 / (mean |a_1 - a_2| / mean |z_1 - z_2| + eps), pairing the
    first half of each state's N samples with the second half (N even; an odd last sample is unused)."""
    half = z.shape[-2] // 2
    if half < 1:
        raise ValueError(f"mode_seeking_loss needs N >= 2 samples, got {tuple(z.shape)}")
    da = (a[..., :half, :] - a[..., half:2 * half, :]).abs().mean(-1)
    dz = (z[..., :half, :] - z[..., half:2 * half, :]).abs().mean(-1)
    return (1.0 / ((da / dz.clamp_min(eps)).mean() + eps))


def d_hinge_loss(real_scores: torch.Tensor, fake_scores: torch.Tensor) -> torch.Tensor:
    """E[relu(1 - D(real|s))] + E[relu(1 + D(G(s,z)|s))] (seed eq. 4)."""
    return F.relu(1.0 - real_scores).mean() + F.relu(1.0 + fake_scores).mean()


def g_hinge_loss(fake_scores: torch.Tensor) -> torch.Tensor:
    """-E[D(G(s,z)|s)] (seed eq. 5, without the ndiv term the trainer adds with weight lambda)."""
    return -fake_scores.mean()


def l2_loss(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean squared error (reconstruction of the autoencoder, forward dynamics)."""
    return (prediction - target).pow(2).mean()


def kl_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)), summed over latent dims, averaged over samples."""
    return (-0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(-1)).mean()


def vae_loss(recon: torch.Tensor, target: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor,
             kl_weight: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(total, reconstruction, kl): squared error summed over action dims, averaged over samples."""
    rec = (recon - target).pow(2).sum(-1).mean()
    kl = kl_standard_normal(mu, logvar)
    return rec + kl_weight * kl, rec, kl
