"""Where a row's invalid actions lie: how far outside the nearest cell, and across which action dims.

    .venv/bin/python benchmarks/probe_edges.py RUN/eval.json DATA/dense.h5 [--rows ndiv,ndiv+check]

Reads the actions `ndiv-train evaluate` saved (RUN/eval_samples.npz) and the cells of each held-out state
from the dense file (`constraint/params`: `low`, `high`, `period`, specs/dataset.md), and measures each
action's distance to every cell in the normalised box [-1, 1]^A (angles wrapped about the cell's centre).
An action inside a cell is at 0. For the invalid ones it prints the share within 0.02, 0.05, 0.1 and 0.2
of a cell (near an edge, or far out, e.g. between two cells), and, per action dim, the share of them
outside their nearest cell along that dim and the mean excess there. The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py
import numpy as np

RADII = (0.02, 0.05, 0.1, 0.2)


def signed_margins(actions: np.ndarray, low: np.ndarray, high: np.ndarray, period: np.ndarray,
                   scale: np.ndarray) -> np.ndarray:
    """(n, K, A) each action's distance inside each cell's two faces along each dim, the nearer one, in
    normalised units: negative outside the cell along that dim (angles wrapped about the cell's centre)."""
    out = np.zeros((len(actions), len(low), actions.shape[1]))
    for k in range(len(low)):
        for j in range(actions.shape[1]):
            x = actions[:, j]
            if period[j]:  # the angle nearest the cell's centre
                c = (low[k, j] + high[k, j]) / 2
                x = c + np.mod(x - c + period[j] / 2, period[j]) - period[j] / 2
            out[:, k, j] = np.minimum(x - low[k, j], high[k, j] - x) * scale[j]
    return out


def outside(actions: np.ndarray, low: np.ndarray, high: np.ndarray, period: np.ndarray,
            scale: np.ndarray) -> np.ndarray:
    """(n, K, A) how far each action lies outside each cell along each dim, in normalised units."""
    return np.maximum(0.0, -signed_margins(actions, low, high, period, scale))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("eval_json", type=Path)
    parser.add_argument("dense", type=Path)
    parser.add_argument("--rows", default="ndiv,ndiv+check")
    args = parser.parse_args()
    samples = np.load(args.eval_json.with_name(args.eval_json.stem + "_samples.npz"))
    with h5py.File(args.dense, "r") as f:
        params = {k: f[f"constraint/params/{k}"][()] for k in ("low", "high", "period")}
        scale = 2.0 / (f.attrs["action_high"] - f.attrs["action_low"])
        names = json.loads(f.attrs["action_names"])
    result = {}
    for row in args.rows.split(","):
        dists, per_dim = [], []
        for s in range(len(params["low"])):
            key = f"{row}/{s}/actions"
            if key not in samples:
                continue
            d = outside(samples[key].astype(np.float64), params["low"][s], params["high"][s], params["period"][s], scale)
            total = np.sqrt((d ** 2).sum(2))
            nearest = total.argmin(1)
            dists.append(total.min(1))
            per_dim.append(d[np.arange(len(d)), nearest])
        dist, dim = np.concatenate(dists), np.concatenate(per_dim)
        bad = dist > 0
        out = {"invalid": float(bad.mean()), **{f"invalid_within_{r:g}": float((bad & (dist <= r)).mean()) for r in RADII},
               "dims": {n: {"share_outside": float((dim[bad, j] > 0).mean()), "mean_excess": float(dim[bad, j].mean())}
                        for j, n in enumerate(names)}}
        result[row] = out
        print(f"{row}: {out['invalid']:.3f} of the actions outside every cell; within "
              + ", ".join(f"{r:g}: {out[f'invalid_within_{r:g}']:.3f}" for r in RADII))
        for n, v in out["dims"].items():
            print(f"    {n:12s} outside along it: {v['share_outside']:.2f} of the invalid, mean excess {v['mean_excess']:.3f}")
    print(json.dumps({"eval": str(args.eval_json), "rows": result}))


if __name__ == "__main__":
    main()
