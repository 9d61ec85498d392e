"""The seen-states protocol: dense_seen.h5 of the first K training states, its train row, its tables."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ndiv_data
from ndiv_data.errors import DatasetError
from ndiv_data.generate import GenerateRequest, generate
from ndiv_data.io import schema
from ndiv_data.io.checksums import file_sha256
from ndiv_data.io.validate import validate
from ndiv_train.evaluation import evaluate
from ndiv_train.evaluation import references
from ndiv_train.evaluation.truth import load_truth
from ndiv_train.evaluation import report

SMALL = {"n": 60, "dense_n": 64, "states": 4, "test_states": 1, "seed": 2, "image_size": 16}
K = 2
SPEC = json.loads((Path(__file__).resolve().parents[1] / "specs" / "dataset.schema.json").read_text())


@pytest.fixture(scope="module")
def rope(tmp_path_factory):
    root = tmp_path_factory.mktemp("seen")
    generate(GenerateRequest("rope", root / "one", seen_states=K, **SMALL))
    generate(GenerateRequest("rope", root / "two", seen_states=K, workers=2, **SMALL))
    generate(GenerateRequest("rope", root / "off", **SMALL))
    return root


def test_seen_file_holds_the_sparse_files_first_states_bit_for_bit(rope):
    folder = rope / "one"
    info = validate(folder / "dense_seen.h5")  # structure, checksums and sidecar
    assert info.kind == "dense" and info.num_states == K and info.num_samples == K * SMALL["dense_n"]
    with ndiv_data.open(folder / "sparse.h5") as sparse, ndiv_data.open(folder / "dense_seen.h5") as seen, \
            ndiv_data.open(folder / "dense.h5") as dense:
        assert seen.file.attrs["state_set"] == "seen" and dense.file.attrs["state_set"] == "held_out"
        assert "state_set" not in sparse.file.attrs
        np.testing.assert_array_equal(seen.array("states/id"), np.arange(K))
        for name in ("states/state", "states/image"):
            assert seen.array(name).tobytes() == sparse.array(name)[:K].tobytes(), name
        assert seen.info.seed == sparse.info.seed and seen.info.sim_params == sparse.info.sim_params


def test_seen_rows_are_valid_under_the_states_regions(rope):
    from ndiv_data.constraints import stack_params
    from ndiv_data.tasks import get_task

    with ndiv_data.open(rope / "one" / "dense_seen.h5") as seen:
        task = get_task("rope", **seen.info.sim_params)
        states, index = seen.array("states/state"), seen.array("state_index")
        action, nxt, comp = seen.array("action"), seen.array("next_state"), seen.array("constraint/component")
        np.testing.assert_array_equal(np.bincount(index), [SMALL["dense_n"]] * K)
        regions = [task.region_for(SMALL["seed"], sid, s) for sid, s in zip(range(K), states)]
        for name, value in stack_params(regions).items():  # the regions are those of (seed, id)
            np.testing.assert_array_equal(seen.array(f"constraint/params/{name}"), value, err_msg=name)
        for r in range(K):
            mine = index == r
            labels = seen.constraint(r).component(action[mine])
            assert (labels >= 0).all()
            np.testing.assert_array_equal(labels, comp[mine])
        assert task.outcome_valid(states[index], action, nxt).all()  # the keep-out discs hold too


def test_seen_file_is_deterministic_and_leaves_the_other_files_unchanged(rope):
    one, two, off = rope / "one", rope / "two", rope / "off"
    assert file_sha256(one / "dense_seen.h5") == file_sha256(two / "dense_seen.h5")  # 1 vs 2 workers
    for name in ("sparse.h5", "dense.h5"):
        assert file_sha256(one / name) == file_sha256(off / name), name
    assert not (off / "dense_seen.h5").exists()
    side = json.loads((one / "dense_seen.json").read_text())
    assert side["file"] == "dense_seen.h5" and side["kind"] == "dense"
    assert side["sha256"] == file_sha256(one / "dense_seen.h5")


def test_state_set_is_an_optional_attribute_in_the_spec():
    optional = SPEC["x-hdf5"]["optional_root_attributes"]
    assert tuple(optional) == schema.OPTIONAL_ATTRS
    assert tuple(optional["state_set"]["enum"]) == schema.STATE_SETS
    assert not set(schema.OPTIONAL_ATTRS) & set(schema.REQUIRED_ATTRS)


def test_train_row_is_the_states_own_training_actions(rope):
    folder = rope / "one"
    truth = load_truth(folder / "dense_seen.h5")
    assert truth.seen and truth.state_ids == tuple(range(K))
    train = references.load_train(folder / "sparse.h5", truth)
    with ndiv_data.open(folder / "sparse.h5") as ds:
        rows = ds.split("train")
        index, action = ds.array("state_index")[rows], ds.array("action")[rows]
        expected = {r: ds.normalize_action(action[index == r]) for r in range(K)}
    result, samples = evaluate.evaluate(truth, train, {}, {"method": "none"}, seed=0)
    assert result["state_set"] == "seen"
    for r in range(K):
        np.testing.assert_allclose(train.per_state[r][0], expected[r], atol=1e-6)
        np.testing.assert_allclose(truth.normalize(samples[f"train/{r}/actions"]), expected[r], atol=1e-5)
        assert result["per_state"]["train"][r]["next_jsd"] is not None  # the sparse next states come along
    assert len(train.actions) == len(rows)  # the pooled actions stay for held-out files
    held = load_truth(folder / "dense.h5")
    assert not held.seen and references.load_train(folder / "sparse.h5", held).per_state is None
    held_result, _ = evaluate.evaluate(held, references.load_train(folder / "sparse.h5", held), {},
                                       {"method": "none"}, seed=0)
    assert held_result["state_set"] == "held_out"


def test_a_foreign_sparse_file_is_one_line(rope, tmp_path):
    generate(GenerateRequest("rope", tmp_path, dense=False, **(SMALL | {"seed": 3})))
    truth = load_truth(rope / "one" / "dense_seen.h5")
    with pytest.raises(DatasetError, match="not generated with the sparse file .*seed 3 vs 2") as caught:
        references.load_train(tmp_path / "sparse.h5", truth)
    assert "\n" not in str(caught.value)


class Rows:
    """A fraction `spread` of uniform samples, the rest drawn from the oracle half."""

    def __init__(self, spread):
        self.spread = spread

    def sample(self, state, n, rng):
        valid = state.oracle_actions[rng.integers(0, len(state.oracle_actions), n)]
        return np.where(rng.random((n, 1)) < self.spread, rng.uniform(-1, 1, valid.shape), valid)

    def predict(self, state, actions):
        return state.oracle_next[: len(actions)]


def test_report_keeps_seen_states_in_their_own_tables(rope, tmp_path):
    folder, paths, values = rope / "one", [], {}
    for name in ("dense", "dense_seen"):
        truth = load_truth(folder / f"{name}.h5")
        train = references.load_train(folder / "sparse.h5", truth)
        for method, spread in (("vae", 0.6), ("gan", 0.3), ("ndiv", 0.05)):
            result, samples = evaluate.evaluate(truth, train, {method: Rows(spread)}, {"method": method}, seed=0)
            paths.append(evaluate.write_eval(tmp_path / f"{method}-{name}.json", result, samples))
            values[name] = result["rows"]["oracle"]["jsd"]
    report.write_report(paths, tmp_path / "report", figures=False)
    md = (tmp_path / "report" / "table1.md").read_text()
    assert "## rope\n" in md and "## rope — seen states (training states)" in md
    assert md.index("## rope\n") < md.index("# Seen states")
    assert md.count("ndiv beats the best baseline (gan) on JSD (action)") == 2  # the claims, once per table
    payload = json.loads((tmp_path / "report" / "table1.json").read_text())
    held, seen = payload["table"]["rope"], payload["seen"]["table"]["rope"]
    assert held["oracle"]["jsd"] == {"mean": values["dense"], "std": None, "count": 1}  # never averaged
    assert seen["oracle"]["jsd"] == {"mean": values["dense_seen"], "std": None, "count": 1}
    assert set(payload["seen"]) == {"table", "non_discriminative", "claims"}
    with open(tmp_path / "report" / "table1.csv") as handle:
        sets = {(r["state_set"], r["row"]) for r in csv.DictReader(handle)}
    assert ("held_out", "ndiv") in sets and ("seen", "ndiv") in sets


def cli(*args, cwd):
    tool = str(Path(sys.executable).parent / "ndiv-data")
    return subprocess.run([tool, *args], capture_output=True, text=True, cwd=cwd)


def test_cli_bad_seen_states_is_one_line_and_writes_nothing(tmp_path):
    cases = [(["generate", "rope", "--states", "4", "--seen-states", "5"], "exceeds the 4 training states"),
             (["generate", "rope", "--seen-states", "-1"], "--seen-states must be 0"),
             (["generate", "rope", "--seen-states", "2", "--shard", "0/2"], "does not combine with --shard")]
    for argv, message in cases:
        done = cli(*argv, "--out", str(tmp_path / "out"), cwd=tmp_path)
        lines = done.stderr.strip().splitlines()
        assert done.returncode != 0 and len(lines) == 1 and lines[0].startswith("ndiv-data: error: "), done.stderr
        assert message in lines[0] and not list(tmp_path.rglob("*.h5"))


def test_cli_ignores_seen_states_on_a_fixed_state_task_with_a_note(tmp_path):
    done = cli("generate", "ball", "--n", "40", "--dense-n", "40", "--image-size", "16", "--seen-states", "2",
               "--out", str(tmp_path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "--seen-states ignored" in done.stdout + done.stderr
    assert sorted(p.name for p in tmp_path.glob("*.h5")) == ["dense.h5", "sparse.h5"]
    with ndiv_data.open(tmp_path / "dense.h5") as ds:
        assert ds.file.attrs["state_set"] == "fixed"


TINY = {"hidden": 32, "feature_dim": 8, "latent_dim": 3, "ae_batch": 8, "samples_per_state": 8,
        "ae_steps": 5, "steps": 10}


def test_evaluate_run_on_seen_states_checks_the_runs_sparse_file(rope, tmp_path):
    import shutil

    from ndiv_train.train.fit import fit
    from ndiv_train.train.runs import plan_run

    folder = tmp_path / "data"
    shutil.copytree(rope / "one", folder)
    fit(plan_run(folder / "sparse.h5", tmp_path / "run", False, {"method": "ndiv", **TINY}), progress=False)
    result = evaluate.evaluate_run(tmp_path / "run", folder / "dense_seen.h5", tmp_path / "eval_seen.json")
    assert result["state_set"] == "seen" and result["num_states"] == K and "ndiv" in result["rows"]
    generate(GenerateRequest("rope", tmp_path / "other", dense=False, **(SMALL | {"seed": 4})))
    tool = str(Path(sys.executable).parent / "ndiv-train")
    done = subprocess.run([tool, "evaluate", "--run", str(tmp_path / "run"), "--dense", str(folder / "dense_seen.h5"),
                           "--sparse", str(tmp_path / "other" / "sparse.h5"), "--out", str(tmp_path / "bad.json")],
                          capture_output=True, text=True)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 1 and len(lines) == 1 and lines[0].startswith("ndiv-train: error: "), done.stderr
    assert "was not generated with the sparse file" in lines[0] and not (tmp_path / "bad.json").exists()
