"""D(action | state feature): a score per (action, state); spectral norm on every weight layer."""
from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm


class Discriminator(nn.Module):
    def __init__(self, feature_dim: int, action_dim: int, hidden: int = 128, action_scale: float = 1.0):
        super().__init__()
        self.action_scale = action_scale  # spectral norm makes D ~1-Lipschitz in its input: this sets it in the action
        sizes = [action_dim + feature_dim, hidden, hidden, hidden, 1]
        layers = []
        for k, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers.append(spectral_norm(nn.Linear(a, b)))
            if k < len(sizes) - 2:
                layers.append(nn.LeakyReLU(0.2))
        self.net = nn.Sequential(*layers)

    def forward(self, action: torch.Tensor, feature: torch.Tensor) -> torch.Tensor:
        """action (..., N, A), feature (..., F) or (..., N, F) -> scores (..., N)."""
        if feature.dim() == action.dim() - 1:
            feature = feature.unsqueeze(-2).expand(*action.shape[:-1], feature.shape[-1])
        return self.net(torch.cat([self.action_scale * action, feature], dim=-1)).squeeze(-1)
