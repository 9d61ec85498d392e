"""ndiv_train.evaluation.evaluate on real ball data with hand-made rows of known quality (no trained model needed)."""
import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from ndiv_data.errors import DatasetError, NdivError
from ndiv_train.evaluation import evaluate
from ndiv_train.evaluation import metrics
from ndiv_train.evaluation import references
from ndiv_train.evaluation.truth import load_truth
from tests.script_module import load_script


@pytest.fixture(scope="module")
def ball(tmp_path_factory):
    from ndiv_data.generate import GenerateRequest, generate

    out = tmp_path_factory.mktemp("ball_eval")
    generate(GenerateRequest("ball", out, n=600, dense_n=4000, seed=0, image_size=32))
    truth = load_truth(out / "dense.h5")
    return out, truth, references.load_train(out / "sparse.h5", truth)


class RegionSampler:
    """Valid actions by rejection from the hidden region; next states from the nearest truth action."""

    def __init__(self, truth):
        self.truth = truth

    def sample(self, state, n, rng):
        out = []
        while sum(len(o) for o in out) < n:
            cand = rng.uniform(-1, 1, (4 * n, 2))
            out.append(cand[state.region.component(self.truth.denormalize(cand)) >= 0])
        return np.concatenate(out)[:n]

    def predict(self, state, actions):
        return state.next_states[cKDTree(state.actions).query(actions)[1]]

    def prior(self, n, rng):
        return rng.uniform(0, 1, (n, 2))

    def decode(self, state, z, rng):
        return 2 * z - 1  # a uniform "generator": its segments leave the valid set


class CollapsedSampler(RegionSampler):
    def sample(self, state, n, rng):
        return np.repeat(super().sample(state, 1, rng), n, axis=0)


def test_truth_halves_are_disjoint_valid_and_sized(ball):
    _, truth, train = ball
    (state,) = truth.states
    assert truth.n == 2000 and state.actions.shape == (2000, 2) and state.oracle_actions.shape == (2000, 2)
    assert not np.isin(state.actions[:, 0], state.oracle_actions[:, 0]).any()
    assert (state.labels >= 0).all() and state.region.num_components == 5
    assert train.actions.shape[1] == 2 and train.next_states is not None  # fixed state: next states known


def test_rows_rank_as_their_construction_says(ball):
    _, truth, train = ball
    samplers = {"perfect": RegionSampler(truth), "collapsed": CollapsedSampler(truth)}
    result, samples = evaluate.evaluate(truth, train, samplers, {"method": "test"}, seed=0)
    rows = result["rows"]
    assert set(rows) == {"perfect", "collapsed", "oracle", "train", "smoothed", "gaussian", "uniform"}
    # the smoothed replay reaches past the training actions: more of the truth covered, a little less valid
    assert rows["smoothed"]["coverage"] > rows["train"]["coverage"] and 0.5 < rows["smoothed"]["validity"] < 1.0
    assert rows["smoothed"]["next_jsd"] is None and train.kernel_std > 0
    for name in ("perfect", "oracle"):
        assert rows[name]["validity"] == 1.0 and rows[name]["modes"] == 1.0
        assert rows[name]["jsd"] < 0.5 * rows["gaussian"]["jsd"]
        assert rows[name]["sw"] < 0.5 * rows["uniform"]["sw"]
        assert rows[name]["coverage"] > 0.9
    assert rows["collapsed"]["modes"] == 0.2 and rows["collapsed"]["coverage"] < 0.05
    assert rows["uniform"]["validity"] < 0.5
    assert rows["oracle"]["next_jsd"] < rows["collapsed"]["next_jsd"]
    assert rows["gaussian"]["next_jsd"] is None  # reference next states only after re-simulation
    assert rows["train"]["next_jsd"] is not None
    # The uniform decoder's segments cross the gaps, so fewer interior points stay valid than endpoints.
    assert 0 < rows["perfect"]["interp_validity"] < 0.9 and rows["perfect"]["interp_bridge"] > 0.2
    assert samples["perfect/0/actions"].shape == (2000, 2)
    assert samples["truth/0/actions"].shape == (2000, 2)


def test_eval_json_round_trip_and_errors(ball, tmp_path):
    out, truth, train = ball
    result, samples = evaluate.evaluate(truth, train, {}, {"method": "none"}, seed=1)
    path = evaluate.write_eval(tmp_path / "eval.json", result, samples)
    back = evaluate.read_eval(tmp_path)
    assert back["rows"] == json.loads(path.read_text())["rows"] and back["task"] == "ball"
    assert evaluate.samples_path(path).exists()
    assert len(evaluate.summary_lines(back)) == 1 + len(references.REFERENCES)
    with pytest.raises(DatasetError, match="dense file"):
        load_truth(out / "sparse.h5")
    with pytest.raises(DatasetError, match="out of range"):
        load_truth(out / "dense.h5", n=2001)
    with pytest.raises(DatasetError, match="sparse file"):
        references.load_train(out / "dense.h5", truth)
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(NdivError, match="not an ndiv evaluation"):
        evaluate.read_eval(tmp_path / "bad.json")


