"""How far off is F's own encoder's read-out of held-out states, against its training steps? A curve.

    .venv/bin/python benchmarks/probe_f_encoder.py DATA_DIR [--steps 24000] [--coords] [--every 2000]

Trains the trainer's `ConvStateEncoder` (models/autoencoder.py; `--coords`: with `f_coords = true`) as
stage 1 trains F's encoder: every image of DATA_DIR/sparse.h5 (the states table, image-only states
included, and every next image) against its true state (models/dynamics.py, readout_target), batches
of 32, Adam at lr 1e-3. Every --every steps it prints the error of its head's read-out
(evaluation/forward_error.py, cm / deg) on the held-out states of DATA_DIR/dense.h5 and on the first 32
training states. F's prediction adds its motion to such a read-out (`f_readout = encoder`), so this
bounds F's error from below. One thread, seed 0; the last line is one JSON object of the whole curve.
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
from ndiv_train.models.autoencoder import ConvStateEncoder, images_to_tensor  # noqa: E402
from ndiv_train.models.dynamics import StateGeometry, readout_target, readout_width, state_from_readout  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path)
    parser.add_argument("--steps", type=int, default=24000)
    parser.add_argument("--every", type=int, default=2000)
    parser.add_argument("--coords", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    with NdivDataset(args.data / "sparse.h5") as ds:
        info = ds.info
        images = np.concatenate([ds.array("states/image"), ds.array("next_image")])
        states = np.concatenate([ds.array("states/state"), ds.array("next_state")])
    with NdivDataset(args.data / "dense.h5") as ds:
        held_images, held_states = ds.array("states/image"), ds.array("states/state")
    geometry = StateGeometry.of(info.state_layout, info.state_dim)
    truth = torch.tensor(states)
    mean, std = truth.mean(0), truth.std(0).clamp_min(1e-6)
    x, target = images_to_tensor(torch.tensor(images)), readout_target(geometry, truth, mean, std)
    torch.manual_seed(0)
    net = ConvStateEncoder(info.image_size, 16, readout_width(geometry), coords=args.coords)
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    gen = torch.Generator().manual_seed(0)

    def error(imgs, true) -> dict:
        with torch.no_grad():
            guess = state_from_readout(geometry, net(images_to_tensor(torch.tensor(imgs))), mean, std)
        return physical_error(info.state_layout, guess.numpy(), true)

    curve, t0 = [], time.perf_counter()
    for step in range(1, args.steps + 1):
        b = torch.randint(0, len(x), (32,), generator=gen)
        loss = (net(x[b]) - target[b]).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % args.every == 0 or step == args.steps:
            point = {"step": step, "loss": loss.item(), "held_out": error(held_images, held_states),
                     "train": error(images[:32], states[:32]), "seconds": round(time.perf_counter() - t0, 1)}
            curve.append(point)
            fmt = lambda e: ", ".join(f"{k} {v:.2f}" for k, v in e.items() if v is not None)
            print(f"step {step}: held-out {fmt(point['held_out'])}; training states {fmt(point['train'])}; "
                  f"{point['seconds']:.0f} s", flush=True)
    print(json.dumps({"data": str(args.data), "coords": args.coords, "curve": curve}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
