"""A truncated, corrupted or foreign file: one DatasetError line from every loader, never garbage."""
from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

import ndiv_data
from ndiv_data.errors import DatasetError
from ndiv_data.loaders.core import RowReader, make_options


def read_all_torch(path, workers, **options):
    from ndiv_data.loaders.torch import torch_loader

    return list(torch_loader(path, batch_size=64, num_workers=workers, **options))


def read_all_jax(path, **options):
    from ndiv_data.loaders.jax import jax_batches

    return list(jax_batches(path, batch_size=64, drop_last=False, **options))


def read_all_tf(path, **options):
    from ndiv_data.loaders.tf import tf_dataset

    return list(tf_dataset(path, batch_size=64, **options))


def read_all_hf(path, **options):
    from ndiv_data.loaders.hf import hf_dataset

    return hf_dataset(path, keep_in_memory=True, cache_dir=str(path.parent / "hf-cache"), **options)


def read_all_reader(path, **options):
    reader = RowReader(path, make_options(**options))
    return list(reader.iter_batches(64))


LOADERS = {
    "reader": read_all_reader,
    "torch": lambda p, **o: read_all_torch(p, 0, **o),
    "torch-2-workers": lambda p, **o: read_all_torch(p, 2, **o),
    "jax": read_all_jax,
    "tf": read_all_tf,
    "hf": read_all_hf,
}


def flip_image_chunk(path, row: int) -> None:
    """Overwrite bytes inside the stored (compressed) chunk of next_image[row]."""
    with h5py.File(path, "r") as f:
        chunk = f["next_image"].id.get_chunk_info(row)
    with open(path, "r+b") as handle:
        handle.seek(chunk.byte_offset + chunk.size // 2)
        handle.write(b"\xff\x00\xff\x00")


@pytest.fixture()
def bad_files(ball_dir, tmp_path):
    good = ball_dir / "sparse.h5"
    files = {}
    files["truncated"] = tmp_path / "truncated.h5"
    files["truncated"].write_bytes(good.read_bytes()[: good.stat().st_size * 2 // 3])
    files["corrupt"] = tmp_path / "corrupt" / "sparse.h5"
    files["corrupt"].parent.mkdir()
    shutil.copy(good, files["corrupt"])
    shutil.copy(good.with_suffix(".json"), files["corrupt"].with_suffix(".json"))
    flip_image_chunk(files["corrupt"], 5)
    files["foreign-hdf5"] = tmp_path / "foreign.h5"
    with h5py.File(files["foreign-hdf5"], "w") as f:
        f["images"] = np.zeros((4, 8, 8, 3), np.uint8)
    files["not-hdf5"] = tmp_path / "notes.h5"
    files["not-hdf5"].write_text("just text\n")
    files["missing"] = tmp_path / "missing.h5"
    return files


@pytest.mark.parametrize("loader", sorted(LOADERS))
def test_every_loader_refuses_a_bad_file_with_one_line(loader, bad_files):
    for kind, path in bad_files.items():
        with pytest.raises(DatasetError) as err:
            LOADERS[loader](path)
        message = str(err.value)
        assert "\n" not in message and str(path) in message, (kind, message)


@pytest.mark.parametrize("loader", ["reader", "torch", "jax", "hf"])
def test_corruption_found_while_reading_is_a_dataset_error(loader, bad_files):
    """verify='none' skips the sha256 at open: the chunk's own checksum stops the read instead."""
    path = bad_files["corrupt"]
    with pytest.raises(DatasetError, match="corrupt") as err:
        LOADERS[loader](path, verify="none")
    assert "\n" not in str(err.value)


def test_corruption_found_in_a_worker_or_in_tf_names_the_dataset_error(bad_files):
    path = bad_files["corrupt"]
    with pytest.raises(DatasetError, match="is corrupt: reading next_image failed"):
        read_all_torch(path, 2, verify="none")  # torch re-raises the worker's exception type
    import tensorflow as tf

    with pytest.raises(tf.errors.OpError, match="DatasetError.*is corrupt: reading next_image failed"):
        read_all_tf(path, verify="none")


def test_the_numpy_reader_refuses_bad_files(bad_files):
    for kind in ("truncated", "foreign-hdf5", "not-hdf5", "missing"):
        with pytest.raises(DatasetError):
            ndiv_data.open(bad_files[kind])
