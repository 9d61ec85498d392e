"""Where a row's JSD comes from: invalid mass or the density's shape inside the valid set.

    python scripts/jsd_floor.py runs/ball-ndiv-s0/eval.json [--bandwidths 0,0.01,0.02,0.03,0.05]

A diagnostic, not a table row (specs/evaluation.md defines the table). For each test state in the
evaluation's samples file it prints, against the dense truth of that state (normalised box, 20 bins):
- every saved row's JSD, and its JSD once its invalid samples are dropped (if the two are close, the
  row's JSD comes from how its density is shaped inside the valid set, not from invalid samples);
- the `train` actions smoothed by a Gaussian kernel of each bandwidth (10,000 draws): what a model that
  only blurs its training sample would score, JSD and validity.
The samples file may keep fewer samples per row than the evaluation drew (2,000 of 10,000 in a full
run), so a row's JSD here sits a little above its table value: fewer samples, more histogram noise.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from ndiv_data.errors import NdivError
from ndiv_train import metrics
from ndiv_train.evaluate import read_eval, samples_path
from ndiv_train.references import load_truth
from ndiv_train.scoring import JSD_BINS

KERNEL_DRAWS = 10_000


def floor(eval_json, bandwidths: list[float]) -> list[dict]:
    """Per test state: {row: (JSD, JSD of its valid samples only, validity)} and {bandwidth: (JSD, validity)}."""
    ev = read_eval(eval_json)  # a folder means its eval.json; ev["_path"] is the file read
    truth = load_truth(ev["dense"])
    saved = np.load(samples_path(ev["_path"]))
    low, high = -np.ones(len(truth.low)), np.ones(len(truth.low))
    jsd = lambda a, b: metrics.jensen_shannon(a, b, low, high, JSD_BINS)
    rng = np.random.default_rng(0)
    out = []
    for s, state in enumerate(truth.states):
        dense = state.actions  # the truth half, already normalised
        rows, kernels, sizes = {}, {}, {}
        for row in sorted({k.split("/")[0] for k in saved.files if k.endswith(f"/{s}/actions")} - {"truth"}):
            raw = saved[f"{row}/{s}/actions"]  # an npz read: once per row
            valid = state.region.component(raw) >= 0
            norm = truth.normalize(raw)
            rows[row], sizes[row] = (jsd(norm, dense), jsd(norm[valid], dense), float(valid.mean())), len(raw)
        if f"train/{s}/actions" in saved.files:
            train = truth.normalize(saved[f"train/{s}/actions"])
            for h in bandwidths:
                draw = train[rng.integers(0, len(train), KERNEL_DRAWS)] + h * rng.normal(size=(KERNEL_DRAWS, train.shape[1]))
                kernels[h] = (jsd(draw, dense), float((state.region.component(truth.denormalize(draw)) >= 0).mean()))
        out.append({"n": len(dense), "rows": rows, "kernels": kernels, "sizes": sizes})
    return out


def print_floor(states: list[dict]) -> None:
    for s, st in enumerate(states):
        print(f"state {s}: dense truth n = {st['n']}")
        for row, (j, jv, v) in st["rows"].items():
            print(f"  {row:16s} n = {st['sizes'][row]:5d}  JSD {j:.3f}  valid only {jv:.3f}  validity {v:.3f}")
        for h, (j, v) in st["kernels"].items():
            print(f"  train, kernel h = {h:<5g} JSD {j:.3f}  validity {v:.3f}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("eval_json", help="an eval.json (or its run folder) with its _samples.npz beside it")
    parser.add_argument("--bandwidths", default="0,0.01,0.02,0.03,0.05", help="kernel std in the normalised box")
    args = parser.parse_args(argv)
    try:
        print_floor(floor(args.eval_json, [float(h) for h in args.bandwidths.split(",")]))
    except (NdivError, ValueError, OSError) as exc:
        print(f"jsd_floor: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
