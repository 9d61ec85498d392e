"""Atomic file writes: everything a command writes appears whole at its final path or not at all.

    with atomic_write(path) as tmp:     # a hidden temporary file beside `path`: .NAME.tmp-PID
        write_the_file(tmp)             # any writer that takes a path (h5py, open)
    write_bytes_atomic(path, data)      # the same for content built in memory (npz, torch checkpoints)
    # on success: fsync, os.replace onto `path`, fsync of the folder; on any exception (Ctrl-C
    # included) the temporary file is removed and `path` keeps what it held before

The temporary file lies in the target folder, so the rename never crosses a filesystem and is atomic
on POSIX: a reader, or a crash, sees the old file or the new one, never half of one. A temporary left
by a killed process is removed by the next write into the same folder, once its pid is not alive
(a live writer's temporary is never touched). SIGINT and SIGTERM are held back while the block runs
(io/signals.py) and take effect right after it, before the rename. A full disk (ENOSPC, EDQUOT,
EFBIG) is one NdivError line; content built in memory is checked against the free space first.
"""
from __future__ import annotations

import errno
import os
import re
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from ndiv_data.errors import NdivError
from ndiv_data.io.signals import deferred_signals

DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
TEMP_PATTERN = re.compile(r"^\..+\.(?:tmp|rows)-(\d+)$")  # atomic temporaries and row spools (io/stream.py)
SPACE_MARGIN = 1 << 20  # bytes kept free beyond a file's size: the folder entry, the sidecar


def temp_path(path: Path) -> Path:
    """The temporary name of `path` for this process: hidden, in the same folder."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def pid_alive(pid: int) -> bool:
    """True when a process `pid` exists on this machine (signal 0 checks without sending anything)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    return True


def sweep_stale_temps(folder: Path) -> list[Path]:
    """Remove the `.NAME.tmp-PID` (and `.NAME.rows-PID`) files in `folder` whose process is gone; return them."""
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = TEMP_PATTERN.match(entry.name)
        if match and int(match.group(1)) != os.getpid() and not pid_alive(int(match.group(1))):
            try:
                shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
                removed.append(entry)
            except OSError:
                pass  # another sweeper got there first, or no permission: harmless
    return removed


def disk_full_error(exc: OSError, path: Path) -> NdivError | None:
    """The one-line error of a write that failed for lack of space, or None for other errors."""
    if exc.errno in DISK_FULL:
        return NdivError(f"cannot write {path}: {os.strerror(exc.errno)} (free some space; "
                         "files from before are unchanged)")
    return None


def check_free_space(folder: Path, size: int, path: Path | None = None) -> None:
    """Refuse, before writing, a file of `size` bytes that cannot fit in `folder`'s filesystem."""
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return  # unknown: the write itself reports a full disk
    if free < size + SPACE_MARGIN:
        raise NdivError(f"not enough disk space for {path or folder}: it needs {size / 1e6:.1f} MB, "
                        f"{free / 1e6:.1f} MB are free (files from before are unchanged)")


def fsync_path(path: Path) -> None:
    """Flush a file's (or a folder's) data to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_folder(folder: Path) -> None:
    try:
        fsync_path(folder)  # the rename itself survives a power cut
    except OSError:
        pass  # some filesystems cannot fsync a folder; the replace has happened all the same


@contextmanager
def atomic_write(path) -> Iterator[Path]:
    """Yield a temporary path to write; replace `path` with it when the block ends without an exception."""
    path = Path(path)
    sweep_stale_temps(path.parent)
    tmp = temp_path(path)
    try:
        with deferred_signals():
            yield tmp
            fsync_path(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        full = disk_full_error(exc, path)
        if full is not None:
            raise full from None
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_folder(path.parent)


def write_bytes_atomic(path, data: bytes) -> Path:
    """Write `data` to `path` atomically, after checking that it fits; return the path."""
    path = Path(path)
    check_free_space(path.parent, len(data), path)
    with atomic_write(path) as tmp:
        with open(tmp, "wb") as handle:
            handle.write(data)
    return path


def write_text_atomic(path, text: str) -> Path:
    """Write `text` (UTF-8) to `path` atomically; return the path."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def check_writable_folder(folder: Path) -> None:
    """Create `folder` if needed and make sure files can be written there, before any work starts."""
    if folder.exists() and not folder.is_dir():
        raise NdivError(f"output path exists and is not a folder: {folder}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NdivError(f"cannot create folder {folder}: {exc.strerror}") from None
    if not os.access(folder, os.W_OK):
        raise NdivError(f"folder is not writable: {folder}")
