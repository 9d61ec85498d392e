"""What a run's own plausibility buys as a sample filter: G's draws at each held-out state, the lowest
scored dropped, scored like a table row and re-simulated, beside `train` and the unfiltered run.

    .venv/bin/python benchmarks/probe_filter.py --runs runs/rope-ndiv-s? --dense data/rope/dense.h5
        [--keep 0.95,0.9,0.8] [--scores d,stretch,both] [--n 4000] [--resim 1000]

At a state, G draws n / q candidates (one draw, shared by every row of the state); the row keeps the n
with the highest score, in the order drawn. The scores are plan/propose.py's, which never see the
hidden set: `d` is D's score, `stretch` minus G's latent stretch (log |dG/dz|), `both` their sum, each
standardised over the candidates. keep = 1 is the run's own row. Every row is scored by
evaluation/scoring.py (JSD, SW, validity, coverage) against the state's truth half, and its first
--resim actions re-simulated (outcome validity, scripts/resimulate.py's rule: in a cell and within the
outcome limits). `train` (the pooled training actions) goes through the same code. Three diagnostic
rows read the hidden set or the simulator, to show what a perfect filter would give: the first n
candidates inside a cell, the first n that are also outcome-valid when simulated from the state, and
the training actions that are outcome-valid from it. One more applies the task's outcome limits to F's
predicted outcome (`--f-current`; the keep-out disc from the true state): what a learned model of the
limits on top of F could reach at best, alone, followed by the `stretch` filter at keep 0.9, and without
the disc (the table edge and self-contact: the limits that need F's outcome alone). Mean over the test
states, then over runs. The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ndiv_data import outcomes  # noqa: E402
from ndiv_data.tasks import get_task  # noqa: E402
from ndiv_train.evaluation.references import load_train  # noqa: E402
from ndiv_train.evaluation.scoring import score_actions  # noqa: E402
from ndiv_train.evaluation.truth import load_truth  # noqa: E402
from ndiv_train.plan.propose import _standard, decode_candidates  # noqa: E402
from ndiv_train.sample import load_run  # noqa: E402
from ndiv_train.sample.outcome_check import auc, fit_check, likeliest  # noqa: E402

FAR_DISC = np.array([1e3, 1e3, 0.0], np.float32)  # a keep-out disc no outcome comes near
DIAGNOSTIC_POOL = 2  # candidates per kept sample for the diagnostic rows (rope keeps ~0.6 of them)
KEYS = ("jsd", "sw", "validity", "coverage", "outcome_validity")


def draw_scored(run, state, m: int, rng):
    """m candidates of G at the state (plan/propose.py: actions, F's outcomes, D's score, latent stretch)
    and {score name: (m,) score}, higher = more plausible."""
    c = decode_candidates(run, state.state, state.image, run.draw_latents(1, m, rng)[0], rng)
    scores = {"stretch": -_standard(c.stretch)}
    if c.plausibility is not None:
        scores["d"], scores["both"] = _standard(c.plausibility), c.score()
    return c, scores


def simulated(task, state, truth, actions: np.ndarray) -> dict:
    """outcomes.simulate_checked of (normalised) actions from the test state: cell_valid, valid (n,)."""
    return outcomes.simulate_checked(task, state.region, state.state, truth.denormalize(actions))


def limits_on_f(task, state, truth, actions: np.ndarray, predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n,) whether F's predicted outcome of each (normalised) action passes the task's outcome limits, the
    keep-out disc taken from the true state (what a learned model of the limits on top of F could reach),
    and (n,) the same with the disc moved off the table (the limits that need F's outcome alone)."""
    starts = np.repeat(state.state[None], len(actions), axis=0).astype(np.float32)
    check = lambda: task.outcome_valid(starts, truth.denormalize(actions), predicted, simulated=False)  # noqa: E731
    with_disc = check()
    task.keepout = lambda row: FAR_DISC  # an instance attribute over the task's method, removed below
    try:
        return with_disc, check()
    finally:
        del task.keepout


def keep_top(index: np.ndarray, score: np.ndarray, n: int) -> np.ndarray:
    """The n candidates of `index` with the highest score, in the order drawn."""
    return index[likeliest(score[index], n)]


