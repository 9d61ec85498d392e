"""G(state feature, z) -> action in the normalised box [-1, 1] of the file's action_low/high.

The output layer is linear and samples are clipped to the box (TrainedRun.sample_actions): with a
tanh output the cGAN on the ball task drove its samples into a saturated box corner where no
gradient comes back (validity 0.000 at 4000 steps, seed 1); with a linear one it collapses onto a
real mode (validity 0.675) as a cGAN should, and ndiv keeps its five modes (benchmarks/).
"""
from __future__ import annotations

import torch
from torch import nn


def mlp(sizes: list[int], final=None) -> nn.Sequential:
    layers = []
    for k, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if k < len(sizes) - 2:
            layers.append(nn.LeakyReLU(0.2))
    if final is not None:
        layers.append(final)
    return nn.Sequential(*layers)


class Generator(nn.Module):
    """Also the decoder p(a | z, s) of the cVAE, so the baselines share one backbone."""

    def __init__(self, feature_dim: int, latent_dim: int, action_dim: int, hidden: int = 128):
        super().__init__()
        self.latent_dim = latent_dim
        self.net = mlp([feature_dim + latent_dim, hidden, hidden, hidden, action_dim])

    def forward(self, feature: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """feature (..., F) broadcast against z (..., N, dz) -> actions (..., N, A)."""
        if feature.dim() == z.dim() - 1:
            feature = feature.unsqueeze(-2).expand(*z.shape[:-1], feature.shape[-1])
        return self.net(torch.cat([feature, z], dim=-1))
