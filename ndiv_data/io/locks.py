"""One writer at a time: an exclusive flock on the folder itself, held for the whole write.

A dataset folder (generate, merge) and a run folder (fit) are locked this way. The kernel drops a
flock when its holder dies (SIGKILL included), so a lock never outlives its process and needs no
cleanup, and locking the folder adds no file to it. The holder leaves an empty marker
`.ndiv-writer-PID` while it holds the lock, so that a second writer is refused in one line that
names it; a marker of a process that is gone is removed by the next holder.
"""
from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from ndiv_data.errors import NdivError
from ndiv_data.io.atomic import pid_alive

MARKER = ".ndiv-writer-"


def _holders(folder: Path) -> list[int]:
    pids = []
    for entry in folder.glob(f"{MARKER}*"):
        suffix = entry.name[len(MARKER):]
        if suffix.isdigit():
            pids.append(int(suffix)) if pid_alive(int(suffix)) else entry.unlink(missing_ok=True)
    return pids


@contextmanager
def hold_lock(folder, what: str) -> Iterator[None]:
    """Hold the exclusive lock of `folder` for the block; `what` names the locked thing in errors."""
    folder = Path(folder)
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as exc:
        raise NdivError(f"cannot lock {what} ({folder}: {exc.strerror})") from None
    marker = folder / f"{MARKER}{os.getpid()}"
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = ", ".join(f"pid {p}" for p in _holders(folder)) or "another process"
            raise NdivError(f"{what} is being written by {holder}: wait for it to finish, "
                            "or choose another folder") from None
        _holders(folder)  # removes the markers of writers that died
        try:
            marker.touch()
        except OSError:
            pass  # the lock holds without its marker; a refused writer then names no pid
        yield
    finally:
        marker.unlink(missing_ok=True)
        os.close(fd)  # closing the descriptor releases the lock


def is_locked(folder) -> bool:
    """True when a live process holds the lock of `folder` (a probe: the lock is not kept)."""
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
