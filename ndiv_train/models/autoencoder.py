"""State autoencoders: the encoder gives the state feature that conditions G, D, F and the cVAE.

Conv path for image states (uint8 HxWx3, any size >= 16), MLP path for low-dimensional state
vectors (standardised by the trainer). Both expose encode(x) -> (B, feature_dim) and decode(f).
Features are layer-normalised (zero mean, unit variance over their dims, no learned scale) so
G, D and F see inputs of a fixed size whatever the encoder learnt.
"""
from __future__ import annotations

import math

import torch
from torch import nn
import torch.nn.functional as F

GRID = 4  # the encoder pools to GRID x GRID before its linear layer, whatever the image size


def images_to_tensor(images, device=None) -> torch.Tensor:
    """uint8 (B, H, W, 3) array or tensor -> float (B, 3, H, W) in [-1, 1]."""
    x = torch.as_tensor(images, device=device)
    return x.permute(0, 3, 1, 2).float().div(127.5).sub(1.0)


def tensor_to_images(x: torch.Tensor):
    """float (B, 3, H, W) in [-1, 1] -> uint8 numpy (B, H, W, 3)."""
    return x.clamp(-1, 1).add(1).mul(127.5).round().to(torch.uint8).permute(0, 2, 3, 1).cpu().numpy()


def conv_stack(image_size: int, width: int, channels: int = 3) -> tuple[nn.Sequential, int, int]:
    """(the encoder's strided convolutions of `channels`-channel images pooled to GRID x GRID, its output
    channels, its number of halvings)."""
    downs = max(1, int(math.log2(image_size // GRID)))
    layers = []
    for k in range(downs):
        out = min(width * 2**k, 64)
        layers += [nn.Conv2d(channels, out, 4, stride=2, padding=1), nn.LeakyReLU(0.2)]
        channels = out
    return nn.Sequential(*layers, nn.AdaptiveAvgPool2d(GRID)), channels, downs


class ConvAutoencoder(nn.Module):
    def __init__(self, image_size: int, feature_dim: int, width: int = 16):
        super().__init__()
        self.image_size, self.feature_dim = image_size, feature_dim
        self.encoder_conv, channels, downs = conv_stack(image_size, width)
        self.encoder_fc = nn.Linear(channels * GRID * GRID, feature_dim)
        self.decoder_fc = nn.Sequential(nn.Linear(feature_dim, channels * GRID * GRID), nn.LeakyReLU(0.2))
        ups = []
        for k in reversed(range(downs)):
            out = 3 if k == 0 else min(width * 2 ** (k - 1), 64)
            ups.append(nn.ConvTranspose2d(channels, out, 4, stride=2, padding=1))
            if k:
                ups.append(nn.LeakyReLU(0.2))
            channels = out
        self.decoder_conv = nn.Sequential(*ups)
        self._channels = self.encoder_fc.in_features // (GRID * GRID)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return F.layer_norm(self.encoder_fc(self.encoder_conv(x).flatten(1)), (self.feature_dim,))

    def decode(self, f: torch.Tensor) -> torch.Tensor:
        h = self.decoder_fc(f).view(len(f), self._channels, GRID, GRID)
        x = self.decoder_conv(h)
        if x.shape[-1] != self.image_size:  # sizes that are not GRID * 2^k
            x = F.interpolate(x, size=(self.image_size, self.image_size), mode="bilinear", align_corners=False)
        return torch.tanh(x)

    def forward(self, x: torch.Tensor, with_feature: bool = False):
        """The reconstruction; with_feature: (reconstruction, feature)."""
        f = self.encode(x)
        return (self.decode(f), f) if with_feature else self.decode(f)


class ConvStateEncoder(nn.Module):
    """The forward model's own image encoder (`f_encoder = "state"`): the autoencoder's convolutions and
    layer-normalised feature, trained in stage 1 to regress the true state through `head` (no decoder)."""

    def __init__(self, image_size: int, feature_dim: int, target_width: int, hidden: int = 128, width: int = 16,
                 coords: bool = False):
        super().__init__()
        self.feature_dim, self.coords = feature_dim, coords
        self.conv, channels, _ = conv_stack(image_size, width, 5 if coords else 3)
        self.fc = nn.Linear(channels * GRID * GRID, feature_dim)
        self.head = nn.Sequential(nn.Linear(feature_dim, hidden), nn.LeakyReLU(0.2), nn.Linear(hidden, target_width))

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        if self.coords:  # CoordConv (Liu et al. 2018): each pixel's x and y in [-1, 1] as two more channels
            b, _, h, w = x.shape
            y, x_ = torch.meshgrid(torch.linspace(-1, 1, h, device=x.device, dtype=x.dtype),
                                   torch.linspace(-1, 1, w, device=x.device, dtype=x.dtype), indexing="ij")
            x = torch.cat([x, x_.expand(b, 1, h, w), y.expand(b, 1, h, w)], 1)
        return F.layer_norm(self.fc(self.conv(x).flatten(1)), (self.feature_dim,))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The state read out of the image (the readout target of models/dynamics.py)."""
        return self.head(self.encode(x))


class MlpAutoencoder(nn.Module):
    def __init__(self, state_dim: int, feature_dim: int, hidden: int = 128):
        super().__init__()
        self.feature_dim = feature_dim
        self.encoder = nn.Sequential(nn.Linear(state_dim, hidden), nn.LeakyReLU(0.2), nn.Linear(hidden, feature_dim))
        self.decoder = nn.Sequential(nn.Linear(feature_dim, hidden), nn.LeakyReLU(0.2), nn.Linear(hidden, state_dim))

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return F.layer_norm(self.encoder(x), (self.feature_dim,))

    def decode(self, f: torch.Tensor) -> torch.Tensor:
        return self.decoder(f)

    def forward(self, x: torch.Tensor, with_feature: bool = False):
        """The reconstruction; with_feature: (reconstruction, feature)."""
        f = self.encode(x)
        return (self.decode(f), f) if with_feature else self.decode(f)
