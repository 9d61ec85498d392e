"""F's chain symmetries (f_symmetry) and dilated chain convolutions (f_chain_dilated): the mirrored and
reversed pushes are what the rope simulator does, and they change F alone."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ndiv_data.errors import NdivError
from ndiv_data.tasks import get_task
from ndiv_train.models import Sizes, build_models
from ndiv_train.models.dynamics import ChainPush, ForwardDynamics, StateGeometry, chain_symmetries
from ndiv_train.sample import load_run
from ndiv_train.train.checkpoint import list_checkpoints, load_checkpoint
from ndiv_train.train.config import TrainConfig
from ndiv_train.train.fit import fit
from ndiv_train.train.runs import plan_run
from tests.train_data import write_tiny

ROPE = get_task("rope")
COPIES = ("pushes", "mirrored", "reversed", "both")


def rope_model(dilated: bool = False) -> ForwardDynamics:
    dim = 2 * ROPE.params.num_particles
    layout = {"dim": dim, "fields": [{"name": "particles", "units": "m", "start": 0, "stop": dim}]}
    push = ChainPush.of(("m", "rad", "N s"), tuple(ROPE.action_low), tuple(ROPE.action_high))
    return ForwardDynamics(4, 3, dim, 0, 16, "residual_chain", StateGeometry.of(layout, dim), push, dilated)


def pushes(count: int = 24):
    """Pushes on 4 rope states, the strongest half of the impulse range: (current, normalised action, next)."""
    rng = np.random.default_rng(1)
    start = np.repeat(np.stack([ROPE.state_for(0, i) for i in range(4)]), count // 4, axis=0).astype(np.float32)
    low, high = ROPE.action_low.copy(), ROPE.action_high.copy()
    low[2] = 0.5 * (low[2] + high[2])
    actions = rng.uniform(low, high, size=(len(start), 3)).astype(np.float32)
    nxt = ROPE.simulate(start, actions)
    norm = (actions - ROPE.action_low) / (ROPE.action_high - ROPE.action_low) * 2 - 1
    return [torch.tensor(np.asarray(x, np.float32)) for x in (start, norm, nxt)]


def test_the_mirrored_and_reversed_pushes_simulate_to_the_mirrored_and_reversed_ropes():
    """The rope simulator obeys the symmetries F's copies assume: each copy's push, simulated from its
    current rope, ends (to well under a millimetre) at its next rope."""
    current, action, nxt = chain_symmetries(rope_model(), *pushes())
    phys = ROPE.action_low + (action.numpy() + 1) * 0.5 * (ROPE.action_high - ROPE.action_low)
    simulated = ROPE.simulate(current.numpy(), phys.astype(np.float32))
    per_point = np.linalg.norm((simulated - nxt.numpy()).reshape(len(nxt), -1, 2), axis=-1)  # metres
    moved = np.linalg.norm((nxt - current).numpy().reshape(len(nxt), -1, 2), axis=-1).mean()
    assert moved > 0.01  # the pushes do move the ropes (cm on average)
    for k, name in enumerate(COPIES):
        part = per_point[k * 24:(k + 1) * 24]
        assert part.mean() < 1e-4 and part.max() < 2e-3, name


def test_the_copies_turn_the_push_as_the_rope_turns():
    """Mirrored: the angle from the left normal goes to pi - a; reversed: the arc to L - s and the angle
    to a + pi; both: L - s and -a. Mirroring or reversing a copy again gives back the push."""
    dyn = rope_model()
    line = torch.stack([torch.linspace(0.0, 0.6, 40), torch.zeros(40)], -1).flatten()[None]  # 0.6 m, the box's arc
    action = torch.tensor([[0.3, 0.25, -0.5]])  # arc 0.39 m, angle pi / 4
    current, turned, nxt = chain_symmetries(dyn, line, action, line)
    expected = [[0.3, 0.25, -0.5], [0.3, 0.75, -0.5], [-0.3, -0.75, -0.5], [-0.3, -0.25, -0.5]]
    assert torch.allclose(turned, torch.tensor(expected), atol=1e-5)
    points = current.view(4, 40, 2)
    assert torch.allclose(points[1], points[0] * torch.tensor([1.0, -1.0]))  # mirrored: y -> -y
    assert torch.allclose(points[2], points[0].flip(0))  # reversed: the other end first
    for k in range(1, 4):
        back, again, _ = chain_symmetries(dyn, current[k:k + 1], turned[k:k + 1], nxt[k:k + 1])
        assert torch.allclose(back[k], line[0], atol=1e-6) and torch.allclose(again[k], action[0], atol=1e-5)


def test_dilated_convolutions_reach_further_along_the_chain():
    """A point's motion depends on the inputs of 12 points each way (kernel 9, three layers), 28 dilated."""
    for dilated, reach in ((False, 12), (True, 28)):
        torch.manual_seed(0)
        net = rope_model(dilated).chain_net
        x = torch.zeros(1, 40, 12, requires_grad=True)
        net(x)[0, 0].sum().backward()
        touched = np.flatnonzero(x.grad[0].abs().sum(-1).numpy() > 0)
        assert touched.max() == reach, dilated


