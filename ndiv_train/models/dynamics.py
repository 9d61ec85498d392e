"""F(state feature, action) -> next state: the low-dimensional next state (standardised) and,
for image tasks, the autoencoder feature of the next image (decoded to pixels by the AE decoder)."""
from __future__ import annotations

import torch
from torch import nn

from ndiv_train.models.generator import mlp


class ForwardDynamics(nn.Module):
    def __init__(self, feature_dim: int, action_dim: int, state_dim: int, image_feature_dim: int = 0,
                 hidden: int = 128):
        super().__init__()
        self.state_dim = state_dim
        self.net = mlp([feature_dim + action_dim, hidden, hidden, hidden, state_dim + image_feature_dim])

    def forward(self, feature: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (next_state (..., S) standardised, next image feature (..., F_img); empty for low-dim runs)."""
        if feature.dim() == action.dim() - 1:
            feature = feature.unsqueeze(-2).expand(*action.shape[:-1], feature.shape[-1])
        out = self.net(torch.cat([feature, action], dim=-1))
        return out[..., : self.state_dim], out[..., self.state_dim:]
