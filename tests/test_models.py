"""Network shapes for every task's sizes, spectral norm on D, the image autoencoder's geometry."""
from __future__ import annotations

import pytest
import torch
from torch import nn
from torch.nn.utils import parametrize

from ndiv_train.train.config import TrainConfig
from ndiv_train.models import Sizes, ae_input, build_models, draw_latents, update_ema
from ndiv_train.models.autoencoder import ConvAutoencoder, images_to_tensor, tensor_to_images
from ndiv_train.models.discriminator import Discriminator


def task_sizes():
    from ndiv_data.tasks import REGISTRY, get_task  # tests may import Warp; ndiv_train never does

    return {name: Sizes(get_task(name).action_dim, get_task(name).state_dim, 64) for name in sorted(REGISTRY)}


@pytest.mark.parametrize("task", sorted(task_sizes()))
@pytest.mark.parametrize("method", ["ndiv", "gan", "vae", "msgan"])
@pytest.mark.parametrize("encoder", ["conv", "mlp"])
def test_shapes_for_every_task(task, method, encoder):
    sizes = task_sizes()[task]
    cfg = TrainConfig(method=method, state_encoder=encoder, hidden=32, feature_dim=8, latent_dim=3)
    nets = build_models(cfg, sizes)
    m, n = 3, 5
    images = torch.randint(0, 256, (m, 64, 64, 3), dtype=torch.uint8)
    states = torch.randn(m, sizes.state_dim)
    x = ae_input(encoder, images, states, _Identity())
    assert nets["ae"](x).shape == x.shape
    feature = nets["ae"].encode(x)
    assert feature.shape == (m, 8)
    z = draw_latents(method, (m, n, 3), torch.Generator().manual_seed(0), "cpu")
    actions = nets["gen"](feature, z)
    assert actions.shape == (m, n, sizes.action_dim) and torch.isfinite(actions).all()
    next_state, next_feature = nets["dyn"](feature, actions)
    assert next_state.shape == (m, n, sizes.state_dim)
    assert next_feature.shape == ((m, n, 8) if encoder == "conv" else (m, n, 0))
    if method == "vae":
        mu, logvar = nets["post"](actions, feature)
        assert mu.shape == logvar.shape == (m, n, 3)
        assert "disc" not in nets
    else:
        assert nets["disc"](actions, feature).shape == (m, n)


class _Identity:
    def forward(self, x):
        return x


def test_every_discriminator_weight_layer_is_spectrally_normalised():
    d = Discriminator(feature_dim=6, action_dim=2, hidden=32)
    layers = [m for m in d.modules() if isinstance(m, nn.Linear)]
    assert len(layers) == 4
    assert all(parametrize.is_parametrized(layer, "weight") for layer in layers)
    d.train()
    x, f = torch.randn(64, 2), torch.randn(6)
    for _ in range(30):  # power iterations converge during forward passes
        d(x, f)
    for layer in layers:
        assert torch.linalg.matrix_norm(layer.weight.detach(), ord=2).item() == pytest.approx(1.0, abs=0.05)


def test_discriminator_action_scale_multiplies_its_slope_in_the_action():
    torch.manual_seed(0)
    d1 = Discriminator(feature_dim=6, action_dim=2, hidden=32)
    d5 = Discriminator(feature_dim=6, action_dim=2, hidden=32, action_scale=5.0)
    d5.load_state_dict(d1.state_dict())
    d1.eval(), d5.eval()
    a, f = torch.randn(64, 2), torch.randn(6)
    assert torch.allclose(d5(a, f), d1(5.0 * a, f))  # the same net on the scaled action
    assert not torch.allclose(d5(a, f), d1(a, f))


def test_uniform_and_normal_latents():
    gen = torch.Generator().manual_seed(0)
    u = draw_latents("ndiv", (1000, 4), gen, "cpu")
    g = draw_latents("vae", (1000, 4), gen, "cpu")
    assert u.min() >= 0 and u.max() < 1 and abs(u.mean().item() - 0.5) < 0.05
    assert g.min() < 0 and abs(g.std().item() - 1) < 0.1
    mixed = draw_latents("ndiv", (1000, 4), gen, "cpu", codes=5)
    assert mixed.shape == (1000, 9) and torch.equal(mixed[:, 4:].sum(1), torch.ones(1000))
    assert (mixed[:, 4:].mean(0) - 0.2).abs().max() < 0.05


def test_ema_update_is_a_lerp_towards_the_network():
    net, ema = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    before = [p.detach().clone() for p in ema.parameters()]
    update_ema(ema, net, 0.75)
    for e, b, p in zip(ema.parameters(), before, net.parameters()):
        assert torch.allclose(e, 0.75 * b + 0.25 * p.detach())


@pytest.mark.parametrize("size", [16, 32, 48, 64, 128])
def test_conv_autoencoder_keeps_any_image_size(size):
    ae = ConvAutoencoder(size, feature_dim=8)
    images = torch.randint(0, 256, (2, size, size, 3), dtype=torch.uint8)
    x = images_to_tensor(images)
    assert x.shape == (2, 3, size, size) and x.min() >= -1 and x.max() <= 1
    assert ae(x).shape == x.shape
    assert (tensor_to_images(x) == images.numpy()).all()  # the pixel mapping round-trips exactly
