"""F(state feature, action) -> next state: the low-dimensional next state (standardised) and,
for image tasks, the autoencoder feature of the next image (decoded to pixels by the AE decoder).

Two forms (`dynamics` in the config):
- `direct`: an MLP maps (feature, action) to the standardised next state.
- `residual`: a readout MLP estimates the CURRENT state from the feature (trained on every image whose
  state the training file gives: the training states and the next states), and the MLP predicts the
  motion, added to that estimate. Where the state has a pose (a position field in metres and one
  heading field in radians, as the capsule's), the motion's position part is predicted in the object's
  own frame and rotated by the estimated heading: a rigid capsule's displacement under a hit given in
  its own frame is a function of the action alone, wherever it lies and however it is turned. Angle
  fields are read out as (cos, sin) and their differences wrapped, so a heading near -pi and one near pi
  are near. The state's fields come from the file's `state_layout` (specs/dataset.md).
- `residual_local`: as `residual`, and where the state is a chain of points (one field of >= 3 (x, y)
  points in metres, as the rope's particles) each point's motion is predicted in its own frame: along
  the chain's tangent there and its left normal, rotated by the read-out shape. A push is given in
  the rope's own frame (where along it, which way from its normal), so the same push moves a bent
  rope's points the same way relative to the rope, wherever it lies.
- `residual_action`: as `residual`, the motion predicted from the action alone (an MLP on the action;
  the feature still gives the current state and the next image's feature): a rigid object's motion in
  its own frame is a function of the action, so F need not learn to ignore 16 feature inputs.
- `residual_chain`: as `residual`, for a chain pushed at a point (an action with one field in metres,
  the contact's arc length from the chain's first point, and one in radians, the push's direction from
  the chain's normal there: the rope's). 1-D convolutions along the chain, the same weights at every
  point, predict each point's motion in the contact's frame (the read-out chain's tangent and normal at
  the contact) from the action and where that point and its neighbours lie: arc length from the
  contact, offset from the contact in that frame, own tangent in it. The same push then moves the
  chain the same way relative to itself wherever on the table it lies, and each push trains the net on
  every point of the chain, not on one 80-number output (docs/results.md has its error).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from ndiv_data.errors import NdivError
from ndiv_train.models.generator import mlp


@dataclass(frozen=True)
class StateGeometry:
    """Which state dims are angles, and the pose (position dims, heading dim) when the state has one."""

    dim: int
    angles: tuple[int, ...] = ()
    position: tuple[int, int] | None = None  # (x dim, y dim) of the object's position
    heading: int | None = None
    chain: tuple[int, int] | None = None  # (start, stop) of a field of >= 3 (x, y) points: a chain (the rope)

    @classmethod
    def of(cls, layout: dict | None, dim: int) -> "StateGeometry":
        if not layout:
            return cls(dim)
        fields = layout["fields"]
        angles = tuple(i for f in fields if f["units"] == "rad" for i in range(f["start"], f["stop"]))
        headings = [f for f in fields if f["units"] == "rad" and f["stop"] - f["start"] == 1]
        points = [f for f in fields if f["units"] == "m" and f["stop"] - f["start"] == 2]
        if len(headings) == 1 and len(points) == 1:
            return cls(dim, angles, (points[0]["start"], points[0]["start"] + 1), headings[0]["start"])
        chains = [f for f in fields if f["units"] == "m" and f["stop"] - f["start"] >= 6 and (f["stop"] - f["start"]) % 2 == 0]
        if not headings and len(chains) == 1:
            return cls(dim, angles, chain=(chains[0]["start"], chains[0]["stop"]))
        return cls(dim, angles)

    def linear(self) -> list[int]:
        return [i for i in range(self.dim) if i not in self.angles]


@dataclass(frozen=True)
class ChainPush:
    """Where the action pushes a chain (`residual_chain`): the action dims of the contact's arc length from
    the chain's first point (the one action field in metres) and of the push's direction (the one in radians),
    and the action box that maps F's normalised action back to those units."""

    arc: int
    angle: int
    low: tuple[float, ...]
    high: tuple[float, ...]

    @classmethod
    def of(cls, units, low, high) -> "ChainPush | None":
        metres = [i for i, u in enumerate(units) if u == "m"]
        radians = [i for i, u in enumerate(units) if u == "rad"]
        if len(metres) != 1 or len(radians) != 1:
            return None
        return cls(metres[0], radians[0], tuple(float(v) for v in low), tuple(float(v) for v in high))


