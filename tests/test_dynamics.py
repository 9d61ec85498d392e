"""The forward model's residual form (models/dynamics.py): the state readout, the object frame, wrapped angles."""
import math

import pytest
import torch

from ndiv_train.models.dynamics import (ForwardDynamics, StateGeometry, readout_target, state_from_readout, wrap)

ROLLER = {"dim": 3, "fields": [{"name": "position", "units": "m", "start": 0, "stop": 2},
                               {"name": "heading", "units": "rad", "start": 2, "stop": 3}]}
ROPE = {"dim": 6, "fields": [{"name": "particles", "units": "m", "start": 0, "stop": 6}]}


def test_the_geometry_reads_the_pose_off_the_layout():
    assert StateGeometry.of(ROLLER, 3) == StateGeometry(3, (2,), (0, 1), 2)
    assert StateGeometry.of(ROPE, 6) == StateGeometry(6, chain=(0, 6))  # points, no heading: no pose, a chain
    assert StateGeometry.of(None, 4) == StateGeometry(4)


def test_the_readout_target_and_its_inverse_round_trip():
    g = StateGeometry.of(ROLLER, 3)
    mean, std = torch.tensor([0.1, -0.2, 0.0]), torch.tensor([0.3, 0.2, 1.0])
    state = torch.tensor([[0.25, -0.1, 3.1], [-0.4, 0.3, -3.1], [0.0, 0.0, 0.5]])
    target = readout_target(g, state, mean, std)
    assert target.shape == (3, 4)  # x, y standardised, then cos and sin of the heading
    assert torch.allclose(state_from_readout(g, target, mean, std), state, atol=1e-6)


def residual_model(geometry, state, move, mode="residual"):
    """A residual F whose readout says `state` and whose MLP says `move` (in units of its motion scale)."""
    dim = geometry.dim
    dyn = ForwardDynamics(4, 2, dim, 0, 8, mode, geometry)
    dyn.read_state = lambda feature: state.expand(*feature.shape[:-1], dim)
    dyn.net = Constant(move)
    return dyn


class Constant(torch.nn.Module):
    def __init__(self, value):
        super().__init__()
        self.value = value

    def forward(self, x):
        return self.value.expand(*x.shape[:-1], len(self.value))


@pytest.mark.parametrize("heading", [0.0, 0.7, -2.5, math.pi - 0.05])
def test_the_capsule_moves_in_its_own_frame(heading):
    g = StateGeometry.of(ROLLER, 3)
    state, move = torch.tensor([0.1, 0.2, heading]), torch.tensor([0.05, 0.0, 0.1])  # 5 cm along its axis, a turn
    dyn = residual_model(g, state, move)
    nxt, _ = dyn(torch.zeros(2, 4), torch.zeros(2, 2))
    physical = nxt[0] * dyn.std + dyn.mean
    assert physical[0].item() == pytest.approx(0.1 + 0.05 * math.cos(heading), abs=1e-6)
    assert physical[1].item() == pytest.approx(0.2 + 0.05 * math.sin(heading), abs=1e-6)
    assert physical[2].item() == pytest.approx(wrap(torch.tensor(heading + 0.1)).item(), abs=1e-6)  # wrapped into [-pi, pi)
    assert -math.pi <= physical[2].item() < math.pi


def test_a_rope_moves_in_the_world_frame():
    g = StateGeometry.of(ROPE, 6)
    state, move = torch.arange(6.0) / 10, torch.tensor([0.01, 0.0, 0.0, 0.02, 0.0, 0.0])
    dyn = residual_model(g, state, move)
    nxt, _ = dyn(torch.zeros(1, 4), torch.zeros(1, 2))
    assert torch.allclose(nxt[0] * dyn.std + dyn.mean, state + move, atol=1e-7)


@pytest.mark.parametrize("heading", [0.0, 1.2, -2.9])
def test_a_given_current_state_replaces_the_readout(heading):
    """F given the current state adds its motion to that state, turned by that state's heading; the
    readout is not read."""
    g = StateGeometry.of(ROLLER, 3)
    move = torch.tensor([0.05, 0.0, 0.1])
    dyn = residual_model(g, torch.tensor([9.0, 9.0, 0.0]), move)  # a readout far off
    given = torch.tensor([[0.1, -0.2, heading]])
    nxt, _ = dyn(torch.zeros(3, 4), torch.zeros(3, 2), given)
    physical = nxt * dyn.std + dyn.mean
    expected = torch.tensor([0.1 + 0.05 * math.cos(heading), -0.2 + 0.05 * math.sin(heading),
                             wrap(torch.tensor(heading + 0.1)).item()])
    assert torch.allclose(physical, expected.expand(3, 3), atol=1e-6)


