"""How well does F's chain motion model (`dynamics = residual_chain`) predict a pushed rope, given the TRUE rope?

    .venv/bin/python benchmarks/probe_chain_motion.py DATA_DIR [--steps 6000] [--rows 32] [--lr 1e-3]
        [--symmetry] [--dilated] [--averaged]

Trains the chain part of the trainer's forward model (models/dynamics.py: ChainConv on chain_inputs, in
the contact's frame) on the pushes of DATA_DIR/sparse.h5, reading each push's current rope from the file
instead of from an image, with F's loss, Adam and --rows pushes a step (the rope presets: 8 states x 4
rows; --symmetry and --dilated: the config fields f_symmetry and f_chain_dilated, each step's pushes
with their mirrored and reversed copies, convolutions dilated 1, 2, 4; --averaged: the motion trained as
the mean over the four images of each push, ForwardDynamics.average_symmetries). Printed every 2,000 steps:
its error (evaluation/forward_error.py: mean particle distance, cm) on the training pushes and on 8,000 of
the held-out pushes of DATA_DIR/dense.h5, also with the prediction averaged over the symmetries (what a
run trained with f_symmetry predicts: TrainedRun.f_symmetric), beside no-move's. What an image read-out
adds to that error is `benchmarks/probe_f_readout.py`'s. One thread, seed 0; the last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ndiv_data.io.reader import NdivDataset  # noqa: E402
from ndiv_train.evaluation.forward_error import physical_error  # noqa: E402
from ndiv_train.models import Sizes  # noqa: E402
from ndiv_train.models.dynamics import ChainPush, ForwardDynamics, StateGeometry, chain_symmetries  # noqa: E402


def pushes(path: Path, limit: int | None = None):
    """(current state, normalised action, next state) of a file's rows, float32 tensors, and its info."""
    with NdivDataset(path) as ds:
        info = ds.info
        index, action, nxt = ds.array("state_index"), ds.array("action"), ds.array("next_state")
        states = ds.array("states/state")
        if limit and len(index) > limit:
            pick = np.sort(np.random.default_rng(0).choice(len(index), limit, replace=False))
            index, action, nxt = index[pick], action[pick], nxt[pick]
        norm = ds.normalize_action(action)
    return [torch.tensor(np.asarray(x, np.float32)) for x in (states[index], norm, nxt)], info


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path)
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--rows", type=int, default=32)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--symmetry", action="store_true",
                        help="train on each push and its mirrored and reversed copies")
    parser.add_argument("--dilated", action="store_true", help="the chain convolutions dilated 1, 2, 4")
    parser.add_argument("--averaged", action="store_true",
                        help="train the motion averaged over the chain's symmetries (each push once)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    (s, a, n), info = pushes(args.data / "sparse.h5")
    (s_te, a_te, n_te), _ = pushes(args.data / "dense.h5", 8000)
    sizes = Sizes.of(info)
    geometry = StateGeometry.of(info.state_layout, info.state_dim)
    push = ChainPush.of(sizes.action_units, sizes.action_low, sizes.action_high)
    if geometry.chain is None or push is None:
        print(f"error: {args.data} is not a chain pushed at a point (residual_chain needs one)", file=sys.stderr)
        return 2
    dyn = ForwardDynamics(16, info.action_dim, info.state_dim, 0, 128, "residual_chain", geometry, push, args.dilated)
    mean, std = s.mean(0), s.std(0).clamp_min(1e-6)
    dyn.set_scales(mean, std, s, n)
    opt = torch.optim.Adam(dyn.chain_net.parameters(), args.lr)

    def predict(current, action):  # standardised, as F's loss sees it; the read-out replaced by the truth
        dyn.read_state = lambda feature: current
        return dyn(torch.zeros(len(current), 16), action)[0]

    def error(current, action, nxt, symmetric: bool = args.averaged) -> float:
        dyn.average_symmetries = symmetric
        with torch.no_grad():
            guess = predict(current, action) * std + mean
        dyn.average_symmetries = args.averaged
        return physical_error(info.state_layout, guess.numpy(), nxt.numpy())["pos_cm"]

    dyn.average_symmetries = args.averaged
    gen, t0, out = torch.Generator().manual_seed(0), time.perf_counter(), {}
    for step in range(1, args.steps + 1):
        b = torch.randint(0, len(s), (args.rows,), generator=gen)
        current, action, nxt = (s[b], a[b], n[b]) if not args.symmetry else chain_symmetries(dyn, s[b], a[b], n[b])
        loss = dyn.loss(predict(current, action), (nxt - mean) / std)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % 2000 == 0 or step == args.steps:
            out = {"step": step, "train_cm": error(s, a, n), "held_out_cm": error(s_te, a_te, n_te),
                   "held_out_symmetric_cm": error(s_te, a_te, n_te, True),
                   "nomove_cm": physical_error(info.state_layout, s_te.numpy(), n_te.numpy())["pos_cm"],
                   "seconds": round(time.perf_counter() - t0, 1)}
            print(f"step {step}: training {out['train_cm']:.2f} cm, held-out {out['held_out_cm']:.2f} cm "
                  f"(averaged over the symmetries {out['held_out_symmetric_cm']:.2f}; no-move {out['nomove_cm']:.2f}), "
                  f"{out['seconds']:.0f} s", flush=True)
    print(json.dumps(out | {"data": str(args.data), "rows": args.rows, "lr": args.lr, "symmetry": args.symmetry,
                            "dilated": args.dilated, "averaged": args.averaged}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
