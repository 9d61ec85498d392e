"""TensorFlow: a tf.data.Dataset of batches, from a generator with an exact output_signature, or
from tensor slices when the file is read into memory.

tensorflow is imported inside the function only.
"""
from __future__ import annotations

import itertools

import numpy as np

from ndiv_data.errors import DatasetError
from ndiv_data.loaders.core import RowReader, make_options


def tf_dataset(path, batch_size: int = 64, shuffle: bool = True, seed: int = 0, drop_last: bool = False,
               from_slices: bool | None = None, **options):
    """A batched, prefetched tf.data.Dataset of dicts (see ndiv_data.loaders.core.FIELDS).

    from_slices (default: the in_memory option) builds it from tensors in RAM; otherwise a
    generator reads the file lazily, and each pass over the dataset is shuffled anew.
    """
    import tensorflow as tf

    reader = RowReader(path, make_options(**options))
    if batch_size <= 0:
        raise DatasetError(f"batch_size must be positive, got {batch_size}")
    if from_slices is None:
        from_slices = reader.options.in_memory
    if from_slices:
        ds = tf.data.Dataset.from_tensor_slices(reader.batch(np.arange(len(reader))))
        if shuffle:
            ds = ds.shuffle(len(reader), seed=seed, reshuffle_each_iteration=True)
        return ds.batch(batch_size, drop_remainder=drop_last).prefetch(tf.data.AUTOTUNE)
    epochs = itertools.count()

    def generate():
        yield from reader.iter_batches(batch_size, shuffle, seed, next(epochs), drop_last)

    rows = batch_size if drop_last else None
    signature = {
        name: tf.TensorSpec((rows, *shape), tf.as_dtype(dtype), name=name)
        for name, (shape, dtype) in reader.signature().items()
    }
    return tf.data.Dataset.from_generator(generate, output_signature=signature).prefetch(tf.data.AUTOTUNE)
