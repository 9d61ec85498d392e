"""How well the outcome check (ndiv_train/sample/outcome_check.py) ranks G's candidates at held-out
states, against the task's outcome rule applied to F's predicted outcome (a diagnostic: the rule is
hidden from every learner), fitted three ways on the same pairs of the training states:

    .venv/bin/python benchmarks/probe_check.py --run runs/roller-ndiv-s0 --dense data/roller/dense.h5 \\
        --mode pu|supervised|nnpu [--steps 300] [--prior 0.9] [--f-current fitted]

- pu: the check as the `+check` row fits it (labelled = each training action at its own state,
  unlabelled = the pooled actions replayed there);
- supervised: the same net on the replays alone, labelled by the rule's verdict on F's outcome (what the
  drawn pair can carry when the labels are clean);
- nnpu: non-negative PU (Kiryo et al. 2017) on the pu pairs, with the share of valid replays `--prior`.
2,000 candidates a state; the last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ndiv_data import outcomes  # noqa: E402
from ndiv_data.tasks import get_task  # noqa: E402
from ndiv_train.evaluation.truth import load_truth  # noqa: E402
from ndiv_train.sample import load_run  # noqa: E402
from ndiv_train.sample import outcome_check as oc  # noqa: E402


def rule_on_f(task, truth, state, normalized, predicted) -> np.ndarray:
    """(m,) whether F's outcomes pass the task's outcome limits (the keep-out disc from the true state)."""
    starts = np.repeat(np.asarray(state, np.float32)[None], len(predicted), 0)
    return task.outcome_valid(starts, truth.denormalize(normalized.astype(np.float64)), predicted, simulated=False)


def supervised_pairs(run, task, truth, rng) -> tuple[dict, float]:
    """oc.training_pairs' replays split by the rule's verdict on F's outcome, and the share that pass."""
    images, predicted, states, actions = oc.training_pairs(run, oc.REPLAYS, rng)["unlabelled"]
    ok = torch.as_tensor(task.outcome_valid(states, truth.denormalize(actions.astype(np.float64)), predicted,
                                            simulated=False))
    x = oc.to_pairs(images, predicted, run.drawing)
    return {"labelled": x[ok], "unlabelled": x[~ok]}, float(ok.float().mean())


def fit_nnpu(pairs: dict, prior: float, steps: int, seed: int = 0) -> oc.CheckNet:
    """Non-negative PU risk with the logistic loss, half of each batch labelled, half unlabelled."""
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    labelled, unlabelled = pairs["labelled"], pairs["unlabelled"]
    net = oc.CheckNet()
    opt = torch.optim.Adam(net.parameters(), lr=oc.LR)
    for _ in range(steps):
        k = int(rng.integers(0, 8))
        zp = net(oc.symmetry(labelled[torch.as_tensor(rng.integers(0, len(labelled), oc.BATCH // 2))], k))
        zu = net(oc.symmetry(unlabelled[torch.as_tensor(rng.integers(0, len(unlabelled), oc.BATCH // 2))], k))
        negative = F.softplus(zu).mean() - prior * F.softplus(zp).mean()
        loss = -negative if negative.item() < 0 else prior * F.softplus(-zp).mean() + negative
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return net.eval()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--dense", type=Path, required=True)
    parser.add_argument("--mode", choices=("pu", "supervised", "nnpu"), default="pu")
    parser.add_argument("--steps", type=int, default=oc.STEPS)
    parser.add_argument("--prior", type=float, default=0.9, help="nnpu: the share of valid replays")
    parser.add_argument("--f-current", default="read", choices=("read", "fitted", "given"))
    args = parser.parse_args()
    run = load_run(args.run)
    run.f_current, run.drawing = args.f_current, outcomes.drawing(run.data_path)
    truth = load_truth(args.dense, n=2000)
    task = get_task(truth.task, **truth.sim_params)
    rng = np.random.default_rng(0)
    extra = {}
    if args.mode == "supervised":
        pairs, extra["valid_share"] = supervised_pairs(run, task, truth, rng)
        net = oc.fit_pairs(pairs, steps=args.steps)[0]
    else:
        data = oc.training_pairs(run, oc.REPLAYS, rng)
        pairs = {k: oc.to_pairs(im, p, run.drawing) for k, (im, p, _, _) in data.items()}
        net = oc.fit_pairs(pairs, steps=args.steps)[0] if args.mode == "pu" else fit_nnpu(pairs, args.prior, args.steps)
    aucs = []
    for s, st in enumerate(truth.states):
        a = run.sample_actions(st.state[None], st.image[None], 2000, rng=np.random.default_rng(s))
        predicted = run.predict_next_state(st.state[None], st.image[None], a)[0].astype(np.float64)
        ok = rule_on_f(task, truth, st.state, a[0], predicted)
        score = oc.ratios(net, oc.to_pairs(np.repeat(st.image[None], len(predicted), 0), predicted, run.drawing), 1.0)
        aucs.append(oc.auc(score[ok], score[~ok]))
    print(json.dumps({"run": str(args.run), "mode": args.mode, "steps": args.steps, **extra,
                      "auc_against_the_rule": float(np.mean(aucs))}))


if __name__ == "__main__":
    main()
