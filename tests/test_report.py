"""ndiv_train.report: aggregation over seeds, the tie rule, the claims, tables and figures."""
import csv
import json

import cv2
import numpy as np
import pytest

from ndiv_data.errors import NdivError
from ndiv_train.evaluation import evaluate
from ndiv_train.evaluation import references
from ndiv_train.evaluation.truth import load_truth
from ndiv_train.evaluation import report


class Rows:
    """A method of controllable quality: a fraction `spread` of its samples uniform, the rest valid."""

    def __init__(self, truth, spread):
        self.truth, self.spread = truth, spread

    def sample(self, state, n, rng):
        valid = state.oracle_actions[rng.integers(0, len(state.oracle_actions), n)]
        noise = rng.uniform(-1, 1, (n, valid.shape[1]))
        return np.where(rng.random((n, 1)) < self.spread, noise, valid)

    def predict(self, state, actions):
        return state.oracle_next[: len(actions)]


@pytest.fixture(scope="module")
def evals(tmp_path_factory):
    from ndiv_data.generate import GenerateRequest, generate

    root = tmp_path_factory.mktemp("report")
    generate(GenerateRequest("ball", root / "data", n=400, dense_n=2000, seed=0, image_size=32))
    truth = load_truth(root / "data" / "dense.h5")
    train = references.load_train(root / "data" / "sparse.h5", truth)
    paths = []
    for method, spread in (("vae", 0.5), ("gan", 0.3), ("ndiv", 0.05)):
        for seed in (0, 1):
            result, samples = evaluate.evaluate(truth, train, {method: Rows(truth, spread)},
                                                {"method": method, "run": f"runs/{method}{seed}"}, seed)
            paths.append(evaluate.write_eval(root / f"{method}{seed}" / "eval.json", result, samples))
    return root, paths


def test_aggregate_is_mean_and_sample_std_over_seeds(evals):
    root, paths = evals
    loaded = report.find_evals([p.parent for p in paths])  # run folders work as well as files
    table = report.aggregate(loaded)
    rows = table["ball"]
    assert list(rows) == ["vae", "gan", "ndiv", "oracle", "train", "smoothed", "gaussian", "uniform"]
    jsd = [json.loads(p.read_text())["rows"]["ndiv"]["jsd"] for p in paths if "ndiv" in p.parent.name]
    assert rows["ndiv"]["jsd"]["mean"] == pytest.approx(np.mean(jsd))
    assert rows["ndiv"]["jsd"]["std"] == pytest.approx(np.std(jsd, ddof=1))
    assert rows["oracle"]["jsd"]["count"] == 2  # references once per seed, not once per run
    assert rows["ndiv"]["jsd"]["mean"] < rows["gan"]["jsd"]["mean"] < rows["vae"]["jsd"]["mean"]


def test_tie_rule_flags_fd_on_the_multimodal_ball_but_not_jsd(evals):
    _, paths = evals
    rows = report.aggregate(report.find_evals(paths))["ball"]
    ties = report.non_discriminative(rows)
    assert "fd" in ties and "jsd" not in ties and "sw" not in ties
    fake = {r: {"jsd": {"mean": v}} for r, v in (("oracle", 0.0), ("gaussian", 0.5), ("uniform", 1.0))}
    assert report.non_discriminative(fake) == []
    fake["gaussian"]["jsd"]["mean"] = 0.09
    assert report.non_discriminative(fake) == ["jsd"]


def test_report_writes_tables_claims_and_figures(evals):
    root, paths = evals
    written = report.write_report(paths, root / "report")
    names = {p.name for p in written}
    assert {"table1.md", "table1.csv", "table1.json", "fig2_ball.png", "fig3_ball.png"} <= names
    md = (root / "report" / "table1.md").read_text()
    assert "## ball" in md and " ± " in md and "cannot rank methods" in md
    assert "ndiv beats the best baseline (gan) on JSD (action)" in md
    with open(root / "report" / "table1.csv") as handle:
        records = list(csv.DictReader(handle))
    assert {r["row"] for r in records} >= {"ndiv", "oracle"} and all(r["task"] == "ball" for r in records)
    payload = json.loads((root / "report" / "table1.json").read_text())
    assert "fd" in payload["non_discriminative"]["ball"]
    fig2 = cv2.imread(str(root / "report" / "fig2_ball.png"))
    assert fig2.shape[1] > 4 * 256 and fig2.shape[0] > 2 * 256  # truth + 3 methods, actions and next states
    assert (fig2 < 250).mean() > 0.01  # points were drawn, not just a white canvas
    fig3 = cv2.imread(str(root / "report" / "fig3_ball.png"))
    assert fig3.shape[1] > 4 * 256