def probe_run(run_dir: Path, truth, train, task, keeps, names, n: int, resim: int, f_current: str,
              check_seed: int | None) -> dict:
    """{row: mean scores over the test states} for one run, `train` included."""
    run = load_run(run_dir)
    run.f_current, run.drawing = f_current, outcomes.drawing(run.data_path) if f_current == "fitted" else None
    check = None
    if check_seed is not None:
        run.drawing = outcomes.drawing(run.data_path)
        t0 = time.perf_counter()
        check = fit_check(run, seed=check_seed)
        print(f"  {run_dir.name}: outcome check fitted in {time.perf_counter() - t0:.0f} s, c {check.c:.3f}, "
              f"validation AUC {check.validation_auc:.3f}", file=sys.stderr)
    per_row: dict[str, list[dict]] = {}
    for s, state in enumerate(truth.states):
        rng = np.random.default_rng(1000 + s)
        m = max(int(np.ceil(n / min(keeps))), DIAGNOSTIC_POOL * n)
        cands, scores = draw_scored(run, state, m, rng)
        actions = cands.normalized.astype(np.float64)
        checked = simulated(task, state, truth, actions)  # every candidate simulated once
        allowed = checked["valid"]
        replay = train.for_state(state.row)[0]
        replay_allowed = simulated(task, state, truth, replay)["valid"]
        # a row is candidate indices, or (actions, whether each is allowed) for the training actions
        rows = {"train": (replay, replay_allowed), "run": np.arange(n)}
        # diagnostics that read the hidden set and the simulator: what perfect filters would give
        in_cell = np.flatnonzero(checked["cell_valid"])
        by_f, by_f_no_disc = (np.flatnonzero(ok) for ok in limits_on_f(task, state, truth, actions, cands.predicted))
        for row, kept in (("in a cell only (hidden set)", in_cell),
                          ("outcome-valid only (simulator)", np.flatnonzero(allowed)),
                          ("limits on F's outcome (the rule)", by_f),
                          ("limits on F's outcome, no disc", by_f_no_disc)):
            if len(kept) >= n:
                rows[row] = kept[:n]
        pool_f = by_f[:int(np.ceil(n / 0.9))]
        if len(pool_f) >= n / 0.9:  # F's limits, then the tenth with the largest latent stretch dropped
            rows["F's limits, then stretch keep 0.9"] = keep_top(pool_f, scores["stretch"], n)
        if check is not None:
            p = check.probability(state.image, cands.predicted)
            per_row.setdefault("check AUC against the simulator", []).append(
                {k: float(auc(p[allowed], p[~allowed])) if 0 < allowed.sum() < len(allowed) else float("nan")
                 for k in KEYS})
            for q in keeps:
                rows[f"learned check keep {q:g}"] = keep_top(np.arange(int(np.ceil(n / q))), p, n)
            pool_c = keep_top(np.arange(int(np.ceil(n / 0.9 / 0.9))), p, int(np.ceil(n / 0.9)))
            rows["learned check keep 0.9, then stretch keep 0.9"] = keep_top(pool_c, scores["stretch"], n)
        rows["train, outcome-valid only (simulator)"] = (replay[replay_allowed], replay_allowed[replay_allowed])
        for name in names:
            if name not in scores:
                continue
            for q in keeps:
                rows[f"{name} keep {q:g}"] = keep_top(np.arange(int(np.ceil(n / q))), scores[name], n)
        for row, kept in rows.items():
            a, ok = kept if isinstance(kept, tuple) else (actions[kept], allowed[kept])
            out = score_actions(a, state, truth)
            out["outcome_validity"] = float(ok[:resim].mean())
            per_row.setdefault(row, []).append({k: float(out[k]) for k in KEYS})
        print(f"  {run_dir.name} state {s}: " + ", ".join(f"{r} {per_row[r][-1]['validity']:.3f}" for r in rows),
              file=sys.stderr)
    return {row: {k: float(np.mean([p[k] for p in ps])) for k in KEYS} for row, ps in per_row.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, nargs="+", required=True)
    parser.add_argument("--dense", type=Path, required=True)
    parser.add_argument("--keep", default="0.95,0.9,0.8", help="fractions of the candidates kept")
    parser.add_argument("--scores", default="d,stretch,both")
    parser.add_argument("--n", type=int, default=4000, help="samples kept per state and row")
    parser.add_argument("--resim", type=int, default=1000, help="of them re-simulated")
    parser.add_argument("--states", type=int, help="test states to use (default: all)")
    parser.add_argument("--f-current", default="read", choices=("read", "fitted", "given"),
                        help="F's current state, as `ndiv-train evaluate --f-current` (rope: fitted)")
    parser.add_argument("--check-seed", type=int, help="fit the learned outcome check (sample/outcome_check.py) "
                        "with this seed and add its rows")
    args = parser.parse_args()
    keeps = [float(q) for q in args.keep.split(",")]
    names = args.scores.split(",")
    truth = load_truth(args.dense, n=args.n, max_states=args.states)
    task = get_task(truth.task, **truth.sim_params)
    results = {}
    for run_dir in args.runs:
        train = load_train(load_run(run_dir).data_path, truth)
        results[run_dir.name] = probe_run(run_dir, truth, train, task, keeps, names, args.n, args.resim,
                                          args.f_current, args.check_seed)
    rows = list(next(iter(results.values())))
    mean = {row: {k: float(np.mean([r[row][k] for r in results.values()])) for k in KEYS} for row in rows}
    print(f"{'row':<40}" + "".join(f"{k:>18}" for k in KEYS))
    for row in rows:
        print(f"{row:<40}" + "".join(f"{mean[row][k]:>18.4f}" for k in KEYS))
    print(json.dumps({"dense": str(args.dense), "n": args.n, "resim": args.resim, "mean": mean, "runs": results}))


if __name__ == "__main__":
    main()
