"""Hugging Face `datasets`: our rows as a datasets.Dataset, and the features its own HDF5 loader needs.

`datasets.load_dataset("hdf5", ...)` infers one column per HDF5 array and insists that all have
the same length, so on our files (the states table and splits are shorter than the rows) it fails.
Given `hdf5_features(path)`, which names only the row-aligned arrays, it reads them as they are
(raw actions, no states joined). `hf_dataset` gives the full samples with our options.
datasets is imported inside the functions only.
"""
from __future__ import annotations

import numpy as np

from ndiv_data.errors import DatasetError
from ndiv_data.io import schema
from ndiv_data.io.checksums import file_sha256
from ndiv_data.loaders.core import RowReader, make_options


def _feature(shape: tuple, dtype):
    from datasets import Array2D, Array3D, List, Value

    dtype = np.dtype(dtype).name
    if len(shape) == 0:
        return Value(dtype)
    if len(shape) == 1:
        return List(Value(dtype), length=shape[0])
    return (Array2D if len(shape) == 2 else Array3D)(shape=tuple(shape), dtype=dtype)


def hdf5_features(path):
    """datasets.Features of the row-aligned arrays, for load_dataset("hdf5", features=...)."""
    from datasets import Features

    from ndiv_data.io.reader import NdivDataset

    with NdivDataset(path) as ds:
        return Features({name: _feature(ds[name].shape[1:], ds[name].dtype) for name in schema.ROW_ARRAYS})


def _examples(path: str, options: dict, digest: str):
    # `digest` is unused here but part of the arguments that datasets hashes into its cache key,
    # so a changed file never comes back from a stale cache.
    reader = RowReader(path, make_options(**options))
    for batch in reader.iter_batches(256, shuffle=False):
        for k in range(len(next(iter(batch.values())))):
            yield {name: value[k] for name, value in batch.items()}


def hf_dataset(path, cache_dir=None, keep_in_memory: bool = False, **options):
    """A datasets.Dataset of the samples (fields and options as in ndiv_data.loaders.core)."""
    from datasets import Dataset, Features

    reader = RowReader(path, make_options(**options))  # checks the file before datasets caches anything
    features = Features({name: _feature(shape, dtype) for name, (shape, dtype) in reader.signature().items()})
    kwargs = {"path": str(reader.path), "options": dict(vars(reader.options)), "digest": file_sha256(reader.path)}
    try:
        return Dataset.from_generator(
            _examples, features=features, gen_kwargs=kwargs, cache_dir=cache_dir, keep_in_memory=keep_in_memory
        )
    except Exception as exc:  # datasets wraps a failure of the generator in DatasetGenerationError
        cause = exc.__cause__ or exc.__context__
        if isinstance(cause, DatasetError):
            raise cause from None
        raise
