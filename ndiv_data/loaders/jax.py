"""JAX: batches as numpy arrays ready for jax.device_put, and a prefetch of batches onto a device.

jax is imported inside the functions only. Batches of one size (drop_last=True, the default) keep
a jitted step from recompiling on the last, shorter batch.
"""
from __future__ import annotations

import collections

from ndiv_data.errors import DatasetError
from ndiv_data.loaders.core import RowReader, make_options


def jax_batches(path, batch_size: int = 64, shuffle: bool = True, seed: int = 0, epochs: int = 1,
                drop_last: bool = True, **options):
    """An iterator of dicts of numpy arrays over `epochs` passes; each epoch shuffled anew.

    The file is opened and checked now, so a bad file fails here, not at the first batch.
    """
    reader = RowReader(path, make_options(**options))
    if batch_size <= 0 or epochs <= 0:
        raise DatasetError(f"batch_size and epochs must be positive, got {batch_size} and {epochs}")
    if drop_last and len(reader) < batch_size:
        raise DatasetError(f"{path}: {len(reader)} rows make no full batch of {batch_size} (pass drop_last=False)")

    def batches():
        for epoch in range(epochs):
            yield from reader.iter_batches(batch_size, shuffle, seed, epoch, drop_last)

    return batches()


def prefetch_to_device(batches, size: int = 2, device=None):
    """Put batches on `device` (default: JAX's first) `size` ahead: device_put is asynchronous, so
    the next batches copy while the current step computes."""
    import jax

    device = device or jax.devices()[0]
    queue = collections.deque()
    for batch in batches:
        queue.append(jax.device_put(batch, device))
        if len(queue) > size:
            yield queue.popleft()
    while queue:
        yield queue.popleft()
