"""Every HDF5 file ndiv writes is built in memory, then written to disk as plain bytes, atomically.

HDF5 reports a failed write from inside its C library: on a full disk it raises a bare OSError at
best and crashes the process at worst (a segfault in the file-close path). Building the file in
memory (the `core` driver, no backing store) keeps HDF5 away from the disk; the bytes it produced
are then checked against the free space and written by io/atomic.py, where a full disk is one
NdivError line and leaves nothing behind. The image is byte for byte what HDF5 writes to a file
(the same library, the same calls), so files stay byte-identical run to run. The cost is the
compressed file's size in memory for a moment; the rows themselves stream in (io/stream.py).
"""
from __future__ import annotations

import itertools
from pathlib import Path
from typing import Callable

import h5py

from ndiv_data.io.atomic import atomic_write, check_free_space
from ndiv_data.io.signals import deferred_signals

_names = itertools.count()


def h5_image(fill: Callable[[h5py.File], None]) -> bytes:
    """The bytes of the HDF5 file that `fill(f)` writes into a fresh, empty file."""
    with deferred_signals():
        f = h5py.File(f"ndiv-image-{next(_names)}.h5", "w", driver="core", backing_store=False)
        try:
            fill(f)
            f.flush()
            return f.id.get_file_image()
        finally:
            f.close()


def write_h5(path, fill: Callable[[h5py.File], None], verify: Callable[[Path], object] | None = None) -> Path:
    """Write the file `fill` builds to `path` atomically; `verify(tmp)` runs before it replaces anything."""
    path = Path(path)
    data = h5_image(fill)
    check_free_space(path.parent, len(data), path)
    with atomic_write(path) as tmp:
        with open(tmp, "wb") as handle:
            handle.write(data)
        if verify is not None:
            verify(tmp)  # inside the block: a file that fails never replaces `path`
    return path
