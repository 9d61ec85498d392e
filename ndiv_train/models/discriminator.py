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
        x = torch.cat([self.action_scale * action, feature], dim=-1)
        for layer in self.net:
            linear = isinstance(layer, nn.Linear)
            x = nn.functional.linear(x, spectral_weight(layer, self.training), layer.bias) if linear else layer(x)
        return x.squeeze(-1)


def spectral_weight(layer: nn.Linear, training: bool) -> torch.Tensor:
    """`layer.weight` under torch's spectral_norm parametrization, by the same operations in the same
    order (one power iteration when training, then W / sigma), without the parametrization's per-call
    Python: D runs twice a ball step, and that machinery is ~0.1 ms a run. The numbers, the state
    dict and the power iteration's buffers are torch's, bit for bit (tests/test_models.py)."""
    parametrized = layer.parametrizations.weight
    w, sn = parametrized.original, parametrized[0]
    if training:
        with torch.no_grad():
            u = torch.mv(w, sn._v)
            sn._u = torch.div(u, u.norm(2, 0, keepdim=True).clamp_min_(sn.eps), out=sn._u)
            v = torch.mv(w.H, sn._u)
            sn._v = torch.div(v, v.norm(2, 0, keepdim=True).clamp_min_(sn.eps), out=sn._v)
    u, v = sn._u.clone(), sn._v.clone()  # autograd keeps them; the next power iteration writes in place
    return w / torch.vdot(u, torch.mv(w, v))
