"""Every HDF5 file ndiv writes goes to a temporary file through io/h5disk.py's driver, then replaces its path.

HDF5 reports a failed write from inside its C library: on a full disk it raises a bare OSError at
best and crashes the process at worst (a segfault in the file-close path). So HDF5 writes through a
file driver of ndiv's own (io/h5disk.py): the bytes go to the temporary file as HDF5 produces them,
and a write that fails is recorded there and never reported to HDF5, which closes the file cleanly;
the error is raised after that, and io/atomic.py turns a full disk into one NdivError line and
removes the temporary (nothing at `path` changes). A free-space check with the caller's estimate of
the file's size comes first. The driver declares the features of HDF5's default driver, so the
bytes are those HDF5 writes to a file itself, run to run. Memory does not grow with the file: the
rows stream in (io/stream.py) and out.

Where the driver cannot be registered (an HDF5 other than 1.14, see io/h5disk.py), the file is built
in memory with the `core` driver and written as plain bytes after an exact free-space check: the same
bytes and the same guarantees, at the cost of the compressed file's size in memory for a moment.
"""
from __future__ import annotations

import itertools
from pathlib import Path
from typing import Callable

import h5py

from ndiv_data.io import h5disk
from ndiv_data.io.atomic import atomic_write, check_free_space
from ndiv_data.io.signals import deferred_signals

_names = itertools.count()


def h5_image(fill: Callable[[h5py.File], None]) -> bytes:
    """The bytes of the HDF5 file that `fill(f)` writes into a fresh, empty file, built in memory."""
    with deferred_signals():
        f = h5py.File(f"ndiv-image-{next(_names)}.h5", "w", driver="core", backing_store=False)
        try:
            fill(f)
            f.flush()
            return f.id.get_file_image()
        finally:
            f.close()


def _write_through_driver(tmp: Path, fill: Callable[[h5py.File], None]) -> None:
    with h5disk.disk_file(tmp) as disk:
        try:
            with h5py.File(tmp, "w", driver=h5disk.DRIVER_NAME) as f:
                fill(f)
        finally:
            disk.raise_error()  # the first failed write, once HDF5 has closed the file: it explains anything else


def write_h5(path, fill: Callable[[h5py.File], None], verify: Callable[[Path], object] | None = None,
             size: int = 0) -> Path:
    """Write the file `fill` builds to `path` atomically; `verify(tmp)` runs before it replaces anything.

    `size`: the caller's estimate of the file's bytes, refused before a byte is written when it does
    not fit the free space (0: only the margin). A disk that fills up during the write is the same
    one-line error, and nothing at `path` changes.
    """
    path = Path(path)
    check_free_space(path.parent, size, path)
    if not h5disk.available():
        data = h5_image(fill)
        check_free_space(path.parent, len(data), path)
    with atomic_write(path) as tmp:  # SIGINT/SIGTERM are held back in the block (io/signals.py)
        if h5disk.available():
            _write_through_driver(tmp, fill)
        else:
            with open(tmp, "wb") as handle:
                handle.write(data)
        if verify is not None:
            verify(tmp)  # inside the block: a file that fails never replaces `path`
    return path
