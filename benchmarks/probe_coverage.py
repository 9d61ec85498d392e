"""Where a row's coverage is lost: the truth points it leaves uncovered, by where they lie in their cell
and by how often their action is outcome-valid over the training states.

    .venv/bin/python benchmarks/probe_coverage.py --runs runs/roller-ndiv-s? --dense data/roller/dense.h5
        [--n 4000] [--acceptance 800] [--variants]

Coverage (specs/evaluation.md, Naeem et al. 2020, k = 5) counts the truth points with a sample inside
their 5-NN ball. At each held-out state the run draws n samples (seed 1000 + state), and every truth
point is labelled covered or not, by the run, by the oracle half and by `train` (the pooled training
actions), all through the same code. The points are then grouped two ways:
- by their margin inside their cell: the distance, in the normalised box [-1, 1]^A, to the nearest face
  of the cell they lie in (angles wrapped), and, for those within 0.05 of a face, by that face's dim;
- by their pooled acceptance: the share of the training states from which the action, simulated, passes
  the outcome limits (--acceptance truth points a state, 0 to skip). The training actions are drawn
  from the cells in proportion to it, so a region with a low share is one the training data shows
  rarely, and one only a model of the state's outcome limits could put more samples in.
--variants adds other samplers of the same run, none of which sees the hidden set, scored by the
evaluation's code (outcome validity on the first 1,000, re-simulated): two of G's moving average, `raw`
(G's own weights, the average's input) and `averaged` (the average's weights averaged again over the run's
saved checkpoints, a longer average), and two resamplings of G's draws: `flat`, n of 2n draws taken in
proportion to |det dG/dz| (G's density over its image made uniform, which the truth is over the valid
set; where the latent has more dims than the action, sqrt(det(J J^T)) stands in for it), and
`widened`, z drawn from U(-0.03, 1.03)^d (G extrapolated past its latent cube, towards the faces).
Shares and coverages are pooled over the states and runs. The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import h5py
import numpy as np
import torch
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from probe_edges import signed_margins  # noqa: E402
from probe_filter import KEYS, simulated  # noqa: E402
from ndiv_data.tasks import get_task  # noqa: E402
from ndiv_train.evaluation.metrics import _kth_neighbour_radius  # noqa: E402
from ndiv_train.evaluation.references import load_train  # noqa: E402
from ndiv_train.evaluation.scoring import score_actions  # noqa: E402
from ndiv_train.evaluation.truth import load_truth  # noqa: E402
from ndiv_train.plan.propose import STEP  # noqa: E402
from ndiv_train.sample import load_run  # noqa: E402

MARGINS = (0.0, 0.02, 0.05, 0.1, np.inf)
SHARES = (0.0, 0.25, 0.5, 0.75, 0.9, 1.0 + 1e-9)
NEAR_FACE = 0.05
WIDEN = 0.03
ROWS = ("run", "oracle", "train")


def margins(actions: np.ndarray, low, high, period, scale) -> np.ndarray:
    """(n, A) each action's distance inside the cell holding it to that cell's faces, per dim (normalised)."""
    signed = signed_margins(actions, low, high, period, scale)  # (n, K, A)
    best = np.full(actions.shape, -np.inf)
    for k in range(len(low)):
        inside = (signed[:, k] >= 0).all(1)
        best[inside] = signed[inside, k]
    return best


def acceptance(task, train_states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """(n,) share of the training states from which each action (physical units) passes the outcome limits."""
    ok = np.zeros((len(train_states), len(actions)), bool)
    for i, start in enumerate(train_states):
        starts = np.repeat(start[None], len(actions), axis=0).astype(np.float32)
        ok[i] = task.outcome_valid(starts, actions, task.simulate(starts, actions, "cpu"))
    return ok.mean(0)


def log_det_jacobian(run, state, z, eps, actions) -> np.ndarray:
    """(m,) log sqrt(det(J J^T)), J = dG/dz, at each latent: log |det J| where the latent has the action's
    dims (roller), the volume factor of G's map where it has more (rope). Forward differences; -inf where
    G is clipped flat."""
    cols = [(run.sample_actions(state.state[None], state.image[None], z.shape[1], z=z + STEP * np.eye(z.shape[2],
             dtype=np.float32)[i], eps=eps)[0] - actions) / STEP for i in range(z.shape[2])]
    jac = np.stack(cols, -1).astype(np.float64)  # (m, A, latent)
    sign, logdet = np.linalg.slogdet(jac @ np.swapaxes(jac, 1, 2))
    return np.where(sign > 0, logdet / 2, -np.inf)


def variants(run, state, truth, task, n: int, rng) -> dict:
    """{variant: (n, A) normalised actions} of the two resamplings (module docstring)."""
    feature = run.conditioning(state.state[None], state.image[None])
    z = run.draw_latents(1, 2 * n, rng)
    eps = rng.standard_normal((1, 2 * n, feature.shape[-1])).astype(np.float32) if run.sampling_noise > 0 else None
    drawn = run.sample_actions(state.state[None], state.image[None], 2 * n, z=z, eps=eps)[0]
    key = np.maximum(log_det_jacobian(run, state, z, eps, drawn), -1e9) + rng.gumbel(size=2 * n)
    flat = drawn[np.sort(np.argsort(-key)[:n])]  # n drawn without replacement, in proportion to |det dG/dz|
    wide = (rng.random((1, n, z.shape[2])) * (1 + 2 * WIDEN) - WIDEN).astype(np.float32)
    return {"flat": flat, "widened": run.sample_actions(state.state[None], state.image[None], n, z=wide, rng=rng)[0]}


def tally(counts: np.ndarray, covered: np.ndarray, groups: list[np.ndarray]) -> None:
    """Add (covered, all) of each group of truth points (a boolean mask) to its row of counts."""
    for i, sel in enumerate(groups):
        counts[i] += covered[sel].sum(), sel.sum()


def other_generators(run_dir: Path) -> dict:
    """{name: the run with another G}: its raw G, and its moving average averaged over its checkpoints."""
    raw, averaged = load_run(run_dir), load_run(run_dir)
    raw.nets["gen_ema"] = raw.nets["gen"]
    saved = [torch.load(c, map_location="cpu", weights_only=False)["models"]["gen_ema"]
             for c in sorted((run_dir / "checkpoints").glob("*.pt"))]
    mean = {k: sum(sd[k] for sd in saved) / len(saved) if saved[0][k].is_floating_point() else saved[-1][k]
            for k in saved[0]}
    averaged.nets["gen_ema"].load_state_dict(mean)
    return {"raw": raw, "averaged": averaged}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, nargs="+", required=True)
    parser.add_argument("--dense", type=Path, required=True)
    parser.add_argument("--n", type=int, default=4000, help="samples drawn per state")
    parser.add_argument("--acceptance", type=int, default=800, help="truth points a state whose pooled acceptance "
                        "is simulated (0: skip)")
    parser.add_argument("--variants", action="store_true", help="score the raw, averaged, flat and widened samplers")
    args = parser.parse_args()
    truth = load_truth(args.dense, n=args.n)
    task = get_task(truth.task, **truth.sim_params)
    with h5py.File(args.dense, "r") as f:
        cells = {k: f[f"constraint/params/{k}"][()] for k in ("low", "high", "period")}
        scale = 2.0 / (f.attrs["action_high"] - f.attrs["action_low"])
        names = json.loads(f.attrs["action_names"])
    by_margin = np.zeros((len(ROWS), len(MARGINS) - 1, 2))
    by_face = np.zeros((len(ROWS), len(names), 2))
    by_share = np.zeros((len(ROWS), len(SHARES) - 1, 2))
    scored: dict[str, list[dict]] = {}
    for run_dir in args.runs:
        run = load_run(run_dir)
        others = other_generators(run_dir) if args.variants else {}
        train = load_train(run.data_path, truth)
        with h5py.File(run.data_path, "r") as f:
            train_states = f["states/state"][()][np.unique(f["state_index"][()])]
        for s, state in enumerate(truth.states):
            rng = np.random.default_rng(1000 + s)
            drawn = run.sample_actions(state.state[None], state.image[None], args.n, rng=rng)[0]
            real, radii = state.actions, _kth_neighbour_radius(state.actions, 5)
            m = margins(truth.denormalize(real), *(cells[k][s] for k in ("low", "high", "period")), scale)
            margin, face = m.min(1), m.argmin(1)
            in_margin = [(margin >= a) & (margin < b) for a, b in zip(MARGINS, MARGINS[1:])]
            near_face = [(margin < NEAR_FACE) & (face == j) for j in range(len(names))]
            pick = np.random.default_rng(s).choice(len(real), min(args.acceptance, len(real)), replace=False)
            if args.acceptance:
                share = acceptance(task, train_states, truth.denormalize(real[pick]).astype(np.float32))
                in_share = [(share >= a) & (share < b) for a, b in zip(SHARES, SHARES[1:])]
            for r, fake in enumerate((drawn, state.oracle_actions, train.for_state(state.row)[0])):
                covered = cKDTree(fake).query(real, k=1)[0] <= radii + 1e-12
                tally(by_margin[r], covered, in_margin)
                tally(by_face[r], covered, near_face)
                if args.acceptance:
                    tally(by_share[r], covered[pick], in_share)
            if args.variants:
                rng = np.random.default_rng(2000 + s)
                same = {name: other.sample_actions(state.state[None], state.image[None], args.n,
                                                   rng=np.random.default_rng(1000 + s))[0]
                        for name, other in others.items()}
                for name, acts in {"run": drawn, **same, **variants(run, state, truth, task, args.n, rng)}.items():
                    out = score_actions(acts, state, truth)
                    resim = simulated(task, state, truth, acts[:1000].astype(np.float64))
                    out["outcome_validity"] = float(resim["valid"].mean())
                    scored.setdefault(name, []).append({k: float(out[k]) for k in KEYS})
            print(f"  {run_dir.name} state {s}", file=sys.stderr, flush=True)

    def table(title: str, labels: list[str], counts: np.ndarray) -> dict:
        total = counts[0, :, 1].sum()
        print(f"\n{title:<26}{'share':>16}" + "".join(f"{r:>10}" for r in ROWS))
        out = {}
        for i, label in enumerate(labels):
            cov = counts[:, i, 0] / np.maximum(counts[:, i, 1], 1)
            out[label] = {"share": float(counts[0, i, 1] / total), **{r: float(c) for r, c in zip(ROWS, cov)}}
            print(f"{label:<26}{out[label]['share']:>16.3f}" + "".join(f"{c:>10.3f}" for c in cov))
        return out
    result = {"dense": str(args.dense), "runs": [str(r) for r in args.runs], "n": args.n,
              "coverage": {r: float(by_margin[i, :, 0].sum() / by_margin[i, :, 1].sum()) for i, r in enumerate(ROWS)}}
    print("coverage, all truth points: " + ", ".join(f"{r} {c:.3f}" for r, c in result["coverage"].items()))
    spans = [f"[{a:g}, {b:g})" for a, b in zip(MARGINS, MARGINS[1:])]
    result["by_margin"] = table("margin inside the cell", spans, by_margin)
    result["by_face"] = table(f"within {NEAR_FACE:g} of a face along", names, by_face)
    if args.acceptance:
        result["by_acceptance"] = table("pooled acceptance", [f"[{a:g}, {min(b, 1):g}{']' if b > 1 else ')'}"
                                                              for a, b in zip(SHARES, SHARES[1:])], by_share)
    if scored:
        result["variants"] = {v: {k: float(np.mean([p[k] for p in ps])) for k in KEYS} for v, ps in scored.items()}
        print(f"\n{'variant':<12}" + "".join(f"{k:>18}" for k in KEYS))
        for v, row in result["variants"].items():
            print(f"{v:<12}" + "".join(f"{row[k]:>18.4f}" for k in KEYS))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
