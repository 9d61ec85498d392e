"""Fast reads of one-image chunks: the stored bytes straight from HDF5, inflated with zlib.

An image read through h5py costs ~30 us, of which inflating the chunk is ~15 us; the rest is h5py's
selection and filter machinery. For the layout our writer uses (uint8, one image per chunk,
shuffle + deflate + fletcher32, see io/schema.storage_options) the chunk can be decoded directly:
byte shuffle of 1-byte elements is the identity, and the zlib stream carries its own adler32
checksum of the decoded bytes, so a damaged chunk still fails loudly (the fletcher32 trailer is
not recomputed on this path). Any other layout, or a chunk stored with a filter skipped, is read
through h5py as usual.
"""
from __future__ import annotations

import zlib

import h5py
import numpy as np

SHUFFLE, DEFLATE, FLETCHER32 = h5py.h5z.FILTER_SHUFFLE, h5py.h5z.FILTER_DEFLATE, h5py.h5z.FILTER_FLETCHER32
# Filter pipelines (in HDF5's order of application on write) that this path decodes.
PIPELINES = {(DEFLATE,), (SHUFFLE, DEFLATE), (DEFLATE, FLETCHER32), (SHUFFLE, DEFLATE, FLETCHER32)}


def direct_reader(dset: h5py.Dataset):
    """A function row -> image array for `dset`, decoding chunks directly; None if the layout differs."""
    if dset.dtype != np.uint8 or dset.chunks != (1, *dset.shape[1:]):
        return None
    plist = dset.id.get_create_plist()
    filters = tuple(plist.get_filter(i)[0] for i in range(plist.get_nfilters()))
    if filters not in PIPELINES:
        return None
    trailer = 4 if FLETCHER32 in filters else 0
    shape, size, tail = dset.shape[1:], int(np.prod(dset.shape[1:])), (0,) * (dset.ndim - 1)
    read_chunk = dset.id.read_direct_chunk

    def read(row: int) -> np.ndarray:
        mask, raw = read_chunk((row, *tail))
        if mask:  # a filter was skipped for this chunk: let h5py apply the pipeline it recorded
            return dset[row]
        data = zlib.decompress(raw[: len(raw) - trailer])
        if len(data) != size:
            raise ValueError(f"chunk {row} decodes to {len(data)} bytes, expected {size}")
        return np.frombuffer(data, np.uint8).reshape(shape)

    return read
