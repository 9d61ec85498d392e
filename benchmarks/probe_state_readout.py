"""How well does a stage-1 encoder's feature encode the state? A probe, on training and held-out images.

    .venv/bin/python benchmarks/probe_state_readout.py DATA_DIR [--ae-steps 300] [--state-weight 0]

Trains the trainer's conv autoencoder (models/autoencoder.py) on the images of DATA_DIR/sparse.h5 (the
states table and every next image) as stage 1 does, for --ae-steps steps, optionally with the state
regression term of `ae_state_weight`; then freezes it and fits a fresh MLP probe (3,000 steps) from the
feature to the true state, on the same images. Printed: the probe's error in physical units
(evaluation/forward_error.py) on those images and on the held-out states of DATA_DIR/dense.h5. A
feature that G, D and F could read the pose from has a small held-out error. One thread, seed 0.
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
from ndiv_train.models.autoencoder import ConvAutoencoder, images_to_tensor  # noqa: E402
from ndiv_train.models.dynamics import StateGeometry, readout_target, readout_width, state_from_readout  # noqa: E402
from ndiv_train.models.generator import mlp  # noqa: E402


def fit(net_params, loss_fn, steps: int, size: int, batch: int) -> None:
    opt = torch.optim.Adam(net_params, lr=1e-3)
    for _ in range(steps):
        loss = loss_fn(torch.randint(0, size, (batch,)))
        opt.zero_grad()
        loss.backward()
        opt.step()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path)
    parser.add_argument("--ae-steps", type=int, default=300)
    parser.add_argument("--state-weight", type=float, default=0.0)
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    torch.set_num_threads(1)
    with NdivDataset(args.data / "sparse.h5") as ds:
        images = np.concatenate([ds.array("states/image"), ds.array("next_image")])
        states = np.concatenate([ds.array("states/state"), ds.array("next_state")])
        layout, size = ds.info.state_layout, ds.info.image_size
    with NdivDataset(args.data / "dense.h5") as ds:
        test_images, test_states = ds.array("states/image"), ds.array("states/state")
    geometry = StateGeometry.of(layout, states.shape[1])
    mean = torch.tensor(states.mean(0), dtype=torch.float32)
    std = torch.tensor(np.where(states.std(0) > 1e-8, states.std(0), 1.0), dtype=torch.float32)
    target = readout_target(geometry, torch.tensor(states), mean, std)
    x, x_test = images_to_tensor(images), images_to_tensor(test_images)

    start = time.perf_counter()
    ae, head = ConvAutoencoder(size, 16), mlp([16, 128, readout_width(geometry)])

    def stage1(i):
        feature = ae.encode(x[i])
        loss = (ae.decode(feature) - x[i]).pow(2).mean()
        return loss + args.state_weight * (head(feature) - target[i]).pow(2).mean() if args.state_weight else loss

    fit(list(ae.parameters()) + list(head.parameters()), stage1, args.ae_steps, len(x), 32)
    with torch.no_grad():
        feats = torch.cat([ae.encode(x[k:k + 256]) for k in range(0, len(x), 256)])
        test_feats = ae.encode(x_test)
    probe = mlp([16, 128, 128, readout_width(geometry)])
    fit(probe.parameters(), lambda i: (probe(feats[i]) - target[i]).pow(2).mean(), 3000, len(feats), 256)

    def error(f, truth):
        with torch.no_grad():
            guess = state_from_readout(geometry, probe(f), mean, std).numpy()
        return {k: None if v is None else round(v, 3) for k, v in physical_error(layout, guess, truth).items()}

    result = {"data": str(args.data), "ae_steps": args.ae_steps, "state_weight": args.state_weight,
              "images": len(x), "held_out_states": len(test_states), "seconds": round(time.perf_counter() - start, 1),
              "train": error(feats, states), "held_out": error(test_feats, test_states)}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
