"""A folder that appears whole at its final path or not at all: written aside, then renamed into place.

    with atomic_folder(out) as tmp:      # a hidden folder beside `out`: .NAME.tmp-PID
        write_files_into(tmp)            # each file through io/atomic.py's atomic_write
    # on success: `out` (if any) moves aside, tmp is renamed to `out`, the old one is removed;
    # on any exception (Ctrl-C included) tmp is removed and `out` keeps what it held before

A folder cannot be swapped in one rename, so there is a moment when `out` is absent (between the
two renames), never one when it is half written.
"""
from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from ndiv_data.errors import NdivError
from ndiv_data.io.atomic import check_writable_folder, fsync_path, temp_path


@contextmanager
def atomic_folder(out) -> Iterator[Path]:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NdivError(f"output path exists and is not a folder: {out}")
    check_writable_folder(out.parent)
    for pattern in (f".{out.name}.tmp-*", f".{out.name}.old-*"):  # left by a killed run
        for stale in out.parent.glob(pattern):
            shutil.rmtree(stale, ignore_errors=True)
    tmp = temp_path(out)
    tmp.mkdir()
    try:
        yield tmp
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        fsync_path(out.parent)
    except OSError:
        pass  # some filesystems cannot fsync a folder; the rename has happened all the same
