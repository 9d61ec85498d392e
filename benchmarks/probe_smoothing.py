"""What the training actions allow a model that ignores the state: the pooled training actions resampled and
jittered by Gaussian noise of std h (a kernel density estimate), scored like a table row at every test state
and re-simulated, beside `train` itself and, with --runs, each run's own row.

    .venv/bin/python benchmarks/probe_smoothing.py --dense data/roller/dense.h5 --sparse data/roller/sparse.h5
        [--h 0.005,0.01,0.02,0.03,0.05] [--runs runs/roller-ndiv-s?] [--n 4000] [--resim 1000] [--states K]

h sets how far past the training actions the estimate reaches. The noise is in the normalised box
[-1, 1]^A (angles wrapped, the other dims clipped to the box); the estimate never sees the hidden set.
Every h is drawn 3 times (seeds 0, 1, 2) and the 3 scores averaged. One more h is the one the training
actions alone pick, the `smoothed` reference row's (evaluation/smoothing.py: of its grid, the h under
which each training action, left out in turn, is likeliest), marked `(picked)`. One diagnostic row reads
the hidden set, to show what the right shape buys from the same actions (rope and roller, whose cells are
boxes): `boxes` labels each training action by its cell
and draws uniformly in the smallest box around each cell's actions, a cell chosen in proportion to its
count. No row of the tables assumes that shape. Every row is scored by evaluation/scoring.py (JSD, SW,
validity, coverage) against the state's truth half, and its first --resim actions are re-simulated
(outcome validity: in a cell and within the outcome limits). The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ndiv_data import outcomes  # noqa: E402
from ndiv_data.tasks import get_task  # noqa: E402
from ndiv_train.evaluation import smoothing  # noqa: E402
from ndiv_train.evaluation.references import load_train  # noqa: E402
from ndiv_train.evaluation.scoring import score_actions  # noqa: E402
from ndiv_train.evaluation.truth import load_truth  # noqa: E402

KEYS = ("jsd", "sw", "validity", "coverage", "outcome_validity")
DRAWS = 3


def boxes(pool: np.ndarray, state, truth, n: int, periodic: np.ndarray, rng) -> np.ndarray:
    """n draws uniform in the smallest box around each cell's pooled actions (cells read from the hidden
    set; periodic dims measured from the cell's own low corner, so no box straddles the wrap)."""
    region = state.region
    labels = region.component(truth.denormalize(pool))
    cells, counts = np.unique(labels[labels >= 0], return_counts=True)
    low_n = truth.normalize(np.asarray(region.low, np.float64))
    out = []
    for k, c in zip(cells, rng.multinomial(n, counts / counts.sum())):
        mine = pool[labels == k]
        shifted = np.where(periodic, low_n[k] + np.mod(mine - low_n[k], 2.0), mine)
        lo, hi = shifted.min(0), shifted.max(0)
        out.append(lo + (hi - lo) * rng.random((c, pool.shape[1])))
    return smoothing.into_box(rng.permutation(np.concatenate(out)), periodic)


def run_samples(run, state, n: int, seed: int) -> np.ndarray:
    """n normalised actions of a run (G's moving average, with its sampling noise) at a state."""
    return run.sample_actions(state.state[None], state.image[None], n, rng=seed)[0].astype(np.float64)


def scored(task, state, truth, actions: np.ndarray, resim: int) -> dict:
    out = score_actions(actions, state, truth)
    valid = outcomes.simulate_checked(task, state.region, state.state, truth.denormalize(actions[:resim]))["valid"]
    return {k: float(out[k]) for k in KEYS[:-1]} | {"outcome_validity": float(valid.mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dense", type=Path, required=True)
    parser.add_argument("--sparse", type=Path, required=True)
    parser.add_argument("--h", default="0.01,0.02,0.03,0.05,0.08", help="kernel stds, normalised box")
    parser.add_argument("--runs", type=Path, nargs="*", default=[])
    parser.add_argument("--n", type=int, default=4000, help="samples per state and row")
    parser.add_argument("--resim", type=int, default=1000, help="of them re-simulated")
    parser.add_argument("--states", type=int, help="test states to use (default: all)")
    args = parser.parse_args()
    truth = load_truth(args.dense, n=args.n, max_states=args.states)
    task = get_task(truth.task, **truth.sim_params)
    train = load_train(args.sparse, truth)
    periodic = smoothing.periodic_dims(truth.states[0].region, len(truth.low))
    h_val = train.kernel_std  # the `smoothed` reference row's (evaluation/smoothing.py)
    print(f"kernel std picked by the training actions, each left out: {h_val:g}", file=sys.stderr)
    stds = sorted({float(x) for x in args.h.split(",")} | {h_val})
    runs = {}
    if args.runs:
        from ndiv_train.sample import load_run  # torch only when a run is asked for
        runs = {d.name: load_run(d) for d in args.runs}
    per_row: dict[str, list[dict]] = {}
    for s, state in enumerate(truth.states):
        pool = train.for_state(state.row)[0]
        rows = {"train": [pool]}
        for h in stds:
            rows[f"train + N(0, {h:g})" + (" (picked)" if h == h_val else "")] = [
                smoothing.smoothed(pool, h, args.n, periodic, np.random.default_rng([d, s])) for d in range(DRAWS)]
        if hasattr(state.region, "low"):  # a boxes family (rope, roller); ball's sectors are not boxes
            rows["boxes (hidden set)"] = [boxes(pool, state, truth, args.n, periodic, np.random.default_rng([d, s]))
                                          for d in range(DRAWS)]
        for name, run in runs.items():
            rows[name] = [run_samples(run, state, args.n, 1000 + s)]
        for row, draws in rows.items():
            scores = [scored(task, state, truth, a, args.resim) for a in draws]
            per_row.setdefault(row, []).append({k: float(np.mean([v[k] for v in scores])) for k in KEYS})
        print(f"  state {s}: " + ", ".join(f"{r} {per_row[r][-1]['coverage']:.3f}" for r in rows), file=sys.stderr)
    mean = {row: {k: float(np.mean([p[k] for p in ps])) for k in KEYS} for row, ps in per_row.items()}
    print(f"{'row':<34}" + "".join(f"{k:>18}" for k in KEYS))
    for row, m in mean.items():
        print(f"{row:<34}" + "".join(f"{m[k]:>18.4f}" for k in KEYS))
    print(json.dumps({"dense": str(args.dense), "n": args.n, "resim": args.resim, "h_val": h_val, "mean": mean}))


if __name__ == "__main__":
    main()
