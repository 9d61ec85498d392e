"""What the image costs F: its error on held-out states when it reads the current state off the image
and when it is given the state (TrainedRun.f_current), for one run's samples re-simulated.

    .venv/bin/python benchmarks/probe_f_current.py --dense data/rope/dense.h5 --samples runs/rope-ndiv-s0 \
        --f-runs runs/rope-ndiv-s0 runs/rope-f-s0

G of --samples draws --n actions at each test state (seed: the state's index); the task's simulator
gives their true next states; each run of --f-runs predicts them through its F, reading the image and
given the state (a run whose F maps the feature straight to the next state: reading only), and for a
chain (rope) reading the image with its read-out fitted to it and refined on the task's drawing
(f_current = fitted). Errors are evaluation/forward_error.py's, the code of Table 1's forward-model
columns (mean particle or centre distance, cm; heading, degrees), beside `no-move` (the next state is the
current one). `--symmetric` adds each chain F averaged over the chain's symmetries (TrainedRun.f_symmetric;
every other row is F's net on the push alone), `--mean` the mean of the --f-runs' predictions (an
ensemble, sample/forward_mean.py). The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ndiv_train.evaluation.forward_error import physical_error  # noqa: E402
from ndiv_train.evaluation.truth import load_truth  # noqa: E402
from ndiv_data import outcomes  # noqa: E402
from ndiv_train.sample import chain_refine, load_run  # noqa: E402
from ndiv_train.sample.forward_mean import MeanForward  # noqa: E402
from scripts.evaluate_planning import simulators  # noqa: E402


def slide(state: np.ndarray, chain: tuple[int, int], arc: float) -> np.ndarray:
    """The state with its chain slid `arc` m along itself (sample/chain_refine.py's slide)."""
    a, b = chain
    out = state.copy()
    out[a:b] = chain_refine.slide(state[a:b].reshape(-1, 2), arc).ravel()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dense", type=Path, required=True)
    parser.add_argument("--samples", type=Path, required=True, help="the run whose G draws the actions")
    parser.add_argument("--f-runs", type=Path, nargs="+", required=True, help="the runs whose F predict")
    parser.add_argument("--n", type=int, default=1000, help="actions per test state")
    parser.add_argument("--states", type=int, help="test states to use (default: all)")
    parser.add_argument("--slide", type=float, nargs="*", default=[],
                        help="cm: also F given the chain slid this far along itself (how F's error grows "
                             "with a read-out's error along the rope, the fit's largest part)")
    parser.add_argument("--symmetric", action="store_true",
                        help="also each chain F's motion averaged over the chain's symmetries (TrainedRun.f_symmetric)")
    parser.add_argument("--mean", action="store_true",
                        help="also the mean of the --f-runs' predictions (sample/forward_mean.py), given and fitted")
    args = parser.parse_args()
    truth = load_truth(args.dense, max_states=args.states)
    layout = truth.info.state_layout
    simulate, _ = simulators(truth)
    sampler = load_run(args.samples)
    predictors = {}  # name: (run, its f_current, how far the given chain is slid, cm, f_symmetric)
    loaded = [load_run(path) for path in args.f_runs]
    for path, run in zip(args.f_runs, loaded):
        predictors[f"{path} read"] = (run, "read", 0.0, False)
        if run.config.dynamics != "direct":
            predictors[f"{path} given"] = (run, "given", 0.0, False)
            if run.nets["dyn"].geometry.chain is not None:
                run.drawing = outcomes.drawing(run.data_path)  # "fitted": refined on the task's drawing
                predictors[f"{path} fitted"] = (run, "fitted", 0.0, False)
                predictors |= {f"{path} given, slid {cm:g} cm": (run, "given", cm, False) for cm in args.slide}
                if args.symmetric:
                    predictors |= {f"{path} {current}, symmetric": (run, current, 0.0, True)
                                   for current in ("given", "fitted")}
    if args.mean:
        mean = MeanForward(loaded)  # the same runs: their fits are shared
        currents = ("given", "fitted") if mean.runs[0].nets["dyn"].geometry.chain is not None else ("given",)
        predictors |= {f"mean of the F runs, {current}": (mean, current, 0.0, False) for current in currents}
    for run, current, *_ in predictors.values():  # every test state fitted at once (the run keeps the fits)
        if current == "fitted" and not isinstance(run, MeanForward):  # the mean's runs are among them
            run.fitted_states(np.stack([state.image for state in truth.states]))
    errors: dict = {name: [] for name in [*predictors, "no-move"]}
    for s, state in enumerate(truth.states):
        actions = sampler.sample_actions(state.state[None], state.image[None], args.n, rng=s)
        actual = np.asarray(simulate(state.state, sampler.denormalize(actions[0])), np.float64)
        for name, (run, current, cm, symmetric) in predictors.items():
            here = slide(state.state, run.nets["dyn"].geometry.chain, 0.01 * cm) if cm else state.state
            run.f_current = current
            run.f_symmetric = symmetric
            errors[name].append(physical_error(layout, run.predict_next_state(here[None], state.image[None],
                                                                              actions)[0], actual))
        errors["no-move"].append(physical_error(layout, np.repeat(state.state[None], len(actual), 0), actual))
    table = {name: {k: float(np.mean([e[k] for e in per])) for k in per[0] if per[0][k] is not None}
             for name, per in errors.items()}
    base = table["no-move"]
    for name, row in table.items():
        cells = "  ".join(f"{k} {v:.3f} ({v / base[k]:.1%} of no-move)" for k, v in row.items())
        print(f"{name:40s} {cells}")
    print(json.dumps({"dense": str(args.dense), "samples": str(args.samples), "n": args.n,
                      "states": len(truth.states), "errors": table}))


if __name__ == "__main__":
    main()
