"""Build the networks of one method from the config and the dataset's sizes."""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ndiv_data.errors import NdivError
from ndiv_train.models.autoencoder import ConvAutoencoder, ConvStateEncoder, MlpAutoencoder, images_to_tensor
from ndiv_train.models.cvae import PosteriorEncoder
from ndiv_train.models.discriminator import Discriminator
from ndiv_train.models.dynamics import ChainPush, ForwardDynamics, StateGeometry, readout_width
from ndiv_train.models.generator import Generator, mlp


@dataclass(frozen=True)
class Sizes:
    action_dim: int
    state_dim: int
    image_size: int
    state_layout: dict | None = None  # the file's state_layout: which dims are positions and angles
    action_units: tuple[str, ...] = ()  # the file's action_units, action_low and action_high: where an action
    action_low: tuple[float, ...] = ()  # pushes a chain (models/dynamics.py, ChainPush)
    action_high: tuple[float, ...] = ()

    @classmethod
    def of(cls, info) -> "Sizes":
        """The sizes of a dataset (ndiv_data's DatasetInfo)."""
        return cls(info.action_dim, info.state_dim, info.image_size, info.state_layout, tuple(info.action_units),
                   tuple(float(v) for v in info.action_low), tuple(float(v) for v in info.action_high))


def build_models(cfg, sizes: Sizes) -> nn.ModuleDict:
    """ae, gen, dyn always; disc for ndiv/gan; post (q(z|a,s)) for vae; ae_head when ae_state_weight > 0; f_enc when f_encoder = "state"; gen_ema (a frozen copy of gen,
    updated as a moving average by train/fit.py, sampled from by sample/trained_run.py) when cfg.ema > 0. Initialised from cfg.seed."""
    torch.manual_seed(cfg.seed)
    f = cfg.feature_dim
    geometry = StateGeometry.of(sizes.state_layout, sizes.state_dim)
    push = None
    if cfg.dynamics == "residual_chain":
        push = ChainPush.of(sizes.action_units, sizes.action_low, sizes.action_high)
    if cfg.f_symmetry and geometry.chain != (0, sizes.state_dim):
        raise NdivError("f_symmetry mirrors and reverses a chain: it needs a state that is one chain of (x, y) "
                        "points alone (the rope's)")
    if cfg.state_encoder == "conv":
        ae = ConvAutoencoder(sizes.image_size, f)
    else:
        ae = MlpAutoencoder(sizes.state_dim, f, cfg.hidden)
    image_feature = f if cfg.state_encoder == "conv" else 0
    models = {
        "ae": ae,
        "gen": Generator(f, cfg.latent_width, sizes.action_dim, cfg.hidden),
        "dyn": ForwardDynamics(f, sizes.action_dim, sizes.state_dim, image_feature, cfg.hidden, cfg.dynamics,
                               geometry, push, cfg.f_chain_dilated),
    }
    if cfg.f_width != f:  # F on a wider feature of its own, from a stream of its own: the nets built after it
        with torch.random.fork_rng(devices=[]):  # get the initial weights they get without it
            torch.manual_seed(cfg.seed + 1)
            models["dyn"] = ForwardDynamics(cfg.f_width, sizes.action_dim, sizes.state_dim, image_feature, cfg.hidden,
                                            cfg.dynamics, geometry, push, cfg.f_chain_dilated)
    if cfg.method == "vae":
        models["post"] = PosteriorEncoder(f, sizes.action_dim, cfg.latent_dim, cfg.hidden)
    else:
        models["disc"] = Discriminator(f, sizes.action_dim, cfg.hidden, cfg.d_action_scale)
    targets = readout_width(geometry)
    if cfg.ae_state_weight > 0:  # stage 1's state head (train/steps.py, ae_step)
        models["ae_head"] = mlp([f, cfg.hidden, targets])
    if cfg.f_encoder == "state":  # F's own encoder, trained in stage 1 on the state alone
        models["f_enc"] = ConvStateEncoder(sizes.image_size, cfg.f_width, targets, cfg.hidden, coords=cfg.f_coords)
        if cfg.f_readout == "encoder":  # F reads the state with a copy of that encoder's head (use_encoder_readout)
            models["dyn"].readout = copy.deepcopy(models["f_enc"].head).requires_grad_(False)
    if cfg.ema > 0:
        models["gen_ema"] = copy.deepcopy(models["gen"]).requires_grad_(False)
    return nn.ModuleDict(models)


@torch.no_grad()
def update_ema(ema: nn.Module, net: nn.Module, decay: float) -> None:
    """ema <- decay * ema + (1 - decay) * net, parameter by parameter."""
    for e, p in zip(ema.parameters(), net.parameters()):
        e.lerp_(p, 1.0 - decay)


def condition_on(cfg, feature: torch.Tensor) -> torch.Tensor:
    """What G, D and the cVAE's posterior are conditioned on: the state feature, or zeros of its shape
    with condition = none (the state-blind reference model)."""
    return torch.zeros_like(feature) if cfg.condition == "none" else feature


def ae_input(state_encoder: str, images: torch.Tensor, states: torch.Tensor, state_norm) -> torch.Tensor:
    """What the autoencoder sees: the image (conv) or the standardised state vector (mlp)."""
    if state_encoder == "conv":
        return images_to_tensor(images)
    return state_norm.forward(states)


def latent_prior(method: str) -> str:
    """'uniform' U(0,1)^d for the GANs (as the seed argues), 'normal' N(0,I) for the cVAE."""
    return "normal" if method == "vae" else "uniform"


def draw_latents(method: str, shape: tuple, gen: torch.Generator | None, device, codes: int = 0) -> torch.Tensor:
    """Latents (*shape[:-1], shape[-1] + codes) drawn on the CPU from `gen` (so CPU and GPU runs draw
    the same numbers), then moved: shape[-1] continuous dims of the method's prior, then a one-hot
    code drawn uniformly from `codes` when codes > 0."""
    z = torch.randn(shape, generator=gen) if latent_prior(method) == "normal" else torch.rand(shape, generator=gen)
    if codes:
        pick = torch.randint(0, codes, shape[:-1], generator=gen)
        z = torch.cat([z, nn.functional.one_hot(pick, codes).to(z.dtype)], dim=-1)
    return z.to(device)


def draw_latents_numpy(method: str, shape: tuple, rng: np.random.Generator, codes: int = 0) -> np.ndarray:
    """draw_latents for sampling (float32, numpy): the same distribution, from a numpy Generator."""
    z = rng.standard_normal(shape) if latent_prior(method) == "normal" else rng.random(shape)
    if codes:
        z = np.concatenate([z, np.eye(codes)[rng.integers(0, codes, shape[:-1])]], axis=-1)
    return z.astype(np.float32)


def use_encoder_readout(nets) -> None:
    """f_readout = encoder: F's read-out becomes its own encoder's stage-1 head, as stage 1 left it (called
    when stage 2 starts or resumes; the encoder does not move in stage 2, so a resume copies the same weights)."""
    with torch.no_grad():
        for target, source in zip(nets["dyn"].readout.parameters(), nets["f_enc"].head.parameters()):
            target.copy_(source)
