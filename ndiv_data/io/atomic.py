"""Atomic file writes: everything a command writes appears whole at its final path or not at all.

    with atomic_write(path) as tmp:     # a hidden temporary file beside `path`: .NAME.tmp-PID
        write_the_file(tmp)             # any writer that takes a path (h5py, torch.save, open)
    # on success: fsync, os.replace onto `path`, fsync of the folder; on any exception (Ctrl-C
    # included) the temporary file is removed and `path` keeps what it held before

The temporary file lies in the target folder, so the rename never crosses a filesystem and is atomic
on POSIX: a reader, or a crash, sees the old file or the new one, never half of one.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


def temp_path(path: Path) -> Path:
    """The temporary name of `path` for this process: hidden, in the same folder."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def fsync_path(path: Path) -> None:
    """Flush a file's (or a folder's) data to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_write(path) -> Iterator[Path]:
    """Yield a temporary path to write; replace `path` with it when the block ends without an exception."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        yield tmp
        fsync_path(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:
        fsync_path(path.parent)  # the rename itself survives a power cut
    except OSError:
        pass  # some filesystems cannot fsync a folder; the replace has happened all the same


def write_text_atomic(path, text: str) -> Path:
    """Write `text` (UTF-8) to `path` atomically; return the path."""
    with atomic_write(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return Path(path)
