"""JAX, TensorFlow and Hugging Face datasets, run for real on a small file (CPU builds)."""
from __future__ import annotations

import numpy as np
import pytest

from ndiv_data.errors import DatasetError
from ndiv_data.loaders.core import RowReader, make_options


def reference(path, **options):
    reader = RowReader(path, make_options(**options))
    return reader.batch(np.arange(len(reader)))


def concat(batches, to_numpy=np.asarray) -> dict:
    return {k: np.concatenate([to_numpy(b[k]) for b in batches]) for k in batches[0]}


def test_jax_batches_feed_a_jitted_step(ball_dir):
    import jax
    import jax.numpy as jnp

    from ndiv_data.loaders.jax import jax_batches, prefetch_to_device

    path = ball_dir / "sparse.h5"
    batches = list(jax_batches(path, batch_size=32, split="train", image_dtype="float32", epochs=2))
    n_train = len(RowReader(path, make_options(split="train")))
    assert len(batches) == 2 * (n_train // 32) and all(b["action"].shape == (32, 2) for b in batches)
    first_epoch = concat(batches[: n_train // 32])
    want = reference(path, image_dtype="float32")  # every row, indexed by row number
    assert set(first_epoch["row"]) <= set(RowReader(path, make_options(split="train")).rows)
    for name, value in first_epoch.items():
        np.testing.assert_array_equal(value, want[name][first_epoch["row"]], err_msg=name)

    @jax.jit
    def step(w, batch):  # least squares from the state and action to the next state
        x = jnp.concatenate([batch["state"], batch["action"]], axis=1)
        loss = lambda w: jnp.mean((x @ w - batch["next_state"]) ** 2)
        value, grad = jax.value_and_grad(loss)(w)
        return w - 0.1 * grad, value

    w = jnp.zeros((4, 2))
    losses = []
    for batch in prefetch_to_device(jax_batches(path, batch_size=32, fields=("state", "action", "next_state"), epochs=3)):
        assert isinstance(batch["action"], jax.Array)
        w, value = step(w, batch)
        losses.append(float(value))
    assert np.mean(losses[-5:]) < np.mean(losses[:5])
    with pytest.raises(DatasetError, match="no full batch"):
        jax_batches(path, batch_size=10_000)


def test_tf_dataset_from_generator_and_from_slices(ball_dir):
    import tensorflow as tf

    from ndiv_data.loaders.tf import tf_dataset

    path = ball_dir / "dense.h5"
    want = reference(path, image_layout="CHW")
    lazy = tf_dataset(path, batch_size=128, image_layout="CHW", seed=2)
    spec = lazy.element_spec
    assert spec["next_image"].shape.as_list() == [None, *want["next_image"].shape[1:]]
    assert spec["next_image"].dtype == tf.uint8 and spec["action"].dtype == tf.float32
    epochs = [concat(list(lazy), lambda t: t.numpy()) for _ in range(2)]
    assert not np.array_equal(epochs[0]["row"], epochs[1]["row"])  # each pass reshuffles
    for got in epochs:
        for name, value in got.items():
            np.testing.assert_array_equal(value, want[name][got["row"]], err_msg=name)
    fixed = tf_dataset(path, batch_size=128, drop_last=True, fields=("row",))
    assert fixed.element_spec["row"].shape.as_list() == [128]
    sliced = tf_dataset(path, batch_size=100, in_memory=True, shuffle=False, image_layout="CHW")
    got = concat(list(sliced), lambda t: t.numpy())
    for name, value in got.items():
        np.testing.assert_array_equal(value, want[name], err_msg=name)


def test_hf_dataset_and_the_hdf5_builder(ball_dir, tmp_path):
    import datasets

    from ndiv_data.loaders.hf import hdf5_features, hf_dataset

    path = ball_dir / "sparse.h5"
    ds = hf_dataset(path, cache_dir=str(tmp_path), split="val", image_layout="CHW")
    want = reference(path, split="val", image_layout="CHW")
    assert isinstance(ds, datasets.Dataset) and len(ds) == len(want["row"])
    got = ds.with_format("numpy")[:]
    for name, value in got.items():
        np.testing.assert_array_equal(value, want[name], err_msg=name)  # values; numpy format widens ints
    # The one-line alternative: HF's own HDF5 builder, told which arrays are the rows.
    raw = datasets.load_dataset("hdf5", data_files=str(path), features=hdf5_features(path), split="train",
                                cache_dir=str(tmp_path))
    rows = raw.with_format("numpy")[:]
    physical = reference(path, normalize_actions=False)
    for name in ("action", "next_state", "next_image", "state_index"):
        np.testing.assert_array_equal(rows[name], physical[name], err_msg=name)
    # Without the features it infers a column per array and trips on the shorter states table.
    with pytest.raises(Exception):
        datasets.load_dataset("hdf5", data_files=str(path), split="train", cache_dir=str(tmp_path / "plain"))
