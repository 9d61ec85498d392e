"""Can the state-specific part of the valid set be learned on top of a state-blind generator?

    .venv/bin/python benchmarks/probe_outcome_ratio.py RUN DENSE [--steps 3000] [--encoder ae|f_enc]

On rope and roller the cells are shared by every state and only the outcome limits depend on it, so
p(a | s) = p_pool(a) r(s, a) with r(s, a) proportional to [a passes s's outcome limits]. This probe
fits r as a classifier of matched pairs (a training state's feature, one of its own actions) against
(the same feature, any training action): for balanced classes the logit is log r. It then draws
20,000 actions from RUN's (blind) generator at each held-out state of DENSE, keeps 4,000 by
importance resampling with weights r, and scores them against the truth as `ndiv-train evaluate`
does, and 1,000 of them through the simulator (outcome validity), beside the first 4,000 draws
unweighted. It also prints, per state, the AUC of log r between the state's true valid actions and
the pooled training actions. That AUC is at most 0.5 + (1 - p) / 2 for a perfect r, p being the
share of the pooled actions that pass the state's limits (`train`'s outcome validity), since the
pooled actions that pass score as the valid ones do.

Imports Warp through the simulator (a benchmark, like scripts/resimulate.py); one thread, seed 0.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ndiv_data.tasks import get_task  # noqa: E402
from ndiv_train.evaluation.method_rows import RunSampler  # noqa: E402
from ndiv_train.evaluation.scoring import score_actions  # noqa: E402
from ndiv_train.evaluation.truth import load_truth  # noqa: E402
from ndiv_train.models.generator import mlp  # noqa: E402
from ndiv_train.sample import load_run  # noqa: E402
from ndiv_train.train.data import TrainingData  # noqa: E402

KEYS = ("jsd", "sw", "validity", "coverage", "outcome_validity")


def fit_ratio(features: torch.Tensor, actions: torch.Tensor, owner: torch.Tensor, steps: int) -> nn.Module:
    """log r(s, a): logistic regression of (feature of a row's state, its action) against (the same
    feature, a uniformly drawn training action), 512 of each per step."""
    net = mlp([features.shape[1] + actions.shape[1], 128, 128, 1])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    gen = torch.Generator().manual_seed(0)
    for _ in range(steps):
        i, j = (torch.randint(0, len(actions), (512,), generator=gen) for _ in range(2))
        pos = net(torch.cat([features[owner[i]], actions[i]], 1))
        neg = net(torch.cat([features[owner[i]], actions[j]], 1))
        loss = nn.functional.softplus(-pos).mean() + nn.functional.softplus(neg).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    print(f"ratio classifier: final loss {float(loss):.3f} (chance 1.386)")
    return net


def outcome_validity(task, truth, state, actions: np.ndarray) -> float:
    starts = np.repeat(state.state[None], len(actions), 0).astype(np.float32)
    physical = truth.denormalize(actions).astype(np.float32)
    rest = task.simulate(starts, physical, "cpu")
    return float((task.outcome_valid(starts, physical, rest) & (state.region.component(physical) >= 0)).mean())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("dense", type=Path)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--encoder", default="ae", help="ae: G's feature; f_enc: F's own encoder's, where the run has one")
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    torch.set_num_threads(1)
    run = load_run(args.run)
    data = TrainingData(run.data_path)
    with torch.no_grad():
        feats = run.features(data.states_state.numpy(), data.states_image.numpy(), encoder=args.encoder).float()
    net = fit_ratio(feats, data.action.float(), data.state_index, args.steps)
    truth = load_truth(args.dense, n=4000)
    task = get_task(truth.task, **truth.sim_params)
    sampler, rng = RunSampler(run), np.random.default_rng(0)
    rows, aucs = {"unweighted": [], "resampled by r": []}, []
    for state in truth.states:
        pool = sampler.sample(state, 20_000, rng)
        with torch.no_grad():
            f = run.features(state.state[None], state.image[None], encoder=args.encoder).float()

            def log_r(a):
                return net(torch.cat([f.expand(len(a), -1), torch.as_tensor(a, dtype=torch.float32)], 1)).reshape(-1).numpy()

            valid, pooled = log_r(state.actions[:2000]), log_r(data.action.numpy())
            aucs.append(float((valid[:, None] > pooled[None, :]).mean() + 0.5 * (valid[:, None] == pooled[None, :]).mean()))
            weights = np.exp(np.clip((lp := log_r(pool)) - lp.max(), -30, 0))
        pick = rng.choice(len(pool), 4000, replace=False, p=weights / weights.sum())
        for name, actions in (("unweighted", pool[:4000]), ("resampled by r", pool[pick])):
            scores = score_actions(actions, state, truth)
            scores["outcome_validity"] = outcome_validity(task, truth, state, actions[:1000])
            rows[name].append(scores)
    print(f"AUC of log r, true valid actions against the pooled training actions: {np.round(aucs, 3).tolist()}, "
          f"mean {np.mean(aucs):.3f}")
    print(f"{'row':<16}" + "".join(f"{k:>18}" for k in KEYS))
    for name, scores in rows.items():
        print(f"{name:<16}" + "".join(f"{np.mean([s[k] for s in scores]):>18.4f}" for k in KEYS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