def readout_width(geometry: StateGeometry) -> int:
    return geometry.dim + len(geometry.angles)


def readout_target(geometry: StateGeometry, state: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """What a readout of the state regresses: the standardised linear dims, then (cos, sin) of each angle."""
    lin = geometry.linear()
    target = [(state[..., lin] - mean[lin]) / std[lin]]
    for i in geometry.angles:
        target.append(torch.stack([torch.cos(state[..., i]), torch.sin(state[..., i])], -1))
    return torch.cat(target, -1)


def state_from_readout(geometry: StateGeometry, out: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """The inverse of readout_target: a state in physical units, each angle atan2(sin, cos)."""
    lin = geometry.linear()
    state = torch.zeros(*out.shape[:-1], geometry.dim, device=out.device, dtype=out.dtype)
    state[..., lin] = out[..., : len(lin)] * std[lin] + mean[lin]
    if geometry.angles:
        cos, sin = out[..., len(lin)::2], out[..., len(lin) + 1::2]
        state[..., list(geometry.angles)] = torch.atan2(sin, cos)
    return state


SYMMETRIES = ((True, False), (False, True), (True, True))  # (mirror, reverse) of the three copies, in order


def chain_image(points: torch.Tensor, mirror: bool, reverse: bool) -> torch.Tensor:
    """Chains (R, P, 2) mirrored (y -> -y) and/or reversed (the points in the opposite order); each is its own
    inverse, so the same call takes a copy's motion back to the original chain's frame."""
    points = points * points.new_tensor([1.0, -1.0]) if mirror else points
    return points.flip(-2) if reverse else points


def push_image(dyn, phys: torch.Tensor, length: torch.Tensor, mirror: bool, reverse: bool) -> torch.Tensor:
    """Pushes (R, A) in physical units, turned as chain_image turns their chains of length `length` (R,):
    mirrored, the angle from the left normal a -> pi - a; reversed, the arc s -> L - s and a -> a + pi.
    Returned normalised to F's action box, [-1, 1] (the inverse of dyn.push_units, clamped)."""
    p = phys.clone()
    angle = math.pi - p[:, dyn.push.angle] if mirror else p[:, dyn.push.angle]
    if reverse:
        p[:, dyn.push.arc] = length - p[:, dyn.push.arc]
        angle = angle + math.pi
    p[:, dyn.push.angle] = wrap(angle)
    return ((p - dyn.action_low) / (dyn.action_high - dyn.action_low) * 2 - 1).clamp(-1, 1)


def chain_length(points: torch.Tensor) -> torch.Tensor:
    return (points[..., 1:, :] - points[..., :-1, :]).norm(dim=-1).sum(-1)


def chain_symmetries(dyn, current: torch.Tensor, action: torch.Tensor, nxt: torch.Tensor):
    """The pushes (current (R, S), normalised action (R, A), next state (R, S); physical units) and their
    images under a chain's symmetries, (4R, ...) each: mirrored (y -> -y, the push's angle from the left
    normal a -> pi - a), reversed (the points in the opposite order, the contact's arc s -> L - s with L the
    chain's length, a -> a + pi) and both (s -> L - s, a -> -a). A rope on a table obeys them: the task's
    simulator moves the mirrored push's rope to the mirrored outcome within 1e-4 cm per point on average
    and the reversed one's within 0.003 cm (f_symmetry, docs/training.md). `dyn`: a residual_chain F whose
    state is its chain alone."""
    a, b = dyn.geometry.chain
    phys = dyn.push_units(action)
    length = chain_length(current[:, a:b].unflatten(-1, (-1, 2)))
    out = [(current, action, nxt)]
    for mirror, reverse in SYMMETRIES:
        moved = []
        for state in (current, nxt):
            pts = chain_image(state[:, a:b].unflatten(-1, (-1, 2)), mirror, reverse)
            moved.append(torch.cat([state[:, :a], pts.flatten(-2), state[:, b:]], -1))
        out.append((moved[0], push_image(dyn, phys, length, mirror, reverse), moved[1]))
    return tuple(torch.cat(parts) for parts in zip(*out))


def chain_frames(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(tangent, left normal), unit, at each point of chains (..., P, 2): central differences inside,
    one-sided at the ends."""
    d = torch.cat([points[..., 1:2, :] - points[..., :1, :], points[..., 2:, :] - points[..., :-2, :],
                   points[..., -1:, :] - points[..., -2:-1, :]], dim=-2)
    tangent = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return tangent, torch.stack([-tangent[..., 1], tangent[..., 0]], -1)


class ChainConv(nn.Module):
    """Per-point inputs (R, P, C) of chains -> (R, P, 2): 1-D convolutions along the chain (kernel CHAIN_KERNEL,
    three layers: each point sees 3 * (CHAIN_KERNEL // 2) neighbours on each side, 12 at kernel 9; `dilated`:
    the layers dilated by CHAIN_DILATIONS, 28 on each side at the same cost), the same weights at every
    point; zero padding past the chain's ends."""

    def __init__(self, inputs: int, width: int, dilated: bool = False):
        super().__init__()
        layers, size = [], inputs
        for d in CHAIN_DILATIONS if dilated else (1, 1, 1):
            conv = nn.Conv1d(size, width, CHAIN_KERNEL, padding=d * (CHAIN_KERNEL // 2), dilation=d)
            layers += [conv, nn.LeakyReLU(0.2)]
            size = width
        self.net = nn.Sequential(*layers, nn.Conv1d(width, 2, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.transpose(1, 2)).transpose(1, 2)


CHAIN_KERNEL = 9
CHAIN_DILATIONS = (1, 2, 4)  # f_chain_dilated: a 40-point rope's push reaches 28 points each way (12 undilated)
CHAIN_WIDTH = 64  # channels of ChainConv's hidden layers
CHAIN_INPUTS = 9  # chain_inputs' numbers per point, beside the normalised action
CHAIN_CHUNK = 4096  # chains per pass of chain_motion without gradients


def chain_inputs(points: torch.Tensor, arc: torch.Tensor, angle: torch.Tensor):
    """Where each point of chains (R, P, 2) lies relative to a contact at arc length `arc` (R,) from point 0,
    pushed in direction `angle` (R,) from the normal: (inputs (R, P, CHAIN_INPUTS), the contact's unit
    tangent (R, 1, 2) and left normal (R, 1, 2)). The inputs, in order: the cosine and sine of the angle and
    the contact's arc length as a fraction of the chain's; then per point its arc length from the contact,
    its own arc length as a fraction, its offset from the contact along the tangent and the normal, and
    its own unit tangent in the contact's frame (2). Lengths are in units of a quarter of the chain's
    length, which is the given chain's (a read-out one need not keep its rest length); the contact is
    clamped onto it."""
    seg = (points[:, 1:] - points[:, :-1]).norm(dim=-1)  # (R, P - 1)
    arcs = torch.cat([torch.zeros_like(seg[:, :1]), seg.cumsum(-1)], -1)  # (R, P)
    total = arcs[:, -1:].clamp_min(1e-9)
    c = torch.minimum(arc.clamp_min(0)[:, None], total)
    i = (torch.searchsorted(arcs.contiguous(), c.contiguous()) - 1).clamp(0, points.shape[1] - 2)  # segment
    w = ((c - arcs.gather(1, i)) / seg.gather(1, i).clamp_min(1e-9)).clamp(0, 1)[..., None]
    p0 = points.gather(1, i[..., None].expand(-1, 1, 2))
    p1 = points.gather(1, (i + 1)[..., None].expand(-1, 1, 2))
    tangent = (p1 - p0) / (p1 - p0).norm(dim=-1, keepdim=True).clamp_min(1e-9)
    normal = torch.stack([-tangent[..., 1], tangent[..., 0]], -1)
    scale = total[..., None] / 4
    offset = (points - (p0 + w * (p1 - p0))) / scale
    own, _ = chain_frames(points)
    n = points.shape[1]
    per_chain = [torch.cos(angle)[:, None].expand(-1, n), torch.sin(angle)[:, None].expand(-1, n),
                 (c / total).expand(-1, n)]
    per_point = [(arcs - c) / scale[..., 0], arcs / total, (offset * tangent).sum(-1), (offset * normal).sum(-1),
                 (own * tangent).sum(-1), (own * normal).sum(-1)]
    return torch.stack(per_chain + per_point, -1), tangent, normal


def wrap(x: torch.Tensor) -> torch.Tensor:
    """Angles into [-pi, pi)."""
    return torch.remainder(x + torch.pi, 2 * torch.pi) - torch.pi


class ForwardDynamics(nn.Module):
    def __init__(self, feature_dim: int, action_dim: int, state_dim: int, image_feature_dim: int = 0,
                 hidden: int = 128, mode: str = "direct", geometry: StateGeometry | None = None,
                 push: ChainPush | None = None, dilated: bool = False):
        super().__init__()
        self.state_dim, self.mode = state_dim, mode
        self.geometry = geometry or StateGeometry(state_dim)
        if mode == "residual_chain" and (self.geometry.chain is None or push is None):
            raise NdivError("dynamics = residual_chain needs a chain state (one metres field of >= 3 points) and an "
                            "action with one field in metres (the contact's arc length) and one in radians")
        self.push = push
        self.average_symmetries = False  # chain_motion's mean over the chain's symmetries (set for prediction)
        self.net = mlp([feature_dim + action_dim, hidden, hidden, hidden, state_dim + image_feature_dim])
        if mode != "direct":
            with torch.random.fork_rng(devices=[]):  # the nets built after F keep the initial weights they get without it
                self.readout = mlp([feature_dim, hidden, hidden, readout_width(self.geometry)])
                if mode == "residual_action":  # the motion of the state from the action alone
                    self.motion_net = mlp([action_dim, hidden, hidden, hidden, state_dim])
                if mode == "residual_chain":  # each point's motion in the contact's frame (chain_inputs)
                    self.chain_net = ChainConv(action_dim + CHAIN_INPUTS, CHAIN_WIDTH, dilated)
            if push is not None:
                self.register_buffer("action_low", torch.tensor(push.low, dtype=torch.float32))
                self.register_buffer("action_high", torch.tensor(push.high, dtype=torch.float32))
            # physical state mean and std (the trainer's standardiser) and the motion's scale per dim,
            # set from the training file by set_scales and saved with the weights
            self.register_buffer("mean", torch.zeros(state_dim))
            self.register_buffer("std", torch.ones(state_dim))
            self.register_buffer("motion", torch.ones(state_dim))

    def set_scales(self, mean: torch.Tensor, std: torch.Tensor, states: torch.Tensor, next_states: torch.Tensor) -> None:
        """The standardiser and the RMS motion of each dim over the training rows (states[i] -> next_states[i])."""
        self.mean.copy_(mean)
        self.std.copy_(std)
        motion = self.difference(next_states, states)
        pos = self.geometry.position
        if pos is not None:  # one isotropic scale for the position, which is rotated
            rms = motion[:, list(pos)].pow(2).sum(-1).mean().div(2).sqrt()
            motion[:, list(pos)] = rms
        if self.mode in ("residual_local", "residual_chain") and self.geometry.chain is not None:  # a chain's points
            a, b = self.geometry.chain
            motion[:, a:b] = motion[:, a:b].pow(2).mean().sqrt()
        self.motion.copy_(motion.pow(2).mean(0).sqrt().clamp_min(1e-6))

    def difference(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """a - b in physical units, angle dims wrapped."""
        d = a - b
        if self.geometry.angles:
            idx = list(self.geometry.angles)
            d[..., idx] = wrap(d[..., idx])
        return d

    def read_state(self, feature: torch.Tensor) -> torch.Tensor:
        """The current state (physical units) estimated from the feature (residual form only)."""
        return state_from_readout(self.geometry, self.readout(feature), self.mean, self.std)

    def readout_loss(self, feature: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """L2 of the readout against true states (readout_target)."""
        return (self.readout(feature) - readout_target(self.geometry, state, self.mean, self.std)).pow(2).mean()

    def forward(self, feature: torch.Tensor, action: torch.Tensor,
                current: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (next_state (..., S) standardised, next image feature (..., F_img); empty for low-dim runs).
        `current` (..., S), physical units: the current state given, in place of the readout's estimate
        (residual forms only: the motion is added to it and, for a pose or a chain, turned by it)."""
        if feature.dim() == action.dim() - 1:
            feature = feature.unsqueeze(-2).expand(*action.shape[:-1], feature.shape[-1])
        out = self.net(torch.cat([feature, action], dim=-1))
        image_feature = out[..., self.state_dim:]
        if self.mode == "direct":
            return out[..., : self.state_dim], image_feature
        if current is None:
            current = self.read_state(feature).detach()  # the readout learns from its own loss only
        else:
            current = current.expand(*action.shape[:-1], current.shape[-1])
        move = (self.motion_net(action) if self.mode == "residual_action" else out[..., : self.state_dim]) * self.motion
        if self.mode == "residual_chain":
            a, b = self.geometry.chain
            move = move.clone()
            chain = self.chain_motion(current[..., a:b].unflatten(-1, (-1, 2)), action)
            move[..., a:b] = chain.flatten(-2) * self.motion[a]
        g = self.geometry
        if g.position is not None:  # the position's motion is given in the object's frame
            x, y = g.position
            c, s = torch.cos(current[..., g.heading]), torch.sin(current[..., g.heading])
            dx, dy = move[..., x], move[..., y]
            move = move.clone()
            move[..., x], move[..., y] = c * dx - s * dy, s * dx + c * dy
        if self.mode == "residual_local" and g.chain is not None:  # each point's motion in its own frame
            a, b = g.chain
            tangent, normal = chain_frames(current[..., a:b].unflatten(-1, (-1, 2)))
            local = move[..., a:b].unflatten(-1, (-1, 2))
            move = move.clone()
            move[..., a:b] = (local[..., :1] * tangent + local[..., 1:] * normal).flatten(-2)
        nxt = current + move
        if g.angles:
            idx = list(g.angles)
            nxt[..., idx] = wrap(nxt[..., idx])
        return (nxt - self.mean) / self.std, image_feature

    def push_units(self, action: torch.Tensor) -> torch.Tensor:
        """Normalised actions (..., A) in the push's physical units (the action box F was built with)."""
        return self.action_low + (action + 1) * 0.5 * (self.action_high - self.action_low)

    def chain_motion(self, points: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """(..., P, 2) motion of each point of chains (..., P, 2) pushed by normalised actions (..., A), in units
        of the motion's RMS: chain_net on chain_inputs, turned from the contact's frame to the table's. With
        `average_symmetries` set, the mean of that and of the motions of the push's three images under the
        chain's symmetries (chain_symmetries' copies), each taken back to this chain's frame: a prediction
        that obeys the symmetries exactly."""
        lead = action.shape[:-1]
        points, action = points.reshape(-1, *points.shape[-2:]), action.reshape(-1, action.shape[-1])
        motion = self._chain_motion(points, action)
        if self.average_symmetries:
            phys, length = self.push_units(action), chain_length(points)
            for mirror, reverse in SYMMETRIES:
                turned = push_image(self, phys, length, mirror, reverse)
                moved = self._chain_motion(chain_image(points, mirror, reverse), turned)
                motion = motion + chain_image(moved, mirror, reverse)
            motion = motion / (1 + len(SYMMETRIES))
        return motion.reshape(*lead, *points.shape[-2:])

    def _chain_motion(self, points: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """chain_motion of chains (R, P, 2) and actions (R, A), one image; without gradients in chunks of
        CHAIN_CHUNK chains (an evaluation's 40,000 pushes x 40 points)."""
        phys = self.push_units(action)
        size = len(action) if torch.is_grad_enabled() else CHAIN_CHUNK
        parts = []
        for k in range(0, len(action), size):
            x, tangent, normal = chain_inputs(points[k:k + size], phys[k:k + size, self.push.arc],
                                              phys[k:k + size, self.push.angle])
            act = action[k:k + size, None, :].expand(-1, points.shape[-2], -1)
            out = self.chain_net(torch.cat([act, x], -1))
            parts.append(out[..., :1] * tangent + out[..., 1:] * normal)
        return torch.cat(parts)

    def loss(self, predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """L2 between standardised next states; in the residual form angle differences are wrapped."""
        if self.mode == "direct" or not self.geometry.angles:
            return (predicted - target).pow(2).mean()
        physical = self.difference(predicted * self.std + self.mean, target * self.std + self.mean)
        return (physical / self.std).pow(2).mean()
