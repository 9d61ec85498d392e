"""The planning evaluation (specs/evaluation.md, section 8) of trained runs on a dense file's states.

    python scripts/evaluate_planning.py --dense runs/reproduce/data/roller/dense.h5 \\
        --runs runs/reproduce/runs/roller-*-s? --out runs/reproduce/planning/planning-roller.json

A script, like resimulate.py, because it simulates and ndiv_train never imports Warp: the loop is
ndiv_train/evaluation/planning.py, the simulator ndiv_data's. Rows are named by each run's folder,
TASK-ROW-sSEED (else by its method; seeds pooled); `random` and `replay` are ranked by the F (and D)
of the --reference row's runs (ndiv), seed by seed. `ndiv-train report --planning FILE` tabulates it.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

from ndiv_data import outcomes
from ndiv_data.errors import NdivError
from ndiv_data.io.atomic import write_text_atomic

from ndiv_train.evaluation.planning import GOALS, SINGLE_STATE_GOALS  # noqa: E402
from ndiv_train.plan.propose import FLOOR, SEPARATION, WEIGHT  # noqa: E402
from ndiv_train.sample.trained_run import F_CURRENT  # noqa: E402

SHOWN = ("success@1", "success@k", "valid@1")


def row_name(run) -> str:
    """A run's row: ROW of a folder named TASK-ROW-sSEED (as reproduce.py names them: ndiv+codes stays
    apart from ndiv), else its method."""
    match = re.fullmatch(rf"{re.escape(run.info.task)}-(.+)-s\d+", run.run_dir.name)
    return match.group(1) if match else run.method


def simulators(truth, device: str = "cpu"):
    """(simulate(state, actions) -> next states, outcome_valid(state, actions, next states) -> bool):
    the truth's task with its file's physics, from one state (what evaluate_planning is passed)."""
    from ndiv_data.tasks import get_task

    task = get_task(truth.task, **truth.sim_params)

    def simulate(state, actions):
        return task.simulate(np.repeat(state[None], len(actions), axis=0).astype(np.float32),
                             np.asarray(actions, np.float32), device)

    def outcome_valid(state, actions, next_states):
        starts = np.repeat(state[None], len(actions), axis=0).astype(np.float32)
        return task.outcome_valid(starts, np.asarray(actions, np.float32), np.asarray(next_states, np.float32))

    return simulate, outcome_valid


def set_current(run, current: str) -> None:
    """F's current state from `current`; "fitted" refines its fit on the task's own drawing."""
    run.f_current = current
    if current == "fitted":
        run.drawing = outcomes.drawing(run.data_path)


def load(path, device: str, plain: bool):
    """The run at `path`; `plain`: its F's chain motion not averaged over the chain's symmetries."""
    from ndiv_train.sample import load_run

    run = load_run(path, device=device)
    if plain:
        run.f_symmetric = False
    return run


def forward_runs(paths, current: str, device: str = "cpu", plain: bool = False) -> dict:
    """{seed: run} of the runs whose F is to predict for the runs of their seed, F's current state set
    (`plain`: as in load)."""
    out = {}
    for path in paths or []:
        run = load(path, device, plain)
        set_current(run, current)
        out[run.config.seed] = run
    return out


def rank_with(run, f_runs: dict, current: str) -> None:
    """Have `run` predict with the F of its seed's run in f_runs, or (none given) its own F from `current`."""
    if not f_runs:
        set_current(run, current)
        return
    if run.config.seed not in f_runs:
        raise NdivError(f"no run of seed {run.config.seed} among the F runs to predict for {run.run_dir}")
    run.forward_from(f_runs[run.config.seed])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dense", type=Path, required=True, help="dense.h5: the test states and the goals")
    parser.add_argument("--runs", type=Path, nargs="+", required=True, help="run folders (any methods and seeds)")
    parser.add_argument("--sparse", type=Path, help="sparse file of the replay row (default: the runs' training file)")
    parser.add_argument("--reference", default="ndiv", help="the method whose F ranks random and replay")
    parser.add_argument("--out", type=Path, required=True, help="the JSON file to write")
    parser.add_argument("--goals", type=int, help="goals per state (default: 20, or 200 with one test state)")
    parser.add_argument("--budgets", default="10,100,1000,10000", help="candidate budgets M")
    parser.add_argument("--k", type=int, default=5, help="proposals per goal")
    parser.add_argument("--search-budgets", default="100,1000", help="budgets of the latent-search rows ('' for none)")
    parser.add_argument("--states", type=int, help="test states to use (default: all)")
    parser.add_argument("--weight", type=float, default=WEIGHT, help="weight of D's standardised score in the ranking")
    parser.add_argument("--separation", type=float, default=SEPARATION, help="least distance between proposals")
    parser.add_argument("--floor", type=float, default=FLOOR,
                        help="plausibility quantile below which candidates are not picked")
    parser.add_argument("--f-current", choices=F_CURRENT, default="read",
                        help="F's current state: read from the image, the test state's own (given), or a rope "
                             "fitted to its image on the task's own drawing (fitted)")
    parser.add_argument("--f-runs", type=Path, nargs="+",
                        help="runs whose F predicts for every row of their seed (default: each run's own F)")
    parser.add_argument("--f-mean", action="store_true",
                        help="every row ranked by the mean of all the --f-runs' predictions (an ensemble)")
    parser.add_argument("--f-plain", action="store_true",
                        help="F's chain motion as its net gives it for the push alone, not averaged over the "
                             "chain's symmetries (what runs trained with f_symmetry predict by default: "
                             "TrainedRun.f_symmetric)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu", help="torch and Warp device")
    args = parser.parse_args(argv)
    try:
        from ndiv_train.evaluation.planning import evaluate_planning
        from ndiv_train.evaluation.references import load_train
        from ndiv_train.evaluation.truth import load_truth
        from ndiv_train.sample.forward_mean import MeanForward

        truth = load_truth(args.dense, max_states=args.states)
        runs: dict = {}
        f_runs = forward_runs(args.f_runs, args.f_current, args.device, args.f_plain)
        if args.f_mean and not f_runs:
            raise NdivError("--f-mean averages the F of --f-runs: give them")
        mean = MeanForward(f_runs.values()) if args.f_mean else None
        for path in sorted(args.runs):
            run = load(path, args.device, args.f_plain)
            if mean is not None:
                run.forward_from(mean)
            else:
                rank_with(run, f_runs, args.f_current)
            runs.setdefault(row_name(run), []).append(run)
        if args.reference not in runs:
            raise NdivError(f"no {args.reference} run among --runs: random and replay are ranked by its F")
        sparse = args.sparse or runs[args.reference][0].data_path
        train = load_train(sparse, truth)
        simulate, outcome_valid = simulators(truth, args.device)
        budgets = tuple(int(b) for b in args.budgets.split(","))
        t0 = time.time()
        goals = args.goals or (SINGLE_STATE_GOALS if len(truth.states) == 1 else GOALS)
        result = evaluate_planning(truth, runs, runs[args.reference], train.actions, simulate, outcome_valid,
                                   goals=goals, budgets=budgets, k=args.k, seed=args.seed, separation=args.separation,
                                   search_budgets=tuple(int(b) for b in args.search_budgets.split(",") if b),
                                   weight=args.weight, floor=args.floor)
        result |= {"task": truth.task, "dense": str(args.dense), "sparse": str(sparse), "reference": args.reference,
                   "f_current": args.f_current, "f_runs": [str(p) for p in args.f_runs or []], "f_mean": args.f_mean,
                   "f_plain": args.f_plain,
                   "forward_models": {str(r.run_dir): r.forward_model for rs in runs.values() for r in rs},
                   "runs": {m: [str(r.run_dir) for r in rs] for m, rs in runs.items()}}
        write_text_atomic(args.out, json.dumps(result, indent=1, sort_keys=True))
        for name, seeds in result["rows"].items():
            cells = [f"M={m}: " + "/".join(f"{np.mean([s[m][key] for s in seeds]):.3f}" for key in SHOWN)
                     for m in seeds[0]]
            print(f"{name:8s} " + "  ".join(cells))
        print(f"wrote {args.out} ({time.time() - t0:.1f} s)")
    except NdivError as exc:
        print(f"evaluate_planning: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