def test_report_errors_are_one_line(tmp_path):
    with pytest.raises(NdivError, match="no evaluation"):
        report.find_evals([tmp_path])
    with pytest.raises(NdivError, match="at least one"):
        report.find_evals([])


def test_cli_errors_are_one_line_with_nonzero_exit(evals, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root, _ = evals
    tool = str(Path(sys.executable).parent / "ndiv-train")
    cases = [
        [tool, "report", str(tmp_path / "missing"), "--out", str(tmp_path / "r")],
        [tool, "evaluate", "--run", str(tmp_path / "no-run"), "--dense", str(root / "data" / "dense.h5")],
        [tool, "evaluate", "--run", str(tmp_path), "--dense", str(root / "data" / "sparse.h5")],
    ]
    for argv in cases:
        done = subprocess.run(argv, capture_output=True, text=True)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 1 and len(lines) == 1 and lines[0].startswith("ndiv-train: error: "), done.stderr


def test_claims_compare_ndiv_with_the_strongest_row_on_each_metric():
    def rows(**values):
        out = {}
        for key, per_row in values.items():
            for row, v in per_row.items():
                out.setdefault(row, {})[key] = {"mean": v}
        return out

    table = rows(jsd=dict(vae=0.30, gan=0.20, ndiv=0.25, train=0.10, smoothed=0.08),
                 sw=dict(vae=0.1, gan=0.3, ndiv=0.05, train=0.06, smoothed=0.07),
                 coverage=dict(vae=0.3, gan=0.1, ndiv=0.5, train=0.2), validity=dict(vae=0.7, gan=0.4, ndiv=0.6),
                 outcome_validity=dict(vae=0.5, gan=0.4, ndiv=0.76, train=0.8),
                 fwd_pos_cm=dict(ndiv=2.0), nomove_pos_cm=dict(ndiv=8.0), fwd_angle_deg=dict(ndiv=3.0),
                 nomove_angle_deg=dict(ndiv=10.0))
    lines = report.claims(table)
    assert "ndiv does NOT beat the best baseline (gan) on JSD (action) (0.250 vs 0.200)" in lines  # beats the cVAE only
    assert "ndiv beats the best baseline (vae) on SW (action) (0.050 vs 0.100)" in lines
    assert "ndiv does NOT beat the best baseline (vae) on validity (0.600 vs 0.700)" in lines  # beats the cGAN only
    assert "ndiv does NOT beat the smoothed replay on JSD (action) (0.250 vs 0.080)" in lines
    assert "ndiv beats the smoothed replay on SW (action) (0.050 vs 0.070)" in lines
    assert not any("smoothed replay on coverage" in line for line in lines)  # no smoothed row there: no claim
    assert "ndiv does NOT beat the train replay on JSD (action) (0.250 vs 0.100)" in lines
    assert "ndiv beats the train replay on SW (action) (0.050 vs 0.060)" in lines
    assert "ndiv outcome validity is within 0.05 of the train replay's (0.760 vs 0.800)" in lines
    assert "ndiv coverage is NOT at least twice the train replay's (0.500 vs 0.200)" not in lines
    assert "ndiv coverage is at least twice the train replay's (0.500 vs 0.200)" in lines
    assert any(line.startswith("ndiv's forward model error is at most a quarter") and "2.00 vs 8.00" in line for line in lines)
    assert any(line.startswith("ndiv's forward model error is NOT at most a quarter") and "3.00 vs 10.00" in line
               for line in lines)
