"""Measure the trainer on the ball task: wall time per method and sample quality per setting.

    PYTHONPATH=. .venv/bin/python benchmarks/train_ball_sweep.py [--data data/ball] [--quick]

Trains each configuration on DATA/sparse.h5 (generating data/ball first if missing), draws 5000
actions, and scores them against DATA/dense.h5's hidden valid set: validity (share inside it),
modes (sectors holding >= 1% of the samples; the ball set has 5) and mode_tv (total variation
between the samples' and the ground truth's shares per sector; 0 = same balance). This is what
chose the defaults ndiv_lambda and beta1 (docs/training.md). Last line: one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ndiv_data.io.reader import NdivDataset  # noqa: E402
from ndiv_train.train.fit import fit  # noqa: E402
from ndiv_train.train.runs import plan_run  # noqa: E402
from ndiv_train.sample import load_run  # noqa: E402

SWEEP = [  # (label, config overrides)
    ("ndiv default", {"method": "ndiv"}),
    ("gan default", {"method": "gan"}),
    ("vae default", {"method": "vae"}),
    ("msgan default", {"method": "msgan"}),
    ("ndiv lambda=1", {"method": "ndiv", "ndiv_lambda": 1.0}),
    ("ndiv lambda=100", {"method": "ndiv", "ndiv_lambda": 100.0}),
    ("ndiv beta1=0.5", {"method": "ndiv", "beta1": 0.5}),
    ("gan beta1=0.5", {"method": "gan", "beta1": 0.5}),
]


def score(run_dir: Path, dense: Path, n: int = 5000) -> dict:
    run = load_run(run_dir)
    with NdivDataset(dense) as ds:
        region = ds.constraint(0)
        truth = ds.array("constraint/component")[ds.array("state_index") == 0]
        states, images = ds.array("states/state")[:1], ds.array("states/image")[:1]
    actions = run.denormalize(run.sample_actions(states, images, n, rng=0)[0])
    comp = region.component(actions)
    k = region.num_components
    share = np.bincount(comp[comp >= 0], minlength=k) / len(comp)
    truth_share = np.bincount(truth, minlength=k) / len(truth)
    return {"validity": float((comp >= 0).mean()), "modes": int((share >= 0.01).sum()),
            "mode_tv": float(0.5 * np.abs(share / max(share.sum(), 1e-12) - truth_share).sum())}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", type=Path, default=Path("data/ball"))
    parser.add_argument("--quick", action="store_true", help="only the four methods at their defaults")
    parser.add_argument("--seeds", type=int, default=1)
    args = parser.parse_args()
    if not (args.data / "sparse.h5").exists():
        from ndiv_data.generate import GenerateRequest, generate
        generate(GenerateRequest("ball", args.data, n=600))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, values in (SWEEP[:4] if args.quick else SWEEP):
            for seed in range(args.seeds):
                out = Path(tmp) / f"{label.replace(' ', '_')}_{seed}"
                plan = plan_run(args.data / "sparse.h5", out, False, values | {"seed": seed})
                t0 = time.perf_counter()
                fit(plan, progress=False)
                seconds = time.perf_counter() - t0
                rows.append({"label": label, "seed": seed, "fit_s": round(seconds, 1), **score(out, args.data / "dense.h5")})
                r = rows[-1]
                print(f"{label:18s} seed {seed}  fit {r['fit_s']:6.1f} s  validity {r['validity']:.3f}  "
                      f"modes {r['modes']}/5  mode_tv {r['mode_tv']:.3f}", flush=True)
    print(json.dumps({"rows": rows}))


if __name__ == "__main__":
    main()
