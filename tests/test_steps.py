"""The steps of a stage-2 update (train/steps.py, train/fit.py): the batch draw, G's update through a
frozen D, Adam's multi-tensor update, F on a second thread; each the same numbers as the plain way."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from ndiv_data.errors import NdivError
from ndiv_train.train import losses, steps
from ndiv_train.train.checkpoint import list_checkpoints, load_checkpoint
from ndiv_train.train.config import TrainConfig
from tests.test_fit import TINY, train


@pytest.mark.parametrize("method", ["ndiv", "vae"])
def test_f_on_a_second_thread_changes_no_number(tiny, tmp_path, method):
    """f_thread runs F's update beside the GAN's (or the cVAE's): every weight and optimiser moment of
    the run equals the one-thread run's, bit for bit."""
    for f_thread in (True, False):
        train(tiny, tmp_path / str(f_thread), method=method, ae_steps=5, steps=25, f_thread=f_thread)
    a, b = (load_checkpoint(list_checkpoints(tmp_path / str(k))[-1]) for k in (True, False))
    for net in a["models"]:
        for key, value in a["models"][net].items():
            assert torch.equal(value, b["models"][net][key]), f"{net}.{key}"
    for opt in a["optimizers"]:
        for key, moments in a["optimizers"][opt]["state"].items():
            assert all(torch.equal(v, b["optimizers"][opt]["state"][key][m]) for m, v in moments.items()), f"{opt}.{key}"


def test_foreach_adam_is_the_per_tensor_loop_bit_for_bit():
    """The trainer's Adam (train/fit.py, adam) takes the same steps as torch's per-tensor loop."""
    from ndiv_train.train.fit import adam

    torch.manual_seed(0)
    nets = [nn.Sequential(nn.Linear(6, 16), nn.LeakyReLU(0.2), nn.Linear(16, 2)) for _ in range(2)]
    nets[1].load_state_dict(nets[0].state_dict())
    opts = [adam(nets[0].parameters(), 3e-4, (0.0, 0.999)),
            torch.optim.Adam(nets[1].parameters(), lr=3e-4, betas=(0.0, 0.999), foreach=False)]
    x = torch.randn(64, 6)
    for _ in range(20):
        for net, opt in zip(nets, opts):
            opt.zero_grad()
            net(x).pow(2).mean().backward()
            opt.step()
    assert all(torch.equal(p, q) for p, q in zip(nets[0].parameters(), nets[1].parameters()))
    assert not torch.equal(nets[0][0].weight, nn.Sequential(nn.Linear(6, 16))[0].weight)


def test_g_update_reads_d_frozen_and_leaves_it_trainable():
    """G's gradient through a frozen D equals the one through a trainable D, bit for bit; after the step
    D's weights take gradients again and hold only D's own update's."""
    from ndiv_train.models.discriminator import Discriminator
    from ndiv_train.models.generator import Generator

    torch.manual_seed(0)
    feature, z = torch.randn(3, 8), torch.rand(3, 16, 2)
    grads = []
    for frozen in (False, True):
        torch.manual_seed(1)
        gen, disc = Generator(8, 2, 2, 32), Discriminator(8, 2, 32)
        disc.requires_grad_(not frozen)
        (-disc(gen(feature, z), feature).mean()).backward()
        grads.append([p.grad for p in gen.parameters()])
    assert all(torch.equal(a, b) for a, b in zip(*grads))
    torch.manual_seed(2)
    nets = {"gen": Generator(8, 2, 2, 32), "disc": Discriminator(8, 2, 32)}
    copy = {k: Discriminator(8, 2, 32) if k == "disc" else Generator(8, 2, 2, 32) for k in nets}
    for k in nets:
        copy[k].load_state_dict(nets[k].state_dict())
    real = torch.randn(3, 16, 2)
    scores = copy["disc"](torch.cat([real, copy["gen"](feature, z).detach()], dim=1), feature)
    losses.d_hinge_loss(scores[:, :16], scores[:, 16:]).backward()  # D's own update's gradient
    opts = {k: torch.optim.Adam(v.parameters()) for k, v in nets.items()}
    batch = steps.Batch(rows=torch.zeros(3, 16, dtype=torch.long), feature=feature, real=real, z=z)
    steps.gan_step(TrainConfig(**(TINY | {"method": "gan"})), nets, opts, [batch])
    assert all(p.requires_grad for p in nets["disc"].parameters())
    for p, q in zip(nets["disc"].parameters(), copy["disc"].parameters()):
        assert torch.equal(p.grad, q.grad)  # G's backward added nothing to D's gradients


def test_pooled_real_rows_draw_every_states_actions_into_one_group(tiny):
    """real_rows = pooled: each group of N real rows comes from all training rows, uniformly; with the
    state's own rows (the default) a group holds one state's rows only. Pooled needs a state-blind model."""
    from ndiv_train.train.data import TrainingData

    data = TrainingData(tiny)
    feats = {"state": torch.zeros(len(data.states_state), 8)}
    for real_rows, states_in_group in (("state", 1), ("pooled", len(data.train_states))):
        cfg = TrainConfig(**(TINY | {"samples_per_state": 400, "states_per_step": 1, "condition": "none",
                                     "real_rows": real_rows})).check()
        batch = steps.draw_batch(cfg, data, feats, torch.Generator().manual_seed(0))
        owners = data.state_index[batch.rows[0]]
        assert len(torch.unique(owners)) == states_in_group
        if real_rows == "pooled":  # uniform over rows: each state's share is its share of the rows
            share = torch.bincount(batch.rows[0], minlength=data.num_rows).float()
            assert share.min() > 0 and abs(float((owners == owners[0]).float().mean()) - 0.5) < 0.1
    with pytest.raises(NdivError, match="condition = none"):
        TrainConfig(real_rows="pooled").check()
    with pytest.raises(NdivError, match="real_rows"):
        TrainConfig(real_rows="all").check()
