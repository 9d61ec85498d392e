"""Build the networks of one method from the config and the dataset's sizes."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ndiv_train.models.autoencoder import ConvAutoencoder, MlpAutoencoder, images_to_tensor
from ndiv_train.models.cvae import PosteriorEncoder
from ndiv_train.models.discriminator import Discriminator
from ndiv_train.models.dynamics import ForwardDynamics
from ndiv_train.models.generator import Generator


@dataclass(frozen=True)
class Sizes:
    action_dim: int
    state_dim: int
    image_size: int


def build_models(cfg, sizes: Sizes) -> nn.ModuleDict:
    """ae, gen, dyn always; disc for ndiv/gan; post (q(z|a,s)) for vae. Initialised from cfg.seed."""
    torch.manual_seed(cfg.seed)
    f = cfg.feature_dim
    if cfg.state_encoder == "conv":
        ae = ConvAutoencoder(sizes.image_size, f)
    else:
        ae = MlpAutoencoder(sizes.state_dim, f, cfg.hidden)
    image_feature = f if cfg.state_encoder == "conv" else 0
    models = {
        "ae": ae,
        "gen": Generator(f, cfg.latent_dim, sizes.action_dim, cfg.hidden),
        "dyn": ForwardDynamics(f, sizes.action_dim, sizes.state_dim, image_feature, cfg.hidden),
    }
    if cfg.method == "vae":
        models["post"] = PosteriorEncoder(f, sizes.action_dim, cfg.latent_dim, cfg.hidden)
    else:
        models["disc"] = Discriminator(f, sizes.action_dim, cfg.hidden)
    return nn.ModuleDict(models)


def ae_input(state_encoder: str, images: torch.Tensor, states: torch.Tensor, state_norm) -> torch.Tensor:
    """What the autoencoder sees: the image (conv) or the standardised state vector (mlp)."""
    if state_encoder == "conv":
        return images_to_tensor(images)
    return state_norm.forward(states)


def latent_prior(method: str) -> str:
    """'uniform' U(0,1)^d for the GANs (as the seed argues), 'normal' N(0,I) for the cVAE."""
    return "normal" if method == "vae" else "uniform"


def draw_latents(method: str, shape: tuple, gen: torch.Generator | None, device) -> torch.Tensor:
    """Latents drawn on the CPU from `gen` (so CPU and GPU runs draw the same numbers), then moved."""
    z = torch.randn(shape, generator=gen) if latent_prior(method) == "normal" else torch.rand(shape, generator=gen)
    return z.to(device)