def test_resimulation_adds_outcome_scores_and_a_small_error_for_a_faithful_model(ball, tmp_path):
    resimulate = load_script("resimulate")
    _, truth, train = ball
    result, samples = evaluate.evaluate(truth, train, {"perfect": RegionSampler(truth)}, {"method": "perfect"}, seed=2)
    path = evaluate.write_eval(tmp_path / "eval.json", result, samples)
    rows = resimulate.resimulate_eval(path, max_actions=500)
    assert rows["oracle"]["outcome_validity"] == 1.0 and rows["perfect"]["outcome_validity"] == 1.0
    assert rows["uniform"]["outcome_validity"] < 0.5
    # the nearest-truth "forward model" is off by about one neighbour spacing of the truth's spread
    assert rows["perfect"]["resim_error"] < 0.2
    assert rows["uniform"]["resim_jsd"] > 3 * rows["oracle"]["resim_jsd"]
    assert evaluate.read_eval(path)["resimulated"]["max_actions"] == 500
    # physical units: the ball moves tens of cm, the nearest-truth model is off by about a cm
    perfect = rows["perfect"]
    assert perfect["sim_pos_cm"] == 0.0 and "angle" not in " ".join(perfect)  # the ball has no angle field
    assert perfect["nomove_pos_cm"] > 10.0 and perfect["fwd_pos_cm"] < perfect["nomove_pos_cm"] / 10
    assert "fwd_pos_cm" not in rows["oracle"] and rows["oracle"]["nomove_pos_cm"] > 10.0


def test_evaluation_modules_never_import_warp():
    import subprocess
    import sys

    code = ("import sys; import ndiv_train.evaluation.metrics, ndiv_train.evaluation.references, "
            "ndiv_train.evaluation.truth, ndiv_train.evaluation.scoring, ndiv_train.evaluation.evaluate, "
            "ndiv_train.evaluation.method_rows, ndiv_train.evaluation.report, ndiv_train.evaluation.figures, "
            "ndiv_train.evaluation.planning, ndiv_train.plan, ndiv_train.plan.answer; "
            "sys.exit('warp' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_jsd_floor_separates_invalid_mass_from_shape(ball, tmp_path):
    jsd_floor = load_script("jsd_floor")
    _, truth, train = ball
    result, samples = evaluate.evaluate(truth, train, {"perfect": RegionSampler(truth)}, {"method": "perfect"}, seed=3)
    path = evaluate.write_eval(tmp_path / "eval.json", result, samples)
    (state,) = jsd_floor.floor(tmp_path, [0.0, 0.02, 0.5])
    rows, kernels = state["rows"], state["kernels"]
    assert abs(rows["perfect"][0] - result["rows"]["perfect"]["jsd"]) < 1e-9  # the table's JSD, same samples
    assert rows["perfect"][1] == rows["perfect"][0] and rows["perfect"][2] == 1.0  # nothing invalid to drop
    uniform = rows["uniform"]
    assert uniform[2] < 0.5 and uniform[1] < 0.5 * uniform[0]  # most of its JSD is invalid mass
    assert abs(kernels[0.0][0] - rows["train"][0]) < 0.03 and kernels[0.0][1] == 1.0  # h = 0 redraws train
    assert kernels[0.5][1] < kernels[0.02][1] and kernels[0.5][0] > kernels[0.02][0]  # a wide kernel spills out
    splits = state["splits"]  # ball's actions are 2-D: the JSD split by bin kind
    for row, (j, _, v) in rows.items():
        assert abs(sum(splits[row][k][0] for k in ("inside", "boundary", "outside")) - j) < 1e-9
        assert abs(sum(splits[row][k][1] for k in ("inside", "boundary", "outside")) - 1.0) < 1e-9
        assert abs(splits[row]["components"].sum() - v) < 1e-9  # the valid mass, spread over the components
    assert splits["perfect"]["outside"][1] == 0.0 and splits["uniform"]["outside"][1] > 0.5
    np.testing.assert_allclose(splits["perfect"]["components"], splits["perfect"]["truth_components"], atol=0.03)
    assert abs(splits["perfect"]["reweighted"] - rows["perfect"][0]) < 0.01  # at the truth's masses already
    # a sampler with the truth's shape but a wrong split among the components: reweighting undoes it
    (st,) = truth.states
    norm = RegionSampler(truth).sample(st, 20_000, np.random.default_rng(5))
    comp = st.region.component(truth.denormalize(norm))
    keep = (comp != 0) | (np.arange(len(comp)) % 4 == 0)  # three quarters of component 0 dropped
    thinned = norm[keep]
    wrong = metrics.jensen_shannon(thinned, st.actions, -np.ones(2), np.ones(2), 20)
    fixed = jsd_floor.reweighted_jsd(thinned, comp[keep], st.actions, jsd_floor.component_mass(st.region, truth.denormalize(norm)))
    assert fixed < 0.5 * wrong and fixed < rows["perfect"][0] + 0.01


def test_density_image_puts_the_truth_first_on_its_own_scale(ball):
    density_image = load_script("density_image")
    h = density_image.histogram(np.array([[0.95, 0.95], [0.95, 0.95], [-0.95, -0.95]]), bins=10)
    assert h[0, -1] == 2 and h[-1, 0] == 1 and h.sum() == 3  # first dim left to right, second upwards
    out, truth, _ = ball
    hists = density_image.panels([], out / "dense.h5", 0, n=1000, bins=20, seed=0)
    assert len(hists) == 1 and hists[0].sum() == 1000
    picture = density_image.image(hists + [2 * hists[0]], scale=2)
    assert picture.shape == (2 * 24, 2 * 48, 3) and picture.dtype == np.uint8
    with pytest.raises(NdivError, match="--state"):
        density_image.panels([], out / "dense.h5", 5, n=100, bins=20, seed=0)
