"""How the picking rule of the k proposals (plan/propose.py, pick) trades success against validity:
success@1, success@k, every-one-valid@k and the proposals' spread, for each separation and plausibility
floor asked for, on the same goals and the same candidates (drawn once per state, and with --search one
latent search per goal), every pick simulated.

    .venv/bin/python benchmarks/probe_pick.py --runs runs/ball-ndiv-s? --dense data/ball/dense.h5 --seed 1

The goals are drawn as the planning evaluation draws them (scripts/evaluate_planning.py), from --seed:
choose a rule on seed 1 and report the evaluation's own goals (seed 0) with it. The last line is one JSON
object.
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ndiv_train.evaluation.planning import GOALS, SINGLE_STATE_GOALS, draw_goals, score_proposals  # noqa: E402
from ndiv_train.evaluation.truth import load_truth  # noqa: E402
from ndiv_train.plan import Goal, draw_candidates, goal_distance, pick, search_candidates  # noqa: E402
from ndiv_train.sample import load_run  # noqa: E402
from ndiv_train.sample.trained_run import F_CURRENT  # noqa: E402
from scripts.evaluate_planning import forward_runs, rank_with, simulators  # noqa: E402


def spread(normalized: np.ndarray) -> float:
    """Mean pairwise distance of the picks (normalised action box)."""
    d = np.linalg.norm(normalized[:, None] - normalized[None], axis=-1)
    return float(d[np.triu_indices(len(normalized), 1)].mean()) if len(normalized) > 1 else 0.0


def score_variants(truth, state, layout, goals, pools, variants, k, simulate, outcome_valid) -> dict:
    """{variant: scores} where pools[g] are goal g's candidates (one shared draw or a search per goal)."""
    picks = {v: [pick(goal_distance(layout, truth.task, goal, pools[g].predicted)["ratio"], pools[g].normalized, k,
                      v[0], pools[g].score(), floor=v[1]) for g, goal in enumerate(goals)] for v in variants}
    out = {}
    for v, per_goal in picks.items():
        out[v] = score_proposals(truth, state, goals, layout, [pools[g].normalized[idx] for g, idx in
                                                               enumerate(per_goal)], simulate, outcome_valid)
        out[v]["spread"] = float(np.mean([spread(pools[g].normalized[idx]) for g, idx in enumerate(per_goal)]))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, nargs="+", required=True)
    parser.add_argument("--dense", type=Path, required=True)
    parser.add_argument("--m", type=int, default=1000, help="candidates per state (and per search)")
    parser.add_argument("--k", type=int, default=5)
    parser.add_argument("--goals", type=int, help="goals per state (default: the evaluation's)")
    parser.add_argument("--states", type=int, help="test states to use (default: all)")
    parser.add_argument("--separations", default="0.1,0.05,0.02")
    parser.add_argument("--floors", default="0,0.25,0.5")
    parser.add_argument("--search", action="store_true", help="also the latent search's candidates")
    parser.add_argument("--seed", type=int, default=1, help="the goals' seed (the evaluation's is 0)")
    parser.add_argument("--f-current", choices=F_CURRENT, default="read",
                        help="F's current state: read (the image), given or fitted")
    parser.add_argument("--f-runs", type=Path, nargs="+", help="runs whose F ranks the runs of their seed")
    args = parser.parse_args()
    truth = load_truth(args.dense, max_states=args.states)
    layout = truth.info.state_layout
    simulate, outcome_valid = simulators(truth)
    goals_n = args.goals or (SINGLE_STATE_GOALS if len(truth.states) == 1 else GOALS)
    variants = list(itertools.product([float(x) for x in args.separations.split(",")],
                                      [float(x) for x in args.floors.split(",")]))
    sources = ["drawn"] + (["search"] if args.search else [])
    table = {(src, v): [] for src in sources for v in variants}  # per run, per state: scores
    t0 = time.time()
    f_runs = forward_runs(args.f_runs, args.f_current)
    for path in sorted(args.runs):
        run = load_run(path)
        rank_with(run, f_runs, args.f_current)
        per_run = {key: [] for key in table}
        for s, state in enumerate(truth.states):
            rng = np.random.default_rng([args.seed, s])
            goals = [Goal(state.next_states[r]) for r in draw_goals(truth, state, outcome_valid, goals_n, rng)]
            drawn = draw_candidates(run, state.state, state.image, args.m, rng=[args.seed, s, 3])
            pools = {"drawn": [drawn] * len(goals)}
            if args.search:
                srng = np.random.default_rng([args.seed, s, 4])
                pools["search"] = [search_candidates(run, state.state, state.image, g, args.m, srng) for g in goals]
            for src in sources:
                for v, sc in score_variants(truth, state, layout, goals, pools[src], variants, args.k, simulate,
                                            outcome_valid).items():
                    per_run[src, v].append(sc)
        for key, states in per_run.items():
            table[key].append({m: float(np.mean([st[m] for st in states])) for m in states[0]})
        print(f"{path}: {time.time() - t0:.0f} s", flush=True)
    print(f"{'source':7s} {'sep':>5s} {'floor':>5s}  success@1  success@k  all_valid@k  valid@1  spread")
    rows = []
    for (src, (sep, floor)), per in table.items():
        mean = {m: float(np.mean([r[m] for r in per])) for m in per[0]}
        sd = {m: float(np.std([r[m] for r in per])) for m in per[0]}
        rows.append({"source": src, "separation": sep, "floor": floor, "mean": mean, "sd": sd,
                     "runs": per})
        print(f"{src:7s} {sep:5.2f} {floor:5.2f}  {mean['success@1']:9.3f}  {mean['success@k']:9.3f}  "
              f"{mean['all_valid@k']:11.3f}  {mean['valid@1']:7.3f}  {mean['spread']:6.3f}")
    print(json.dumps({"dense": str(args.dense), "runs": [str(r) for r in args.runs], "m": args.m, "k": args.k,
                      "f_current": args.f_current, "f_runs": [str(r) for r in args.f_runs or []],
                      "seed": args.seed, "goals_per_state": goals_n, "rows": rows}))


if __name__ == "__main__":
    main()