def test_the_motion_scale_and_the_wrapped_loss():
    g = StateGeometry.of(ROLLER, 3)
    dyn = ForwardDynamics(4, 2, 3, 0, 8, "residual", g)
    states = torch.tensor([[0.0, 0.0, 3.0], [0.0, 0.0, 0.0]])
    nexts = torch.tensor([[0.3, 0.4, -3.0], [0.0, 0.0, 0.2]])  # 0.5 m and 0 m; turns 2 pi - 6 and 0.2 rad
    dyn.set_scales(torch.zeros(3), torch.ones(3), states, nexts)
    assert dyn.motion[0].item() == pytest.approx(dyn.motion[1].item())  # one isotropic scale for the position
    assert dyn.motion[0].item() == pytest.approx(math.sqrt(0.25 / 2 / 2), rel=1e-6)  # rms over rows, per axis
    turn = 2 * math.pi - 6.0
    assert dyn.motion[2].item() == pytest.approx(math.sqrt((turn ** 2 + 0.04) / 2), rel=1e-5)
    near = dyn.loss(torch.tensor([[0.0, 0.0, math.pi - 0.01]]), torch.tensor([[0.0, 0.0, -math.pi + 0.01]]))
    assert near.item() == pytest.approx(0.02 ** 2 / 3, rel=1e-3)  # across the wrap: 0.02 rad apart, not 2 pi


def test_the_direct_form_has_no_readout_and_no_buffers():
    dyn = ForwardDynamics(4, 2, 3, 5, 8)
    assert set(dyn.state_dict()) == {k for k in dyn.state_dict() if k.startswith("net.")}


def test_the_action_only_motion_ignores_the_feature():
    g = StateGeometry.of(ROLLER, 3)
    dyn = ForwardDynamics(4, 2, 3, 0, 8, "residual_action", g)
    dyn.read_state = lambda feature: torch.tensor([0.1, 0.2, 0.3]).expand(*feature.shape[:-1], 3)
    action = torch.tensor([[0.5, -0.5], [0.5, -0.5]])
    feature = torch.tensor([[0.0, 0.0, 0.0, 0.0], [5.0, -3.0, 2.0, 1.0]])  # two features, one action
    nxt, _ = dyn(feature, action)
    assert torch.equal(nxt[0], nxt[1])  # the same motion, added to the same read-out state
    assert not torch.equal(nxt[0], (torch.tensor([0.1, 0.2, 0.3]) - dyn.mean) / dyn.std)  # and it does move


def test_a_wider_f_feature_leaves_the_other_nets_as_they_were():
    from ndiv_train.models import Sizes, build_models
    from ndiv_train.train.config import TrainConfig

    sizes = Sizes(3, 6, 16)
    plain = build_models(TrainConfig(f_encoder="state", dynamics="residual"), sizes)
    wide = build_models(TrainConfig(f_encoder="state", dynamics="residual", f_feature_dim=48), sizes)
    for name in ("ae", "gen", "disc", "gen_ema"):
        for (key, a), b in zip(plain[name].state_dict().items(), wide[name].state_dict().values()):
            assert torch.equal(a, b), (name, key)
    assert wide["f_enc"].encode(torch.zeros(2, 3, 16, 16)).shape == (2, 48)
    assert wide["dyn"].net[0].in_features == 48 + 3 and wide["dyn"].readout[0].in_features == 48
    assert plain["dyn"].net[0].in_features == 16 + 3
    shared = TrainConfig(f_feature_dim=48)  # F reads the autoencoder's feature: its width is the AE's
    assert shared.f_width == shared.feature_dim


CHAIN = {"dim": 8, "fields": [{"name": "particles", "units": "m", "start": 0, "stop": 8}]}


@pytest.mark.parametrize("turn", [0.0, math.pi / 2, 2.2])
def test_a_chains_points_move_in_their_own_frame(turn):
    g = StateGeometry.of(CHAIN, 8)
    assert g.chain == (0, 8) and g.position is None
    c, s = math.cos(turn), math.sin(turn)
    line = torch.tensor([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.3, 0.0]])  # a straight chain along x, then turned
    state = (line @ torch.tensor([[c, s], [-s, c]])).flatten()
    move = torch.tensor([0.01, 0.0, 0.0, 0.02, 0.0, 0.0, -0.01, 0.03])  # (along, left of) the chain at each point
    dyn = residual_model(g, state, move, "residual_local")
    nxt, _ = dyn(torch.zeros(1, 4), torch.zeros(1, 2))
    tangent, normal = torch.tensor([c, s]), torch.tensor([-s, c])
    expected = state.view(4, 2) + move.view(4, 2)[:, :1] * tangent + move.view(4, 2)[:, 1:] * normal
    assert torch.allclose(nxt[0] * dyn.std + dyn.mean, expected.flatten(), atol=1e-6)
    plain = residual_model(g, state, move)  # residual: the same chain moves in the world frame
    assert torch.allclose(plain(torch.zeros(1, 4), torch.zeros(1, 2))[0][0], state + move, atol=1e-7)


