"""The framework-free reader under every loader: values, options, splits, and import isolation."""
from __future__ import annotations

import pickle
import subprocess
import sys

import h5py
import numpy as np
import pytest

import ndiv_data
from ndiv_data.errors import DatasetError
from ndiv_data.loaders.core import FIELDS, RowReader, make_options


def raw_rows(path, rows):
    """The samples at `rows`, straight from h5py, physical units."""
    with h5py.File(path, "r") as f:
        sidx = f["state_index"][()][rows]
        return {
            "state": f["states/state"][()][sidx],
            "state_image": f["states/image"][()][sidx],
            "action": f["action"][()][rows],
            "next_state": f["next_state"][()][rows],
            "next_image": f["next_image"][()][rows],
            "state_index": sidx,
            "row": np.asarray(rows),
        }


def test_importing_ndiv_data_and_its_loaders_imports_no_framework():
    code = (
        "import sys, ndiv_data, ndiv_data.loaders, ndiv_data.loaders.torch, ndiv_data.loaders.jax, "
        "ndiv_data.loaders.tf, ndiv_data.loaders.hf, ndiv_data.io.card\n"
        "bad = [m for m in ('torch', 'jax', 'tensorflow', 'datasets') if m in sys.modules]\n"
        "print(bad)\nsys.exit(1 if bad else 0)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


def test_samples_match_the_file_and_actions_are_normalised(ball_dir):
    path = ball_dir / "sparse.h5"
    reader = RowReader(path)
    ds = ndiv_data.open(path)
    positions = [0, 7, len(reader) - 1]
    got = reader.batch(positions)
    want = raw_rows(path, positions)
    for name in FIELDS:
        if name == "action":
            np.testing.assert_allclose(got[name], ds.normalize_action(want[name]), atol=1e-6)
            np.testing.assert_allclose(ds.denormalize_action(got[name]), want[name], atol=1e-6)
        else:
            np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    assert got["action"].min() >= -1.0 and got["action"].max() <= 1.0
    one = reader.sample(7)
    np.testing.assert_array_equal(one["next_image"], want["next_image"][1])
    assert one["row"].shape == () and int(one["row"]) == 7


def test_image_layout_and_dtype_on_request(ball_dir):
    path = ball_dir / "sparse.h5"
    hwc = RowReader(path).batch([3, 4])["next_image"]
    chw = RowReader(path, make_options(image_layout="CHW", image_dtype="float32")).batch([3, 4])
    assert chw["next_image"].shape == (2, 3, *hwc.shape[1:3]) and chw["next_image"].dtype == np.float32
    assert chw["next_image"].flags.c_contiguous
    np.testing.assert_allclose(chw["next_image"], np.moveaxis(hwc, -1, 1) / 255.0, atol=1e-7)
    assert chw["state_image"].shape == chw["next_image"].shape
    physical = RowReader(path, make_options(normalize_actions=False)).batch([3])["action"]
    np.testing.assert_array_equal(physical, raw_rows(path, [3])["action"])


def test_splits_partition_the_rows_and_in_memory_equals_lazy(ball_dir):
    path = ball_dir / "sparse.h5"
    train = RowReader(path, make_options(split="train"))
    val = RowReader(path, make_options(split="val", in_memory=True))
    with ndiv_data.open(path) as ds:
        np.testing.assert_array_equal(train.rows, ds.split("train"))
        assert len(train) + len(val) == ds.info.num_samples
    lazy = RowReader(path, make_options(split="val"))
    a, b = lazy.batch(np.arange(len(val))), val.batch(np.arange(len(val)))
    for name in FIELDS:
        np.testing.assert_array_equal(a[name], b[name])
    with pytest.raises(DatasetError, match="no split"):
        RowReader(ball_dir / "dense.h5", make_options(split="train"))


def test_batches_cover_every_row_once_and_each_epoch_reshuffles(ball_dir):
    reader = RowReader(ball_dir / "dense.h5", make_options(fields=("row",)))
    epoch0 = np.concatenate([b["row"] for b in reader.iter_batches(64, seed=1, epoch=0)])
    epoch1 = np.concatenate([b["row"] for b in reader.iter_batches(64, seed=1, epoch=1)])
    again = np.concatenate([b["row"] for b in reader.iter_batches(64, seed=1, epoch=0)])
    assert sorted(epoch0) == list(range(len(reader))) == sorted(epoch1)
    assert not np.array_equal(epoch0, epoch1) and np.array_equal(epoch0, again)
    sizes = [len(b["row"]) for b in reader.iter_batches(64, drop_last=True)]
    assert set(sizes) == {64} and len(sizes) == len(reader) // 64


def test_bad_options_are_one_line_errors(ball_dir):
    for bad in ({"fields": ["colour"]}, {"image_layout": "NCHW"}, {"image_dtype": "float16"},
                {"split": "test"}, {"verify": "maybe"}, {"shuffle_buffer": 3}):
        with pytest.raises(DatasetError) as err:
            make_options(**bad)
        assert "\n" not in str(err.value)


def test_pickled_reader_carries_no_open_handle(ball_dir):
    reader = RowReader(ball_dir / "sparse.h5")
    before = reader.batch([5])["next_image"]  # opens the handle in this process
    assert reader._handle is not None
    clone = pickle.loads(pickle.dumps(reader))
    assert clone._handle is None
    np.testing.assert_array_equal(clone.batch([5])["next_image"], before)


def test_a_new_process_opens_its_own_handle(ball_dir, monkeypatch):
    """The handle is keyed by pid: a forked worker never reads through its parent's (pytorch#11887)."""
    import ndiv_data.loaders.core as core

    reader = RowReader(ball_dir / "sparse.h5")
    reader._image_dataset()
    first = reader._handle
    reader._image_dataset()
    assert reader._handle is first  # same process: reused
    real_pid = core.os.getpid()
    monkeypatch.setattr(core.os, "getpid", lambda: real_pid + 1)
    reader._image_dataset()
    assert reader._handle is not first and reader._pid == real_pid + 1


def test_close_releases_the_handle_and_a_later_read_reopens(ball_dir):
    reader = RowReader(ball_dir / "sparse.h5")
    before = reader.batch([2])["next_image"]
    handle = reader._handle
    reader.close()
    assert not handle  # an h5py File is falsy once closed
    np.testing.assert_array_equal(reader.batch([2])["next_image"], before)
