"""Action proposals (ndiv_train/plan), their verification (ndiv_data/outcomes.py), `ndiv-train propose`
and `interpolate`, and the planning evaluation (ndiv_train/evaluation/planning.py)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ndiv_cli.common import run as run_cli
from ndiv_cli.train import app
from ndiv_data.errors import NdivError
from ndiv_train.plan import Goal, goal_distance, interpolate, pick, propose
from ndiv_train.plan.propose import Candidates, rank_key

ROLLER = {"dim": 3, "fields": [{"name": "position", "units": "m", "start": 0, "stop": 2},
                               {"name": "heading", "units": "rad", "start": 2, "stop": 3}]}
CHAIN = {"dim": 8, "fields": [{"name": "positions", "units": "m", "start": 0, "stop": 8}]}


def test_goal_distance_is_centimetres_and_wrapped_degrees_over_the_tolerance():
    goal = Goal(np.array([0.10, 0.20, np.radians(179.0)]), tolerance={"pos_cm": 2.0, "angle_deg": 10.0})
    nxt = np.array([[0.13, 0.24, np.radians(-179.0)],  # 5 cm off, 2 degrees off across the wrap
                    [0.10, 0.20, np.radians(149.0)]])  # on the spot, 30 degrees off
    d = goal_distance(ROLLER, "roller", goal, nxt)
    assert np.allclose(d["pos_cm"], [5.0, 0.0]) and np.allclose(d["angle_deg"], [2.0, 30.0])
    assert np.allclose(d["ratio"], [2.5, 3.0])
    centre = goal_distance(ROLLER, "roller", Goal(goal.target, fields=("position",)), nxt)
    assert "angle_deg" not in centre and np.allclose(centre["ratio"], [2.5, 0.0])  # default 2 cm


def test_a_goal_point_reads_that_point_alone():
    target = np.zeros(8)
    target[6:8] = [0.3, 0.4]  # point 3
    nxt = np.zeros((1, 8))
    nxt[0, 0:2] = [5.0, 5.0]  # point 0 far away: not read
    d = goal_distance(CHAIN, "rope", Goal(target, point=3), nxt)
    assert np.allclose(d["pos_cm"], [50.0]) and np.allclose(d["ratio"], [50.0])  # rope: 1 cm
    with pytest.raises(NdivError, match="goal point 4 is out of range: the goal's fields hold 4 points"):
        Goal(target, point=4).check(CHAIN)
    with pytest.raises(NdivError, match="goal field 'heading' is not a field"):
        Goal(target, fields=("heading",)).check(CHAIN)
    with pytest.raises(NdivError, match="the goal has 3 numbers; this task's next state has 8"):
        Goal(np.zeros(3)).check(CHAIN)


def test_pick_takes_the_nearest_candidates_that_are_far_enough_apart():
    normalized = np.array([[0.0, 0.0], [0.05, 0.0], [0.5, 0.0], [0.52, 0.0], [0.9, 0.0]])
    ratio = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    assert pick(ratio, normalized, 3, separation=0.1).tolist() == [0, 2, 4]
    assert pick(ratio, normalized, 5, separation=0.1).tolist() == [0, 2, 4, 1, 3]  # the rest fill, by rank
    assert pick(ratio, normalized, 2, separation=0.0).tolist() == [0, 1]
    # plausibility moves a candidate by weight in the ratio; it is D's standardised score minus the
    # standardised latent stretch
    d = np.array([-1.0, 1.0, 0.0, 0.0, 0.0])
    assert np.allclose(rank_key(ratio, d, 0.1), ratio - 0.1 * d)
    assert pick(ratio, normalized, 1, 0.1, d, weight=0.1)[0] == 1
    stretch = np.array([0.0, 0.0, 3.0, 0.0, 1.0])
    cands = Candidates(normalized, np.zeros((5, 2)), d, stretch=stretch)
    standard = lambda x: (x - x.mean()) / x.std()  # noqa: E731
    assert np.allclose(cands.score(), standard(d) - standard(stretch))
    assert np.allclose(cands.head(3).score(), standard(d[:3]) - standard(stretch[:3]))
    assert Candidates(normalized, np.zeros((5, 2)), None).score() is None
    with pytest.raises(NdivError, match="k must be at least 1"):
        pick(ratio, normalized, 0)


def test_pick_takes_plausible_other_ways_to_the_goal_before_far_ones():
    normalized = np.array([[0.0, 0.0], [0.5, 0.0], [0.03, 0.0], [0.9, 0.0], [0.95, 0.0]])
    ratio = np.array([0.1, 0.2, 0.3, 1.5, 2.0])  # 3 and 4 are predicted to miss the goal
    plaus = np.array([0.0, -2.0, 1.0, 1.0, 0.5])  # the median of 0-2 (predicted at the goal) is 0: 1 is below
    picks = lambda k, floor: pick(ratio, normalized, k, 0.1, plaus, weight=0.0, floor=floor).tolist()  # noqa: E731
    assert picks(1, 0.5) == [0]
    # 2 is the only plausible other way to the goal: 0.03 away, found at the separation halved twice
    assert picks(2, 0.5) == [0, 2]
    # then none is left at the goal: the best-ranked plausible one 0.1 away, then the plausible one left
    # (0.05 from 3), then the implausible one
    assert picks(5, 0.5) == [0, 2, 3, 4, 1]
    # without the floor, 1 is a way to the goal 0.5 away and comes before 2
    assert picks(3, 0.0) == [0, 1, 2]
    with pytest.raises(NdivError, match="the plausibility floor is a quantile in"):
        picks(2, 1.0)


def _goal_row(ball_dir) -> int:
    with __import__("ndiv_data.io.reader", fromlist=["NdivDataset"]).NdivDataset(ball_dir / "dense.h5") as ds:
        return int(np.flatnonzero(ds.array("state_index") == 0)[3])


def test_proposals_are_ranked_f_predictions_and_interpolation_ends_at_them(ball_run, ball_dir):
    states, images, _ = ball_run.load_states(ball_dir / "dense.h5", [0])
    target = states[0] + np.array([0.1, 0.05])
    a = propose(ball_run, states[0], images[0], Goal(target), m=200, k=4, rng=3)
    b = propose(ball_run, states[0], images[0], Goal(target), m=200, k=4, rng=3)
    assert np.array_equal(a.actions, b.actions) and a.actions.shape == (4, 2) and a.candidates == 200
    # each proposal's predicted outcome is F's, and its distance is the goal's measure of it
    again = ball_run.predict_next_state(states, images, a.normalized[None])[0]
    assert np.allclose(again, a.predicted, atol=1e-5)
    assert np.allclose(a.distance["pos_cm"], np.linalg.norm(a.predicted - target, axis=1) * 100, atol=1e-4)
    assert np.all(np.diff(a.distance["ratio"][:2]) >= 0)
    path = interpolate(ball_run, states[0], images[0], a, 0, 2, steps=5)
    assert path["normalized"].shape == (5, 2) and path["plausibility"].shape == (5,)
    assert np.allclose(path["normalized"][0], a.normalized[0], atol=1e-5)
    assert np.allclose(path["normalized"][-1], a.normalized[2], atol=1e-5)
    with pytest.raises(NdivError, match="proposal 9 \\(to\\) is out of range"):
        interpolate(ball_run, states[0], images[0], a, 0, 9)


def test_verify_rebuilds_the_dense_files_hidden_set(ball_dir):
    from ndiv_data import outcomes
    from ndiv_data.io.reader import NdivDataset

    inp = outcomes.state_from_file(ball_dir / "dense.h5", 0)
    with NdivDataset(ball_dir / "dense.h5") as ds:
        region = ds.constraint(0)
        rows = np.flatnonzero(ds.array("state_index") == 0)[:40]
        actions, nxt = ds.array("action")[rows], ds.array("next_state")[rows]
    rng = np.random.default_rng(0)
    uniform = rng.uniform(inp.task_object().action_low, inp.task_object().action_high, (60, 2)).astype(np.float32)
    both = np.concatenate([actions, uniform])
    checked = outcomes.verify(inp, both)
    assert np.array_equal(checked["cell_valid"], region.component(both) >= 0)
    assert checked["cell_valid"][:40].all() and not checked["cell_valid"][40:].all()
    assert np.allclose(checked["next_states"][:40], nxt, atol=1e-6)  # the dense file's own simulation
    with pytest.raises(NdivError, match="a ball state has 2 numbers, got 3"):
        outcomes.state_from_vector(ball_dir / "dense.h5", [0.0, 0.0, 0.0])


def test_propose_command_writes_json_and_picture_and_verifies(ball_run, ball_dir, tmp_path, capsys):
    out, png = tmp_path / "p.json", tmp_path / "p.png"
    argv = ["propose", "--run", str(ball_run.run_dir), "--data", str(ball_dir / "dense.h5"), "--state", "0",
            "--goal-data", str(ball_dir / "dense.h5"), "--goal-row", str(_goal_row(ball_dir)), "-m", "300",
            "-k", "3", "--verify", "--out", str(out), "--png", str(png)]
    assert run_cli(app, "ndiv-train", argv) == 0, capsys.readouterr().err
    answer = json.loads(out.read_text())
    assert answer["task"] == "ball" and answer["candidates"] == 300 and len(answer["proposals"]) == 3
    first = answer["proposals"][0]
    assert set(first["action"]) == {"impulse_x", "impulse_y"} or len(first["action"]) == 2
    assert answer["goal"]["tolerance"] == {"pos_cm": 2.0}
    for p in answer["proposals"]:
        assert p["at_goal"] == (p["valid"] and p["simulated_distance"]["ratio"] <= 1.0)
    assert answer["verified"]["of"] == 3 and png.stat().st_size > 0
    assert "verified:" in capsys.readouterr().err
    path = tmp_path / "i.json"
    argv = ["interpolate"] + argv[1:-5] + ["--from", "1", "--to", "2", "--steps", "4", "--verify", "--out", str(path)]
    assert run_cli(app, "ndiv-train", argv) == 0, capsys.readouterr().err
    points = json.loads(path.read_text())["points"]
    assert len(points) == 4 and all(p["predicted_valid"] == (p["plausibility"] >= 0) for p in points)


@pytest.mark.parametrize("extra, message", [
    (["--state", "0", "--state-vector", "0,0"], "give the state one way"),
    (["--state", "0"], "give the goal one way"),
    (["--state", "5", "--goal", "0.1,0.1"], "--state must be a row 0..0"),
    (["--state", "0", "--goal", "0.1"], "the goal has 1 numbers; this task's next state has 2"),
    (["--state", "0", "--goal", "0.1,x"], "--goal must be comma-separated numbers"),
    (["--state", "0", "--goal", "0.1,0.1", "--floor", "1"], "the plausibility floor is a quantile in [0, 1), got 1"),
    (["--state", "0", "--goal", "0.1,0.1", "--f-current", "given"], "cannot be given the current state"),
    (["--state", "0", "--goal", "0.1,0.1", "--f-current", "x"], "F's current state is one of read, given"),
])
def test_propose_refuses_bad_input_in_one_line(ball_run, ball_dir, capsys, extra, message):
    argv = ["propose", "--run", str(ball_run.run_dir), "--data", str(ball_dir / "dense.h5")] + extra
    assert run_cli(app, "ndiv-train", argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ndiv-train: error:") and message in err[0]


def test_the_planning_script_ranks_with_the_f_runs_of_each_seed(ball_run, ball_dir, tmp_path, capsys):
    from scripts.evaluate_planning import main

    out = tmp_path / "planning.json"
    base = ["--dense", str(ball_dir / "dense.h5"), "--runs", str(ball_run.run_dir), "--reference", ball_run.method,
            "--budgets", "10", "--search-budgets", "", "--goals", "2", "--out", str(out)]
    assert main(base + ["--f-runs", str(ball_run.run_dir)]) == 0, capsys.readouterr().err
    data = json.loads(out.read_text())
    assert data["f_runs"] == [str(ball_run.run_dir)] and data["f_current"] == "read" and not data["f_mean"]
    assert main(base + ["--f-runs", str(ball_run.run_dir), str(ball_run.run_dir), "--f-mean"]) == 0
    assert json.loads(out.read_text())["f_mean"] is True
    assert main(base + ["--f-mean"]) == 1 and "--f-mean averages the F of --f-runs" in capsys.readouterr().err
    assert main(base + ["--f-current", "given"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be given the current state" in err[0]


def test_an_image_alone_proposes_but_cannot_be_verified(ball_run, ball_dir, tmp_path, capsys):
    from ndiv_data import render

    states, images, _ = ball_run.load_states(ball_dir / "dense.h5", [0])
    png = tmp_path / "state.png"
    render.write_png(png, images[0])
    argv = ["propose", "--run", str(ball_run.run_dir), "--image", str(png), "--goal", "0.1,0.1", "-m", "50",
            "--out", str(tmp_path / "a.json")]
    assert run_cli(app, "ndiv-train", argv) == 0, capsys.readouterr().err
    assert run_cli(app, "ndiv-train", argv + ["--verify"]) == 1
    assert "is an image alone: --verify needs the state vector" in capsys.readouterr().err
    from types import SimpleNamespace

    from ndiv_cli.plan import state_input

    vectors = SimpleNamespace(config=SimpleNamespace(state_encoder="mlp"), run_dir="runs/x", data_path=None)
    with pytest.raises(NdivError, match="reads state vectors \\(state_encoder = mlp\\), not images"):
        state_input(vectors, None, None, None, png)


class PerfectRun:
    """A 'run' whose G draws valid actions from the hidden set and whose F is the simulator itself."""

    sampling_noise, latent_prior = 0.0, "uniform"
    config = type("Config", (), {"latent_dim": 2})

    def __init__(self, truth, simulate):
        self.truth, self.simulate = truth, simulate
        self.info = truth.info

    def draw_latents(self, m, n, rng):
        return np.random.default_rng(rng).uniform(0, 1, (m, n, 2)).astype(np.float32)

    def conditioning(self, states, images):
        return np.zeros((1, 1), np.float32)

    def sample_actions(self, states, images, n, z=None, rng=None, eps=None, feature=None):
        region = self.truth.states[0].region
        cand = 2 * z - 1
        ok = region.component(self.truth.denormalize(cand[0])) >= 0
        return np.where(ok[None, :, None], cand, self.truth.states[0].oracle_actions[: n][None]).astype(np.float32)

    def predict_next_state(self, states, images, actions):
        return self.simulate(states[0], self.truth.denormalize(actions[0]))[None]

    def plausibility(self, states, images, actions, feature=None):
        return None

    def denormalize(self, actions):
        return self.truth.denormalize(actions)


def test_planning_scores_what_a_perfect_model_reaches(ball_dir):
    from ndiv_data.tasks import get_task
    from ndiv_train.evaluation import planning
    from ndiv_train.evaluation.truth import load_truth
    from ndiv_train.plan import draw_candidates

    truth = load_truth(ball_dir / "dense.h5")
    task = get_task("ball", **truth.sim_params)
    simulate = lambda s, a: task.simulate(np.repeat(s[None], len(a), 0), np.asarray(a, np.float32))  # noqa: E731
    ok = lambda s, a, n: task.outcome_valid(np.repeat(s[None], len(a), 0), a, n)  # noqa: E731
    perfect = PerfectRun(truth, simulate)
    budgets = (10, 100, 400)
    result = planning.evaluate_planning(truth, {"perfect": [perfect]}, [perfect], truth.states[0].actions[:300],
                                        simulate, ok, goals=12, budgets=budgets, k=3, seed=1, search_budgets=(10, 100))
    rows = result["rows"]
    assert set(rows) == {"perfect", "perfect+search", "random", "replay", "oracle"}
    assert result["tolerance"] == {"pos_cm": 2.0} and set(rows["perfect+search"][0]) == {"10", "100"}
    assert rows["perfect+search"][0]["100"]["valid@1"] == 1.0  # the search decodes valid actions only
    # F is the simulator and every action valid: the first proposal reaches the goal exactly when the
    # best candidate's predicted distance is within tolerance (counted here independently)
    state = truth.states[0]
    goals = planning.draw_goals(truth, state, ok, 12, np.random.default_rng([1, 0]))
    cands = draw_candidates(perfect, state.state, state.image, max(budgets), rng=[1, 0, 3])
    for m in budgets:
        layout = truth.info.state_layout
        best = [goal_distance(layout, "ball", Goal(state.next_states[g]), cands.predicted[:m])["ratio"].min()
                for g in goals]
        assert rows["perfect"][0][str(m)]["success@1"] == pytest.approx(np.mean(np.array(best) <= 1.0))
        assert rows["perfect"][0][str(m)]["valid@1"] == 1.0 and rows["oracle"][0][str(m)]["valid@1"] == 1.0
    assert rows["perfect"][0]["400"]["success@1"] > rows["random"][0]["400"]["success@1"]


def test_the_planning_table_compares_ndiv_with_the_strongest_other_row(tmp_path):
    from ndiv_train.evaluation.planning_report import planning_claims, planning_markdown, read_planning

    def seed(s1, sk):
        return {"100": {"success@1": s1, "success@k": sk, "all_valid@k": 1.0, "valid@1": 1.0}}

    data = {"task": "roller", "budgets": [100], "k": 5, "num_states": 2, "goals_per_state": 3, "weight": 0.25,
            "tolerance": {"pos_cm": 2.0, "angle_deg": 10.0},
            "rows": {"ndiv": [seed(0.5, 0.8), seed(0.7, 0.8)], "vae": [seed(0.4, 0.9), seed(0.4, 0.9)],
                     "replay": [seed(0.55, 0.6)], "random": [seed(0.1, 0.2)], "oracle": [seed(1.0, 1.0)]}}
    (line,) = planning_claims(data)
    assert "success@1 0.600 ahead of the best other row (replay 0.550)" in line
    assert "success@5 0.800 NOT ahead of the best other row (vae 0.900)" in line
    assert "NOT within 0.15 of the oracle on success@5 (gap 0.200)" in line
    path = tmp_path / "planning-roller.json"
    path.write_text(json.dumps(data))
    text = "\n".join(planning_markdown([read_planning(path)]))
    assert "tolerance 2 cm and 10 deg" in text and "| ndiv | 0.600 ± 0.141 / 0.800 ± 0.000 |" in text
    assert "| ndiv | 1.000 / 1.000 |" in text and "F given" not in text
    path.write_text(json.dumps(data | {"f_current": "given", "f_runs": ["runs/f-s0"]}))
    text = "\n".join(planning_markdown([read_planning(path)]))
    assert "; F given the test state (not reading the image); every row ranked by the F of `runs/f-s0`;" in text
    path.write_text(json.dumps(data | {"f_current": "fitted"}))
    text = "\n".join(planning_markdown([read_planning(path)]))
    assert "; F's read-out of the rope fitted to the image, on the task's drawing (the image alone);" in text
    assert "push alone" not in text
    path.write_text(json.dumps(data | {"f_current": "fitted", "f_plain": True}))
    text = "\n".join(planning_markdown([read_planning(path)]))
    assert ("(the image alone); F's chain net on the push alone (not the mean over the push's four images);"
            in text)
    path.write_text(json.dumps(data | {"f_runs": ["runs/f-s0", "runs/f-s1"], "f_mean": True}))
    text = "\n".join(planning_markdown([read_planning(path)]))
    assert "; every row ranked by the mean of the F of `runs/f-s0`, `runs/f-s1`;" in text


def test_a_goal_may_give_only_the_part_that_counts():
    from types import SimpleNamespace

    from ndiv_cli.plan import goal_of

    roller = SimpleNamespace(info=SimpleNamespace(state_layout=ROLLER, task="roller"))
    goal = goal_of(roller, "0.15,0.05", None, None, ["position"], None, None, 4.0)
    assert goal.target.tolist() == [0.15, 0.05, 0.0] and goal.fields == ("position",)
    assert goal.tolerances("roller") == {"pos_cm": 2.0, "angle_deg": 4.0}
    chain = SimpleNamespace(info=SimpleNamespace(state_layout=CHAIN, task="rope"))
    assert goal_of(chain, "0.3,0.4", None, None, [], 2, None, None).target.tolist() == [0, 0, 0, 0, 0.3, 0.4, 0, 0]
    with pytest.raises(NdivError, match="the goal has 3 numbers; this task's next state has 8"):
        goal_of(chain, "0.3,0.4,0.5", None, None, [], 2, None, None)


def test_the_latent_search_spends_exactly_m_candidates_on_gs_own_outputs(ball_run, ball_dir):
    from ndiv_train.plan import search_candidates

    states, images, _ = ball_run.load_states(ball_dir / "dense.h5", [0])
    goal = Goal(states[0] + np.array([0.1, 0.05]))
    a = search_candidates(ball_run, states[0], images[0], goal, 203, rng=4)
    b = search_candidates(ball_run, states[0], images[0], goal, 203, rng=4)
    assert len(a) == 203 and a.z.shape == (203, 3) and np.array_equal(a.normalized, b.normalized)
    assert np.all((a.z >= 0) & (a.z <= 1))  # the uniform prior's cube
    decoded = ball_run.sample_actions(states, images, 203, z=a.z[None])[0]  # every candidate is G(z) of its own z
    assert np.allclose(decoded, a.normalized, atol=1e-5)
    # the first round is the prior's own draw: the first 51 latents are those sampling draws with its stream
    assert np.array_equal(a.z[:51], ball_run.draw_latents(1, 51, np.random.default_rng(4))[0])
    with pytest.raises(NdivError, match="search must be one of latent, sample"):
        propose(ball_run, states[0], images[0], goal, m=10, search="grid")


def test_an_f_without_a_motion_to_add_refuses_a_fitted_state(ball_run):
    from ndiv_train.sample import load_run

    run = load_run(ball_run.run_dir)  # dynamics = direct
    with pytest.raises(NdivError, match="cannot be given the current state"):
        run.f_current = "fitted"
    assert run.f_current == "read"