def test_a_bent_chain_gets_one_frame_per_point():
    from ndiv_train.models.dynamics import chain_frames

    points = torch.tensor([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])  # a right angle at the middle point
    tangent, normal = chain_frames(points)
    r = math.sqrt(0.5)
    assert torch.allclose(tangent, torch.tensor([[1.0, 0.0], [r, r], [0.0, 1.0]]), atol=1e-6)
    assert torch.allclose(normal, torch.tensor([[0.0, 1.0], [-r, r], [-1.0, 0.0]]), atol=1e-6)
    dyn = ForwardDynamics(4, 2, 6, 0, 8, "residual_local", StateGeometry.of(CHAIN | {"dim": 6, "fields": [
        {"name": "particles", "units": "m", "start": 0, "stop": 6}]}, 6))
    dyn.set_scales(torch.zeros(6), torch.ones(6), torch.zeros(2, 6), torch.tensor([[0.3] * 6, [0.0] * 6]))
    assert torch.allclose(dyn.motion, torch.full((6,), math.sqrt(0.09 / 2)))  # one isotropic scale for the chain


PUSH = dict(units=("m", "rad", "N s"), low=(0.0, -math.pi, 0.003), high=(0.3, math.pi, 0.03))


def chain_model(points: int = 4):
    from ndiv_train.models.dynamics import ChainPush

    layout = {"dim": 2 * points, "fields": [{"name": "particles", "units": "m", "start": 0, "stop": 2 * points}]}
    torch.manual_seed(0)
    return ForwardDynamics(4, 3, 2 * points, 0, 16, "residual_chain", StateGeometry.of(layout, 2 * points),
                           ChainPush.of(**PUSH))


def test_the_chain_inputs_place_the_contact_by_arc_length():
    from ndiv_train.models.dynamics import CHAIN_INPUTS, chain_inputs

    line = torch.tensor([[[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.3, 0.0]]])  # 0.3 m along x
    x, tangent, normal = chain_inputs(line, torch.tensor([0.15]), torch.tensor([0.5]))
    assert x.shape == (1, 4, CHAIN_INPUTS)
    assert torch.allclose(tangent, torch.tensor([[[1.0, 0.0]]]))
    assert torch.allclose(normal, torch.tensor([[[0.0, 1.0]]]))
    quarter = 0.075  # lengths are in quarters of the chain's 0.3 m
    expected = torch.tensor([[math.cos(0.5), math.sin(0.5), 0.5, (a - 0.15) / quarter, a / 0.3, (a - 0.15) / quarter,
                              0.0, 1.0, 0.0] for a in (0.0, 0.1, 0.2, 0.3)])
    assert torch.allclose(x[0], expected, atol=1e-6)
    beyond, _, _ = chain_inputs(line, torch.tensor([0.5]), torch.tensor([0.0]))  # a contact past the end: clamped
    assert torch.allclose(beyond[0, :, 2], torch.ones(4)) and torch.allclose(beyond[0, -1, 3], torch.tensor(0.0))


@pytest.mark.parametrize("turn", [0.4, 2.5, -1.9])
def test_a_pushed_chains_motion_turns_and_moves_with_the_chain(turn):
    """The same push on the same chain, turned and moved on the table, moves each point the same way
    relative to the chain: the motion is predicted in the contact's frame."""
    dyn = chain_model()
    dyn.set_scales(torch.zeros(8), torch.ones(8), torch.zeros(2, 8), torch.full((2, 8), 0.02))
    bent = torch.tensor([[0.0, 0.0], [0.1, 0.02], [0.18, 0.08], [0.22, 0.17]])
    c, s = math.cos(turn), math.sin(turn)
    rot = torch.tensor([[c, -s], [s, c]])
    moved = bent @ rot.T + torch.tensor([0.31, -0.12])
    action = torch.tensor([[0.2, -0.6, 0.3], [-0.9, 0.8, -0.5]])  # normalised: two pushes
    motions = []
    for chain in (bent, moved):
        state = chain.flatten()
        dyn.read_state = lambda feature, state=state: state.expand(*feature.shape[:-1], 8)
        nxt, _ = dyn(torch.zeros(2, 4), action)
        motions.append((nxt * dyn.std + dyn.mean - state).view(2, 4, 2))
    assert motions[0].abs().max() > 1e-4  # the net does move the points
    assert torch.allclose(motions[1], motions[0] @ rot.T, atol=1e-6)


def test_the_chain_motion_chunks_without_gradients_as_it_runs_with_them(monkeypatch):
    import ndiv_train.models.dynamics as dynamics

    dyn = chain_model()
    chains = torch.randn(7, 4, 2) * 0.1
    action = torch.rand(7, 3) * 2 - 1
    whole = dyn.chain_motion(chains, action)
    monkeypatch.setattr(dynamics, "CHAIN_CHUNK", 3)
    with torch.no_grad():
        assert torch.allclose(dyn.chain_motion(chains, action), whole, atol=1e-7)


def test_the_chain_motion_needs_a_chain_and_a_push():
    from ndiv_data.errors import NdivError

    with pytest.raises(NdivError, match="residual_chain needs a chain state"):
        ForwardDynamics(4, 2, 3, 0, 8, "residual_chain", StateGeometry.of(ROLLER, 3), None)