def _final(run_dir):
    return load_checkpoint(list_checkpoints(run_dir)[-1])["models"]


def test_f_symmetry_and_dilation_change_f_alone(tmp_path):
    """With f_symmetry and f_chain_dilated, G, D, the autoencoder and G's moving average are what they are
    without them, tensor for tensor (F draws no random numbers, and its copies are computed); F's chain
    motion changes."""
    data = write_tiny(tmp_path / "chain.h5", state_dim=6, action_dim=2, action_units=["m", "rad"])
    base = dict(method="ndiv", ae_steps=10, steps=20, dynamics="residual_chain", f_motion_state="true", seed=0,
                log_every=5, checkpoint_every=10)
    for name, extra in (("plain", {}), ("sym", {"f_symmetry": True, "f_chain_dilated": True})):
        fit(plan_run(data, tmp_path / name, False, base | extra), progress=False)
    plain, sym = _final(tmp_path / "plain"), _final(tmp_path / "sym")
    for name in ("gen", "disc", "gen_ema", "ae"):
        for key, value in plain[name].items():
            assert torch.equal(value, sym[name][key]), f"{name}.{key}"
    assert any(not torch.equal(v, sym["dyn"][k]) for k, v in plain["dyn"].items() if k.startswith("chain_net."))
    # A run trained on the copies predicts their mean by default (TrainedRun.f_symmetric); one without, not.
    runs = {name: load_run(tmp_path / name) for name in ("plain", "sym")}
    assert runs["sym"].f_symmetric and not runs["plain"].f_symmetric
    run = runs["sym"]
    run.f_current = "given"
    states, images, _ = run.load_states(data, [0])
    actions = np.random.default_rng(0).uniform(-1, 1, (1, 16, 2)).astype(np.float32)
    averaged = run.predict_next_state(states, images, actions)
    run.f_symmetric = False
    assert run.forward_model["symmetric"] is False
    assert not np.allclose(averaged, run.predict_next_state(states, images, actions), atol=1e-6)


def test_f_symmetry_asks_for_a_chain_motion_on_the_true_state():
    with pytest.raises(NdivError, match="needs dynamics = residual_chain"):
        TrainConfig(f_symmetry=True, dynamics="residual", f_motion_state="true").check()
    with pytest.raises(NdivError, match="needs dynamics = residual_chain"):
        TrainConfig(f_chain_dilated=True).check()
    with pytest.raises(NdivError, match="needs f_motion_state = true"):
        TrainConfig(f_symmetry=True, dynamics="residual_chain").check()
    cfg = TrainConfig(f_symmetry=True, dynamics="residual_chain", f_motion_state="true").check()
    layout = {"dim": 7, "fields": [{"name": "particles", "units": "m", "start": 0, "stop": 6},
                                   {"name": "heading", "units": "rad", "start": 6, "stop": 7}]}
    sizes = Sizes(2, 7, 16, layout, ("m", "rad"), (0.0, -math.pi), (0.3, math.pi))
    with pytest.raises(NdivError, match="one chain of \\(x, y\\) points alone"):
        build_models(cfg, sizes)


def test_the_motion_averaged_over_the_symmetries_obeys_them_exactly():
    """average_symmetries: the motion of a mirrored or reversed push is the mirrored or reversed motion of
    the push, to float rounding (an untrained chain net alone is off by a large part of the motion), and
    the mean includes the plain prediction."""
    torch.manual_seed(0)
    dyn = rope_model(dilated=True)
    current, action, nxt = pushes()
    copies, turned, _ = chain_symmetries(dyn, current, action, nxt)
    r, flip_y = len(current), torch.tensor([1.0, -1.0])
    with torch.no_grad():
        plain_all = dyn.chain_motion(copies.view(4 * r, -1, 2), turned)
        dyn.average_symmetries = True
        averaged_all = dyn.chain_motion(copies.view(4 * r, -1, 2), turned)
    for name, motion in (("plain", plain_all), ("averaged", averaged_all)):
        first = motion[:r]
        expected = torch.cat([first, first * flip_y, first.flip(-2), (first * flip_y).flip(-2)])
        gap = (motion - expected).abs().max() / first.abs().max()
        assert (gap < 1e-5) if name == "averaged" else (gap > 0.05), (name, float(gap))
    assert not torch.allclose(plain_all[:r], averaged_all[:r], atol=1e-3)
