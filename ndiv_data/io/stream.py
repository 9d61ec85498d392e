"""Row arrays written, copied and checked a slab at a time, so that memory does not grow with the file.

`Rows` is a row array that lives in other HDF5 files (a spool, shard files), as segments read in
order. `write_array` writes an ndarray or a `Rows` into a file with the storage options of
io/schema.py and returns its sha256, computed as the slabs go by. Slabs are whole HDF5 chunks
written in increasing order, so the file holds the same bytes as one write of the whole array, as
long as the writer closes each dataset when it always has (after the next array's data, before that
array's attribute: the order in which datasets flush their chunk caches is part of the file's layout). `Spool` is a scratch
file beside a target (zlib blocks, plain Python I/O) that receives sampled rows as they come, for
`write_array` to copy;
`dataset_sha256` reads a stored array back a slab at a time.
"""
from __future__ import annotations

import hashlib
import zlib
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ndiv_data.io import schema
from ndiv_data.io.checksums import array_sha256

SLAB_BYTES = 8 << 20  # about this much of an array is in memory at a time


def slab_rows(shape: tuple, dtype, chunk_rows: int = 1) -> int:
    """Rows per slab: a whole number of chunks (of `chunk_rows` rows), about SLAB_BYTES."""
    row_bytes = max(1, int(np.prod(shape[1:], dtype=np.int64)) * np.dtype(dtype).itemsize)
    return max(chunk_rows, (SLAB_BYTES // row_bytes) // chunk_rows * chunk_rows)


@dataclass(frozen=True)
class Segment:
    """Rows start..stop of the array `name` in the HDF5 file `path` (a shard file, a test's file)."""

    path: Path
    name: str
    start: int
    stop: int

    def pieces(self, rows: int):
        """The segment's rows in order, at most `rows` at a time."""
        with h5py.File(self.path, "r") as f:
            dset = f[self.name]
            for at in range(self.start, self.stop, rows):
                yield dset[at:min(at + rows, self.stop)]

    def stored_bytes(self) -> int:
        """The segment's share of its array's compressed bytes in the file."""
        with h5py.File(self.path, "r") as f:
            dset = f[self.name]
            return dset.id.get_storage_size() * (self.stop - self.start) // max(1, dset.shape[0])


@dataclass(frozen=True)
class SpoolSegment:
    """Rows start..stop of a spool's array: zlib blocks `blocks` ((offset, bytes, rows), in order) of
    the plain file `path`, decoded one block at a time."""

    path: Path
    blocks: tuple
    tail: tuple
    dtype: object
    start: int
    stop: int

    def pieces(self, rows: int):
        with open(self.path, "rb") as handle:
            for offset, size, count in self.blocks:
                handle.seek(offset)
                data = zlib.decompress(handle.read(size))
                yield np.frombuffer(data, self.dtype).reshape(count, *self.tail)

    def stored_bytes(self) -> int:
        """The segment's share of its zlib blocks."""
        rows = sum(count for _, _, count in self.blocks)
        return sum(size for _, size, _ in self.blocks) * (self.stop - self.start) // max(1, rows)


class Rows:
    """A row array stored elsewhere: `segments` (file, array, row range) concatenated in order."""

    def __init__(self, segments: list, tail: tuple, dtype):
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
            for piece in seg.pieces(rows):
                while len(piece):
                    take = min(len(piece), rows - have)
                    pending.append(piece[:take])
                    piece, have = piece[take:], have + take
                    if have == rows:
                        yield pending[0] if len(pending) == 1 else np.concatenate(pending)
                        pending, have = [], 0
        if have:
            yield np.concatenate(pending)

    def stored_bytes(self) -> int:
        """The compressed bytes of the rows where they are stored (shard files, a spool's zlib blocks)."""
        return sum(s.stored_bytes() for s in self.segments)

    def read(self) -> np.ndarray:
        """The whole array in memory (small arrays and tests only)."""
        parts = list(self.slabs(max(1, len(self))))
        return parts[0] if parts else np.zeros(self.shape, self.dtype)


def stored_size(arrays: dict) -> int:
    """About the bytes `arrays` (name -> ndarray or Rows) take in an HDF5 file: the compressed size of
    the Rows where they are stored now, the size of the ndarrays (small ones: states, splits)."""
    return sum(v.stored_bytes() if isinstance(v, Rows) else np.asarray(v).nbytes for v in arrays.values())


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
    """A scratch file of row arrays beside the file it feeds, filled in order by `append`.

    Each appended chunk of each array is one zlib block (level 1) written with plain Python I/O, so a
    full disk is an OSError like any other write (an HDF5 scratch file can crash its C library there).
    `specs`: name -> (per-row shape, dtype). The file is hidden, removed by `close`, and by the next run
    if a killed one left it; it lies beside its target, so it never crosses a filesystem.
    """

    def __init__(self, path, total: int, specs: dict):
        self.path, self.total, self.specs, self.filled = Path(path), int(total), dict(specs), 0
        self.path.unlink(missing_ok=True)
        self.handle = open(self.path, "wb")
        self.blocks = {name: [] for name in self.specs}

    def append(self, part: dict) -> None:
        rows = len(next(iter(part.values())))
        for name, (tail, dtype) in self.specs.items():
            blob = zlib.compress(np.ascontiguousarray(part[name], dtype=dtype).tobytes(), 1)
            self.blocks[name].append((self.handle.tell(), len(blob), rows))
            self.handle.write(blob)
        self.filled += rows

    def rows(self) -> dict:
        """name -> Rows over the spool; the spool must be full."""
        if self.filled != self.total:
            raise RuntimeError(f"spool holds {self.filled} of {self.total} rows")
        if self.handle:
            self.handle.close()  # complete: from here on it is only read
            self.handle = None
        return {name: Rows([SpoolSegment(self.path, tuple(self.blocks[name]), tuple(tail), np.dtype(dtype), 0,
                                         self.total)], tail, dtype)
                for name, (tail, dtype) in self.specs.items()}

    def close(self) -> None:
        if self.handle:
            self.handle.close()
            self.handle = None
        self.path.unlink(missing_ok=True)
