"""Row arrays written, copied and checked a slab at a time, so that memory does not grow with the file.

`Rows` is a row array that lives in other HDF5 files (a spool, shard files), as segments read in
order. `write_array` writes an ndarray or a `Rows` into a file with the storage options of
io/schema.py and returns its sha256, computed as the slabs go by. Slabs are whole HDF5 chunks
written in increasing order, so the file holds the same bytes as one write of the whole array, as
long as the writer closes each dataset when it always has (after the next array's data, before that
array's attribute: the order in which datasets flush their chunk caches is part of the file's layout). `Spool` is a scratch
file beside a target that receives sampled rows as they come, for `write_array` to copy;
`dataset_sha256` reads a stored array back a slab at a time.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ndiv_data.io import schema
from ndiv_data.io.checksums import array_sha256

SLAB_BYTES = 8 << 20  # about this much of an array is in memory at a time
SPOOL_ROWS_PER_CHUNK = 64


def slab_rows(shape: tuple, dtype, chunk_rows: int = 1) -> int:
    """Rows per slab: a whole number of chunks (of `chunk_rows` rows), about SLAB_BYTES."""
    row_bytes = max(1, int(np.prod(shape[1:], dtype=np.int64)) * np.dtype(dtype).itemsize)
    return max(chunk_rows, (SLAB_BYTES // row_bytes) // chunk_rows * chunk_rows)


@dataclass(frozen=True)
class Segment:
    path: Path
    name: str
    start: int
    stop: int


class Rows:
    """A row array stored elsewhere: `segments` (file, array, row range) concatenated in order."""

    def __init__(self, segments: list[Segment], tail: tuple, dtype):
        self.segments, self.tail, self.dtype = list(segments), tuple(tail), np.dtype(dtype)
        self.shape = (sum(s.stop - s.start for s in self.segments), *self.tail)
        self.ndim = len(self.shape)

    def __len__(self) -> int:
        return self.shape[0]

    @classmethod
    def concat(cls, parts: list[Rows]) -> Rows:
        return cls([s for p in parts for s in p.segments], parts[0].tail, parts[0].dtype)

    def slabs(self, rows: int):
        """Consecutive pieces of exactly `rows` rows (the last one shorter), read a segment at a time."""
        pending, have = [], 0
        for seg in self.segments:
            with h5py.File(seg.path, "r") as f:
                dset, at = f[seg.name], seg.start
                while at < seg.stop:
                    take = min(seg.stop - at, rows - have)
                    pending.append(dset[at:at + take])
                    have, at = have + take, at + take
                    if have == rows:
                        yield pending[0] if len(pending) == 1 else np.concatenate(pending)
                        pending, have = [], 0
        if have:
            yield np.concatenate(pending)

    def read(self) -> np.ndarray:
        """The whole array in memory (small arrays and tests only)."""
        parts = list(self.slabs(max(1, len(self))))
        return parts[0] if parts else np.zeros(self.shape, self.dtype)


def write_array(group: h5py.Group, name: str, value) -> tuple[h5py.Dataset, str]:
    """Write `value` (ndarray or Rows) as `name` with its storage options; return (dataset, its sha256).

    The caller sets the `sha256` attribute, after letting go of the previous array's dataset, so that
    the file's bytes are those of the writer before slabs existed:

        for name in sorted(arrays):
            dset, digest = write_array(f, name, arrays[name])  # the previous dataset closes here
            dset.attrs[schema.CHECKSUM_ATTR] = digest
    """
    if not isinstance(value, Rows):
        array = np.asarray(value)
        return group.create_dataset(name, data=array, **schema.storage_options(name, array.shape)), array_sha256(array)
    options = schema.storage_options(name, value.shape)
    dset = group.create_dataset(name, shape=value.shape, dtype=value.dtype, **options)
    digest, at = hashlib.sha256(), 0
    chunk_rows = options["chunks"][0] if "chunks" in options else 1
    for slab in value.slabs(slab_rows(value.shape, value.dtype, chunk_rows)):
        slab = np.ascontiguousarray(slab, dtype=value.dtype)
        dset[at:at + len(slab)] = slab
        digest.update(memoryview(slab).cast("B"))
        at += len(slab)
    return dset, digest.hexdigest()


def dataset_slabs(dset: h5py.Dataset):
    """A stored array read back in slabs of whole chunks (the whole array when it is small or scalar)."""
    if dset.ndim == 0 or dset.shape[0] == 0 or dset.nbytes <= SLAB_BYTES:
        yield dset[()]
        return
    step = slab_rows(dset.shape, dset.dtype, dset.chunks[0] if dset.chunks else 1)
    for start in range(0, dset.shape[0], step):
        yield dset[start:start + step]


def dataset_sha256(dset: h5py.Dataset, each=None) -> str:
    """sha256 of a stored array's C-order bytes, read a slab at a time; `each(slab)` sees every slab."""
    digest = hashlib.sha256()
    for slab in dataset_slabs(dset):
        slab = np.ascontiguousarray(slab)
        digest.update(memoryview(slab).cast("B") if slab.size else b"")
        if each is not None:
            each(slab)
    return digest.hexdigest()


class Spool:
    """A scratch HDF5 file of row arrays, allocated at full size and filled in order by `append`.

    `specs`: name -> (per-row shape, dtype). It lies beside the file it feeds (hidden, removed by
    `close`, and by the next run if a killed one left it), so it never crosses a filesystem.
    """

    def __init__(self, path, total: int, specs: dict):
        self.path, self.total, self.specs, self.filled = Path(path), int(total), dict(specs), 0
        self.path.unlink(missing_ok=True)
        self.file = h5py.File(self.path, "w")
        for name, (tail, dtype) in self.specs.items():
            shape = (self.total, *tail)
            chunks = (min(self.total, SPOOL_ROWS_PER_CHUNK), *tail) if self.total else None
            self.file.create_dataset(name, shape=shape, dtype=dtype, chunks=chunks,
                                     compression="lzf" if self.total else None)

    def append(self, part: dict) -> None:
        rows = len(next(iter(part.values())))
        for name in self.specs:
            self.file[name][self.filled:self.filled + rows] = part[name]
        self.filled += rows

    def rows(self) -> dict:
        """name -> Rows over the spool; the spool must be full."""
        if self.filled != self.total:
            raise RuntimeError(f"spool holds {self.filled} of {self.total} rows")
        if self.file:
            self.file.close()  # complete: from here on it is only read
            self.file = None
        return {name: Rows([Segment(self.path, name, 0, self.total)], tail, dtype)
                for name, (tail, dtype) in self.specs.items()}

    def close(self) -> None:
        if self.file:
            self.file.close()
            self.file = None
        self.path.unlink(missing_ok=True)
