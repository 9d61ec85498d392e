"""Re-simulation (specs/evaluation.md, section 3): run sampled actions through the real simulator.

    python scripts/resimulate.py runs/ball-ndiv-s0/eval.json [...] [--max-actions 1000]

This is a script, not part of ndiv_train, because the simulators import Warp and ndiv_train never
does. It reads an eval.json and its samples file, simulates each row's saved actions from each test
state (all rows of a state in one batched call), and adds `resim_error`, `outcome_validity` and the
`resim_*` next-state distances to the rows of that eval.json (re-running replaces them).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ndiv_data import outcomes
from ndiv_data.errors import NdivError
from ndiv_train.evaluation import scoring
from ndiv_train.evaluation.forward_error import forward_scores
from ndiv_train.evaluation.evaluate import read_eval, samples_path
from ndiv_train.evaluation.truth import load_truth


def _task(name: str, sim_params: dict):
    from ndiv_data.tasks import get_task

    try:
        return get_task(name, **sim_params)  # the dense file's physics, whatever the defaults are now
    except TypeError:
        return get_task(name)


def _rows_at(samples, row: int) -> list[str]:
    suffix = f"/{row}/actions"
    return sorted(k[: -len(suffix)] for k in samples.files if k.endswith(suffix) and not k.startswith("truth/"))


def resimulate_eval(path, max_actions: int = 1000, device: str = "cpu") -> dict:
    """Add the re-simulation scores to one eval.json (in place); return the updated rows."""
    ev = read_eval(path)
    truth = load_truth(ev["dense"], n=ev["n"], max_states=ev["num_states"])
    task = _task(truth.task, truth.sim_params)
    samples = np.load(samples_path(ev["_path"]))
    for k, state in enumerate(truth.states):
        names = _rows_at(samples, state.row)
        actions = [samples[f"{name}/{state.row}/actions"][:max_actions] for name in names]
        checked = outcomes.simulate_checked(task, state.region, state.state, np.concatenate(actions), device)
        simulated, allowed = checked["next_states"], checked["valid"]
        offsets = np.cumsum([0] + [len(a) for a in actions])
        for name, lo, hi in zip(names, offsets[:-1], offsets[1:]):
            scores = scoring.score_next(simulated[lo:hi], state, prefix="resim_")
            scores["outcome_validity"] = float(allowed[lo:hi].mean())
            predicted_key = f"{name}/{state.row}/next"
            predicted = None
            if predicted_key in samples.files and name != "oracle" and name != "train":
                predicted = samples[predicted_key][: hi - lo]
                gap = state.frame.standardise(predicted) - state.frame.standardise(simulated[lo:hi])
                scores["resim_error"] = float(np.linalg.norm(gap, axis=1).mean())
            scores |= forward_scores(truth.info.state_layout, state.state, simulated[lo:hi], predicted)
            ev["per_state"][name][k].update(scores)
    for name, per_state in ev["per_state"].items():
        ev["rows"][name] = scoring.mean_over_states(per_state)
    ev["resimulated"] = {"max_actions": int(max_actions), "device": device}
    out = Path(ev.pop("_path"))
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(ev, indent=1, sort_keys=True))
    tmp.replace(out)
    return ev["rows"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("evals", nargs="+", type=Path, help="eval.json files (or run folders holding one)")
    parser.add_argument("--max-actions", type=int, default=1000, help="actions per row and state to simulate")
    parser.add_argument("--device", default="cpu", help="Warp device: cpu or cuda")
    args = parser.parse_args(argv)
    try:
        for path in args.evals:
            rows = resimulate_eval(path, args.max_actions, args.device)
            shown = {r: round(v["outcome_validity"], 4) for r, v in rows.items() if v.get("outcome_validity") is not None}
            print(f"{path}: outcome validity {shown}")
    except NdivError as exc:
        print(f"resimulate: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
