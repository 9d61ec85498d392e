"""A dataset folder changes as a whole: the files of one request are staged, verified, then committed.

    with dataset_transaction(out) as stage:    # OUT locked (io/locks.py); an interrupted commit finished first
        write_dataset(stage / "sparse.h5", ...)   # every file and its sidecar, verified, in the staging folder
        write_dataset(stage / "dense.h5", ...)
    # on success: the journal OUT/.ndiv-commit.json lists the staged files, each is os.replace'd into
    # OUT, the journal is removed; on any exception the staging folder goes and OUT is untouched

The staging folder, OUT/.ndiv-staging-PID, is on OUT's filesystem, so every rename is atomic. The
journal is written (atomically) only once every staged file is complete and verified: a process killed
between two renames leaves the journal behind, and the next writer or reader of the folder rolls the
commit forward before it does anything else, so the mixed pair (new sparse.h5, old dense.h5) never
outlives the interrupted process, and the staged files are never lost. Staging folders without a
journal belong to writers that died before committing; the next writer removes them.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from ndiv_data.errors import NdivError
from ndiv_data.io.atomic import fsync_folder, sweep_stale_temps, write_text_atomic
from ndiv_data.io.locks import hold_lock, is_locked
from ndiv_data.io.signals import deferred_signals

JOURNAL = ".ndiv-commit.json"
STAGING_PREFIX = ".ndiv-staging-"
SETTLE_WAIT_S = 10.0  # how long a reader waits for a live writer's commit (a few renames) to end


def _roll_forward(out: Path) -> None:
    """Finish the commit a journal describes (the caller holds the folder's lock)."""
    journal = out / JOURNAL
    try:
        body = json.loads(journal.read_text())
        stage, names = out / body["staging"], list(body["files"])
    except (OSError, ValueError, KeyError, TypeError):
        raise NdivError(f"{journal} is unreadable: the folder's last commit cannot be completed; "
                        "regenerate the dataset") from None
    with deferred_signals():
        for name in names:
            if (stage / name).exists():
                os.replace(stage / name, out / name)
        fsync_folder(out)
        journal.unlink()
        fsync_folder(out)
    shutil.rmtree(stage, ignore_errors=True)


def _clear_stale_staging(out: Path) -> None:
    for entry in out.glob(f"{STAGING_PREFIX}*"):
        shutil.rmtree(entry, ignore_errors=True)  # under the lock, no live writer owns one


def commit_staged(out: Path, stage: Path) -> list[Path]:
    """Move every file of `stage` into `out` together, through the journal; return the final paths."""
    names = sorted(p.name for p in stage.iterdir() if p.is_file())
    write_text_atomic(out / JOURNAL, json.dumps({"staging": stage.name, "files": names}, indent=1) + "\n")
    _roll_forward(out)
    return [out / name for name in names]


@contextmanager
def dataset_transaction(out) -> Iterator[Path]:
    """Lock `out`, finish an interrupted commit, yield an empty staging folder; commit it when the block ends."""
    out = Path(out)
    with hold_lock(out, f"dataset folder {out}"):
        if (out / JOURNAL).exists():
            _roll_forward(out)
        _clear_stale_staging(out)
        sweep_stale_temps(out)
        stage = out / f"{STAGING_PREFIX}{os.getpid()}"
        try:
            stage.mkdir()
        except OSError as exc:
            raise NdivError(f"cannot create the staging folder {stage}: {exc.strerror}") from None
        try:
            yield stage
            commit_staged(out, stage)
        finally:
            if not (out / JOURNAL).exists():  # a journal left by a failed rename is rolled forward later
                shutil.rmtree(stage, ignore_errors=True)


def settle(folder) -> None:
    """Before reading a dataset folder: complete a commit that a killed writer left half done.

    A live writer's commit (a few renames) is waited for; without write access the error says so.
    """
    folder = Path(folder)
    journal = folder / JOURNAL
    deadline = time.monotonic() + SETTLE_WAIT_S
    while journal.exists():
        if not is_locked(folder):
            if not os.access(folder, os.W_OK):
                raise NdivError(f"{folder} holds an interrupted commit ({JOURNAL}) and is not writable here: "
                                "complete it by running any ndiv-data writer on it with write access")
            try:
                with hold_lock(folder, f"dataset folder {folder}"):
                    if journal.exists():
                        _roll_forward(folder)
                return
            except NdivError:
                pass  # a writer took the lock meanwhile: wait for it as for any live commit
        if time.monotonic() > deadline:
            raise NdivError(f"{folder} is being committed by another process for over {SETTLE_WAIT_S:.0f} s: try again")
        time.sleep(0.05)
