"""Generation: uniform valid samples, determinism, worker-count independence, file contents."""
from __future__ import annotations

import numpy as np

import ndiv_data
from ndiv_data.generate import GenerateRequest, build_kind, generate
from ndiv_data.io.checksums import file_sha256


def test_sparse_has_no_constraint_and_dense_labels_every_row(ball_dir):
    with ndiv_data.open(ball_dir / "sparse.h5") as sparse, ndiv_data.open(ball_dir / "dense.h5") as dense:
        assert not sparse.info.has_constraint and "constraint" not in sparse.file
        assert dense.info.has_constraint
        region = dense.constraint(0)
        np.testing.assert_array_equal(region.component(dense.array("action")), dense.array("constraint/component"))
        assert (region.component(sparse.array("action")) >= 0).all()
        assert sparse.info.num_samples == 300 and dense.info.num_samples == 1000
        assert len(np.unique(dense.array("constraint/component"))) == 5


def test_samples_are_uniform_over_the_valid_set(ball_dir):
    with ndiv_data.open(ball_dir / "dense.h5") as dense:
        region = dense.constraint(0)
        comp = dense.array("constraint/component")
        low, high = dense.info.action_low, dense.info.action_high
    grid = np.random.default_rng(0).uniform(low, high, size=(400_000, 2))
    c = region.component(grid)
    area_share = np.bincount(c[c >= 0], minlength=5) / (c >= 0).sum()
    sample_share = np.bincount(comp, minlength=5) / len(comp)
    assert np.abs(sample_share - area_share).max() < 0.05  # 1000 samples: sd of a share <= 0.016


def test_next_state_and_images_match_the_simulator(ball_dir):
    from ndiv_data.tasks import get_task

    with ndiv_data.open(ball_dir / "sparse.h5") as ds:
        task = get_task("ball", **ds.info.sim_params)
        action, nxt = ds.array("action")[:50], ds.array("next_state")[:50]
        images = ds.array("next_image")[:50]
    np.testing.assert_array_equal(task.simulate(np.zeros((50, 2), np.float32), action), nxt)
    np.testing.assert_array_equal(task.render(nxt, 32), images)


def test_same_seed_same_file_other_seed_other_samples(tmp_path):
    a = generate(GenerateRequest("ball", tmp_path / "a", n=100, dense_n=200, seed=5, image_size=16))
    b = generate(GenerateRequest("ball", tmp_path / "b", n=100, dense_n=200, seed=5, image_size=16))
    assert [file_sha256(p) for p in a] == [file_sha256(p) for p in b]  # byte-identical files
    _, other, _ = build_kind(GenerateRequest("ball", tmp_path / "c", n=100, seed=6, image_size=16), "sparse")
    with ndiv_data.open(a[0]) as ds:
        assert not np.array_equal(ds.array("action"), other["action"])


def test_worker_count_does_not_change_the_rows(tmp_path):
    req = GenerateRequest("ball", tmp_path, n=700, seed=9, image_size=16)
    _, one, _ = build_kind(req, "sparse")
    _, two, _ = build_kind(GenerateRequest("ball", tmp_path, n=700, seed=9, image_size=16, workers=2), "sparse")
    for name in one:
        np.testing.assert_array_equal(one[name], two[name], err_msg=name)


def test_splits_partition_rows(ball_dir):
    with ndiv_data.open(ball_dir / "sparse.h5") as ds:
        train, val = ds.split("train"), ds.split("val")
    assert len(val) == 30 and len(np.intersect1d(train, val)) == 0
    np.testing.assert_array_equal(np.sort(np.concatenate([train, val])), np.arange(300))
