"""The learned outcome check (sample/outcome_check.py): it learns a rule it is never told, from labelled
positives and unlabelled rows alone, and its calibration gives p(valid) = 1 and 0 at the two sides."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from ndiv_train.sample import outcome_check as oc


def test_auc_counts_pairs_and_halves_ties():
    rng = np.random.default_rng(0)
    pos, neg = rng.integers(0, 5, 40).astype(float), rng.integers(0, 5, 30).astype(float)
    brute = np.mean([(p > q) + 0.5 * (p == q) for p in pos for q in neg])
    assert oc.auc(pos, neg) == pytest.approx(brute, abs=1e-12)


def test_the_eight_symmetries_are_distinct_and_keep_the_pixels():
    x = torch.arange(2 * 6 * 5 * 5, dtype=torch.float32).reshape(2, 6, 5, 5)
    images = [oc.symmetry(x, k) for k in range(8)]
    assert len({tuple(im.flatten().tolist()) for im in images}) == 8
    for im in images:
        assert torch.equal(im.flatten(1).sort(1).values, x.flatten(1).sort(1).values)


def scenes(n: int, rng, size: int = 16):
    """n pairs: a state image with a grey square (a 'disc') at a random place, and the drawing of an
    'outcome', a white 3 x 3 square; valid = the two apart. (B, 6, H, W) tensor and (B,) bool."""
    images = np.full((n, size, size, 3), 40, np.uint8)
    drawn = np.full((n, size, size, 3), 40, np.uint8)
    valid = np.zeros(n, bool)
    for i in range(n):
        x, y = rng.integers(0, size - 6, 2)
        images[i, y:y + 6, x:x + 6] = 120
        u, v = rng.integers(0, size - 2, 2)
        drawn[i, v:v + 3, u:u + 3] = 255
        valid[i] = not (x - 2 <= u < x + 6 and y - 2 <= v < y + 6)
    return oc.pairs_to_tensor(images, drawn), valid


def test_a_check_fitted_positive_unlabelled_learns_the_hidden_rule():
    rng = np.random.default_rng(1)
    x, valid = scenes(6000, rng)
    labelled = x[:3000][torch.as_tensor(valid[:3000])][:600]  # positives only, as the training rows are
    pairs = {"labelled": labelled[:500], "val": labelled[500:], "unlabelled": x[3000:5500],
             "unlabelled_val": x[5500:]}
    net, scale, c, _ = oc.fit_pairs(pairs, seed=0, steps=800, width=8)
    test, truth = scenes(1000, np.random.default_rng(2))
    p = np.clip(oc.ratios(net, test, scale) / c, 0, 1)
    assert 0.2 < 1 - truth.mean() < 0.4  # the two overlap for about a third of the rows
    assert oc.auc(p[truth], p[~truth]) > 0.9
    assert p[truth].mean() > 0.7 and p[~truth].mean() < 0.3


ROLLER_FIT = {"method": "ndiv", "hidden": 32, "feature_dim": 8, "latent_dim": 3, "ae_batch": 8,
              "samples_per_state": 8, "ae_steps": 5, "steps": 10}


@pytest.fixture(scope="module")
def roller_run(roller, tmp_path_factory):
    from ndiv_train.train.fit import fit
    from ndiv_train.train.runs import plan_run

    out = tmp_path_factory.mktemp("check") / "run"
    fit(plan_run(roller / "sparse.h5", out, False, ROLLER_FIT, preset="none"), progress=False)
    return out


def test_the_check_row_keeps_the_likeliest_valid_of_gs_draws_in_order(roller, roller_run):
    from ndiv_data import outcomes
    from ndiv_train.evaluation.method_rows import CheckSampler, RunSampler
    from ndiv_train.evaluation.truth import load_truth
    from ndiv_train.sample import load_run

    run = load_run(roller_run)
    run.drawing = outcomes.drawing(run.data_path)
    check = oc.fit_check(run, seed=0, steps=30)
    pairs = oc.training_pairs(run, oc.REPLAYS, np.random.default_rng(0))
    assert len(pairs["unlabelled"][1]) == oc.REPLAYS * len(pairs["labelled"][1])
    state = load_truth(roller / "dense.h5", n=40).states[0]
    kept = CheckSampler(run, check).sample(state, 40, np.random.default_rng(7))
    drawn = RunSampler(run).sample(state, int(np.ceil(40 / oc.KEEP)), np.random.default_rng(7))
    p = check.probability(state.image, RunSampler(run).predict(state, drawn))
    order = np.sort(np.argsort(-p, kind="stable")[:40])
    np.testing.assert_array_equal(kept, drawn[order])
    assert p[order].min() >= np.delete(p, order).max()


def test_evaluate_check_adds_the_row_and_needs_images(roller, roller_run, tmp_path):
    from ndiv_cli.common import run as run_cli
    from ndiv_cli.train import app

    out = tmp_path / "eval.json"
    argv = ["evaluate", "--run", roller_run, "--dense", roller / "dense.h5", "--out", out, "--n", "32", "--check"]
    assert run_cli(app, "ndiv-train", [str(a) for a in argv]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert {"ndiv", "ndiv+check", "train"} <= set(rows)
    assert rows["ndiv+check"]["validity"] is not None
