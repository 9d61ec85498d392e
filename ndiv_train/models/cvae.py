"""The cVAE baseline's encoder q(z | action, state); its decoder is the Generator, prior N(0, I)."""
from __future__ import annotations

import torch
from torch import nn

from ndiv_train.models.generator import mlp


class PosteriorEncoder(nn.Module):
    def __init__(self, feature_dim: int, action_dim: int, latent_dim: int, hidden: int = 128):
        super().__init__()
        self.net = mlp([action_dim + feature_dim, hidden, hidden, 2 * latent_dim])

    def forward(self, action: torch.Tensor, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (mu, logvar), each (..., N, latent_dim); logvar clamped so exp() cannot overflow."""
        if feature.dim() == action.dim() - 1:
            feature = feature.unsqueeze(-2).expand(*action.shape[:-1], feature.shape[-1])
        mu, logvar = self.net(torch.cat([action, feature], dim=-1)).chunk(2, dim=-1)
        return mu, logvar.clamp(-12.0, 8.0)
