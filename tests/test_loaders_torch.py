"""The PyTorch Dataset and DataLoader: values, workers (fork and spawn), pinning, in-memory mode."""
from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, Dataset

from ndiv_data.loaders.core import RowReader, make_options
from ndiv_data.loaders.torch import torch_dataset, torch_loader


def reference(path, **options):
    reader = RowReader(path, make_options(**options))
    return reader.batch(np.arange(len(reader)))


def gather(loader) -> dict:
    batches = list(loader)
    return {k: torch.cat([b[k] for b in batches]).numpy() for k in batches[0]}


def test_dataset_items_are_tensors_equal_to_the_file(ball_dir):
    path = ball_dir / "sparse.h5"
    ds = torch_dataset(path, split="train", image_layout="CHW", image_dtype="float32")
    assert isinstance(ds, Dataset) and len(ds) == len(RowReader(path, make_options(split="train")))
    want = reference(path, split="train", image_layout="CHW", image_dtype="float32")
    item = ds[3]
    for name, value in item.items():
        assert isinstance(value, torch.Tensor)
        np.testing.assert_array_equal(value.numpy(), want[name][3], err_msg=name)
    assert item["next_image"].shape[0] == 3 and item["next_image"].dtype == torch.float32


def test_loader_with_two_persistent_workers_reads_every_row_correctly(ball_dir):
    path = ball_dir / "dense.h5"
    want = reference(path)
    ds = torch_dataset(path)
    ds[0]  # open the h5py handle in the parent before the workers fork (pytorch#11887)
    assert ds.reader._handle is not None
    loader = torch_loader(path, batch_size=32, shuffle=True, num_workers=2, pin_memory=True)
    assert loader.persistent_workers and loader.num_workers == 2
    for _ in range(2):  # the second epoch reuses the persistent workers
        got = gather(loader)
        order = got["row"]
        assert sorted(order) == list(range(len(want["row"])))
        for name, value in got.items():
            np.testing.assert_array_equal(value, want[name][order], err_msg=name)
    assert got["next_image"].dtype == np.uint8


def test_default_dataloader_and_collate_work_on_the_dataset(ball_dir):
    """Plain DataLoader(ds, batch_size=...) with its default collate, after a fork with the handle open."""
    path = ball_dir / "sparse.h5"
    ds = torch_dataset(path, fields=("next_image", "row"), image_layout="CHW")
    ds[1]
    got = gather(DataLoader(ds, batch_size=16, num_workers=2))
    want = reference(path, fields=("next_image", "row"), image_layout="CHW")
    np.testing.assert_array_equal(got["next_image"], want["next_image"])


def test_dataset_pickles_for_spawned_workers(ball_dir):
    path = ball_dir / "sparse.h5"
    ds = torch_dataset(path, split="val", in_memory=True)
    clone = pickle.loads(pickle.dumps(ds))
    assert isinstance(clone, Dataset) and clone.reader._handle is None
    loader = DataLoader(torch_dataset(path, split="val"), batch_size=8, num_workers=1, multiprocessing_context="spawn")
    got = gather(loader)
    want = reference(path, split="val")
    for name, value in got.items():
        np.testing.assert_array_equal(value, want[name], err_msg=name)


def test_in_memory_equals_lazy_and_shuffle_follows_the_seed(ball_dir):
    path = ball_dir / "sparse.h5"
    lazy = gather(torch_loader(path, batch_size=50, num_workers=0, seed=4))
    again = gather(torch_loader(path, batch_size=50, num_workers=0, seed=4))
    memory = gather(torch_loader(path, batch_size=50, num_workers=0, seed=4, in_memory=True))
    for name in lazy:
        np.testing.assert_array_equal(lazy[name], memory[name])
        np.testing.assert_array_equal(lazy[name], again[name])
    assert not np.array_equal(lazy["row"], np.sort(lazy["row"]))
    with pytest.raises(Exception, match="batch_size"):
        torch_loader(path, batch_size=0)
