"""How well the proposals' plausibility tells valid actions from invalid ones, without the hidden set:
the AUC (probability that a valid action scores above an invalid one) of D's score, of minus G's latent
stretch (log |dG/dz|), and of their standardised difference (what the ranking uses, plan/propose.py),
over a run's own samples at each held-out state of a dense file.

    .venv/bin/python benchmarks/probe_plausibility.py --run runs/roller-ndiv-s0 --dense data/roller/dense.h5

The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ndiv_train.evaluation.truth import load_truth  # noqa: E402
from ndiv_train.plan import draw_candidates  # noqa: E402
from ndiv_train.sample import load_run  # noqa: E402


def auc(score: np.ndarray, positive: np.ndarray) -> float | None:
    """P(score of a positive > score of a negative), ties counted half (Mann-Whitney)."""
    pos, neg = score[positive], score[~positive]
    if len(pos) == 0 or len(neg) == 0:
        return None
    ranks = np.argsort(np.argsort(np.concatenate([pos, neg]), kind="stable"), kind="stable") + 1.0
    return float((ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--dense", type=Path, required=True)
    parser.add_argument("--samples", type=int, default=4000, help="samples per state")
    parser.add_argument("--states", type=int, help="test states to use (default: all)")
    args = parser.parse_args()
    run, truth = load_run(args.run), load_truth(args.dense, max_states=args.states)
    rows = []
    print(f"{'state':>5} {'valid':>6} {'D':>6} {'-stretch':>8} {'both':>6}")
    for s, state in enumerate(truth.states):
        c = draw_candidates(run, state.state, state.image, args.samples, rng=s)
        valid = state.region.component(truth.denormalize(c.normalized)) >= 0
        row = {"state": s, "valid": float(valid.mean()),
               "d": None if c.plausibility is None else auc(c.plausibility, valid),
               "stretch": auc(-c.stretch, valid), "both": auc(c.score(), valid)}
        rows.append(row)
        cells = " ".join("     -" if row[k] is None else f"{row[k]:6.3f}" for k in ("d",))
        print(f"{s:>5} {row['valid']:6.3f} {cells} {row['stretch']:8.3f} {row['both']:6.3f}")
    means = {k: float(np.mean([r[k] for r in rows if r[k] is not None])) if any(r[k] is not None for r in rows)
             else None for k in ("valid", "d", "stretch", "both")}
    print("mean  " + " ".join(f"{k} {v:.3f}" for k, v in means.items() if v is not None))
    print(json.dumps({"run": str(args.run), "dense": str(args.dense), "mean": means, "states": rows}))


if __name__ == "__main__":
    main()
