"""Faults of the dataset commands: a kill between two renames, a full disk, Ctrl-C and SIGTERM during
an HDF5 write, killed and interrupted workers, two writers, corrupt files. Each ends in one error line,
a non-zero exit, no traceback, nothing lost and nothing left over (tests/faults.py)."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading

import h5py
import numpy as np
import pytest

from ndiv_cli.common import run as run_cli
from ndiv_cli.data import app
from ndiv_data.errors import NdivError
from ndiv_data.generate import GenerateRequest, generate
from ndiv_data.io import atomic
from ndiv_data.io.checksums import array_sha256
from ndiv_data.io.locks import hold_lock
from tests.faults import assert_one_error_line, children, leftovers, reseal, run, snapshot, start, wait_for

SMALL = dict(n=60, dense_n=100, image_size=16)
ARGS = ["--n", "60", "--dense-n", "100", "--image-size", "16"]


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    """Complete folders of one small ball request with seeds 0 and 1 (what a regeneration must equal)."""
    base = tmp_path_factory.mktemp("seeds")
    for seed in (0, 1):
        generate(GenerateRequest("ball", base / f"s{seed}", seed=seed, **SMALL))
    return base


@pytest.fixture
def folder(seeds, tmp_path):
    """A dataset folder holding the seed-1 files, to be regenerated with seed 0."""
    shutil.copytree(seeds / "s1", tmp_path / "out")
    return tmp_path / "out"


def cli(argv, capsys):
    code = run_cli(app, "ndiv-data", [str(a) for a in argv])
    return code, capsys.readouterr().err


KILL_AFTER_FIRST_RENAME = """
import os, signal
from pathlib import Path
import ndiv_data.io.commit as commit
real = os.replace
def replace(src, dst):
    real(src, dst)
    if '.ndiv-staging-' in str(src) and '.ndiv-staging-' not in str(dst) and Path(dst).name == 'dense.h5':
        os.kill(os.getpid(), signal.SIGKILL)  # between the renames of one commit
commit.os.replace = replace
"""


def test_a_kill_between_two_renames_is_rolled_forward_by_the_next_reader(folder, seeds, capsys):
    proc = start("ndiv-data", "generate", "ball", *ARGS, "--seed", "0", "--out", folder, code=KILL_AFTER_FIRST_RENAME)
    proc.communicate(timeout=120)
    assert proc.returncode == -signal.SIGKILL
    assert (folder / ".ndiv-commit.json").exists()  # the mixed pair is on disk, and so is the journal
    code, err = cli(["validate", folder / "sparse.h5"], capsys)
    assert code == 0, err
    assert snapshot(folder) == snapshot(seeds / "s0")  # the whole new request, byte-identical
    assert leftovers(folder) == []


KILL_BEFORE_COMMIT = """
import os, signal
import ndiv_data.io.commit as commit
def die(*args):
    os.kill(os.getpid(), signal.SIGKILL)  # every file staged and verified, nothing committed
commit.commit_staged = die
"""


def test_a_kill_before_the_commit_leaves_the_previous_request_whole(folder, seeds):
    proc = start("ndiv-data", "generate", "ball", *ARGS, "--seed", "0", "--out", folder, code=KILL_BEFORE_COMMIT)
    proc.communicate(timeout=120)
    assert proc.returncode == -signal.SIGKILL
    assert snapshot(folder) == snapshot(seeds / "s1")
    done = run("ndiv-data", "generate", "ball", *ARGS, "--seed", "0", "--out", folder)
    assert done.returncode == 0, done.stderr
    assert snapshot(folder) == snapshot(seeds / "s0") and leftovers(folder) == []


@pytest.mark.parametrize("limit", [20_000, 60_000])  # the first file fails, or the second
def test_a_full_disk_is_one_line_and_loses_nothing(folder, seeds, limit):
    done = run("ndiv-data", "generate", "ball", *ARGS, "--seed", "0", "--out", folder, fsize=limit)
    assert_one_error_line(done.returncode, done.stderr, "ndiv-data", "File too large")
    assert snapshot(folder) == snapshot(seeds / "s1") and leftovers(folder) == []


def test_free_space_is_checked_before_a_file_is_written(folder, seeds, monkeypatch):
    monkeypatch.setattr(atomic.shutil, "disk_usage", lambda _: shutil._ntuple_diskusage(10**9, 10**9 - 1000, 1000))
    with pytest.raises(NdivError, match="not enough disk space"):
        generate(GenerateRequest("ball", folder, seed=0, **SMALL))
    assert snapshot(folder) == snapshot(seeds / "s1") and leftovers(folder) == []


def interrupt_during_hdf5_write(signum: int) -> str:
    """The signal lands inside a weakref callback, as it does when it hits h5py's object cleanup: there
    Python swallows the exception a handler raises ("Exception ignored in ...")."""
    return f"""
import os, weakref
import ndiv_data.io.writer as writer
real = writer._fill_h5
class Handle:
    pass
def cleanup(_):
    os.kill(os.getpid(), {signum})
    sum(range(1000))  # the handler runs here, inside the callback
def fill(f, attrs, arrays, group_attrs):
    handle = Handle()
    ref = weakref.ref(handle, cleanup)
    del handle
    real(f, attrs, arrays, group_attrs)
writer._fill_h5 = fill
"""


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupt_during_an_hdf5_write_ends_the_command(folder, seeds, signum):
    proc = start("ndiv-data", "generate", "ball", *ARGS, "--seed", "0", "--out", folder,
                 code=interrupt_during_hdf5_write(int(signum)))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert_one_error_line(1, err, "ndiv-data", "interrupted")
    assert snapshot(folder) == snapshot(seeds / "s1") and leftovers(folder) == []


def worker_pids(pid: int) -> list[int]:
    found = []
    for child in children(pid):
        try:
            cmdline = open(f"/proc/{child}/cmdline", "rb").read()
        except OSError:
            continue
        if b"spawn_main" in cmdline:
            found.append(child)
    return found


@pytest.mark.parametrize("fault", ["ctrl-c", "killed worker"])
def test_workers_interrupted_or_killed(folder, seeds, fault):
    proc = start("ndiv-data", "generate", "ball", "--n", "20000", "--dense-n", "100", "--image-size", "16",
                 "--workers", "2", "--seed", "0", "--out", folder)
    assert wait_for(lambda: len(worker_pids(proc.pid)) >= 2, timeout=60)
    if fault == "ctrl-c":
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal sends it: to the parent and its workers
    else:
        os.kill(worker_pids(proc.pid)[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    assert_one_error_line(proc.returncode, err, "ndiv-data", "interrupted" if fault == "ctrl-c" else "worker process died")
    assert proc.returncode == (130 if fault == "ctrl-c" else 1)
    assert snapshot(folder) == snapshot(seeds / "s1") and leftovers(folder) == []


def test_a_second_writer_is_refused_and_live_temporaries_are_kept(folder, seeds):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale, live = folder / f".sparse.h5.tmp-{int(dead.stdout)}", folder / f".card.json.tmp-{os.getpid()}"
    stale.write_text("left by a killed writer")
    live.write_text("being written by a live process")
    with hold_lock(folder, f"dataset folder {folder}"):
        done = run("ndiv-data", "generate", "ball", *ARGS, "--seed", "0", "--out", folder)
    assert_one_error_line(done.returncode, done.stderr, "ndiv-data", f"being written by pid {os.getpid()}")
    assert snapshot(folder) == snapshot(seeds / "s1")
    done = run("ndiv-data", "generate", "ball", *ARGS, "--seed", "0", "--out", folder)
    assert done.returncode == 0, done.stderr
    assert not stale.exists() and live.exists()  # only a temporary of a process that is gone is removed
    live.unlink()
    assert snapshot(folder) == snapshot(seeds / "s0") and leftovers(folder) == []


def rewrite_array(path, name, change):
    """Change one array and store its matching sha256: a file that only the deeper checks can refuse."""
    with h5py.File(path, "r+") as f:
        data = change(f[name][()])
        del f[name]
        f.create_dataset(name, data=data).attrs["sha256"] = array_sha256(data)


def drop(path, name):
    with h5py.File(path, "r+") as f:
        del f[name]


@pytest.mark.parametrize("damage, needle", [
    (lambda p: drop(p, "constraint/params"), "constraint/params must hold"),
    (lambda p: rewrite_array(p, "constraint/component", lambda c: c + 5), "constraint/component holds a component"),
])
def test_validate_checks_the_constraint(folder, damage, needle, capsys):
    path = folder / "dense.h5"
    damage(path)
    reseal(path)
    code, err = cli(["validate", path], capsys)
    assert code == 1 and needle in err and len(err.strip().splitlines()) == 1, err


def test_a_flipped_byte_near_the_end_is_one_line_for_info(folder):
    original = (folder / "sparse.h5").read_bytes()
    for back in (120, 300, 500):
        data = bytearray(original)
        data[len(data) - back] ^= 0xFF
        (folder / "sparse.h5").write_bytes(bytes(data))
        done = run("ndiv-data", "info", folder / "sparse.h5")
        assert_one_error_line(done.returncode, done.stderr, "ndiv-data", "corrupt")


def test_merge_of_a_shard_without_its_request_is_one_line(tmp_path, capsys):
    generate(GenerateRequest("ball", tmp_path, shard=(0, 1), **SMALL))
    with h5py.File(tmp_path / "sparse.shard-0-of-1.h5", "r+") as f:
        del f.attrs["request"]
    code, err = cli(["merge", tmp_path, "--out", tmp_path / "merged"], capsys)
    assert code == 1 and "lacks request" in err and len(err.strip().splitlines()) == 1, err


def test_every_file_records_its_request(seeds):
    ids = {}
    for seed in (0, 1):
        for kind in ("sparse", "dense"):
            with h5py.File(seeds / f"s{seed}" / f"{kind}.h5", "r") as f:
                ids[seed, kind] = f.attrs["request"]
            assert json.loads((seeds / f"s{seed}" / f"{kind}.json").read_text())["request"] == ids[seed, kind]
    assert ids[0, "sparse"] == ids[0, "dense"] != ids[1, "sparse"] == ids[1, "dense"]
    assert len(np.unique(list(ids.values()))) == 2


def test_every_hdf5_write_delivers_a_signal_that_lands_in_a_weakref_callback(tmp_path):
    """io/h5write.py is where datasets, shards and samples.h5 are written: the interrupt is not swallowed."""
    import weakref

    from ndiv_data.io.h5write import write_h5
    from ndiv_data.io.signals import _state as signals_state

    class Handle:
        pass

    seen = {}  # what the callback found, for the failure message

    def cleanup(_):
        seen.update(thread=threading.current_thread().name, handler=signal.getsignal(signal.SIGINT),
                    mask=signal.pthread_sigmask(signal.SIG_BLOCK, []))
        # To this thread: the process-wide os.kill may be taken by another thread (the test session has a
        # few), whose C handler can then run after the write, not inside the callback this test is about.
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
        sum(range(1000))  # the handler runs inside the callback, where Python would swallow its exception
        seen["recorded"] = signals_state["pending"]

    def fill(f):
        handle = Handle()
        ref = weakref.ref(handle, cleanup)  # noqa: F841 (kept alive until `del handle`)
        del handle
        f["x"] = np.arange(10)

    (tmp_path / "s.h5").write_bytes(b"before")
    # Python's own SIGINT handler for the test: a test session started in the background by a
    # non-interactive shell (`cmd &`) inherits SIGINT ignored, and the held-back signal then goes,
    # correctly, to SIG_IGN
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        write_h5(tmp_path / "s.h5", fill)
    except KeyboardInterrupt:
        pass
    else:
        pytest.fail(f"the interrupt was lost; in the callback: {seen}; after: {signals_state}")
    finally:
        signal.signal(signal.SIGINT, previous)
    assert (tmp_path / "s.h5").read_bytes() == b"before" and leftovers(tmp_path) == []


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the swallowing, as Python reports it
def test_an_interrupt_swallowed_in_a_weakref_callback_is_raised_again_by_the_next_check():
    """Outside a write, a SIGTERM whose Interrupted lands in a finalizer is lost ("Exception ignored in"):
    raise_pending(), which a fit calls every step, raises it again, once."""
    import weakref

    from ndiv_data.errors import Interrupted
    from ndiv_data.io.signals import interrupts_as_exception, raise_pending

    class Handle:
        pass

    def cleanup(_):
        signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)
        sum(range(1000))  # the handler runs here, and Python swallows what it raises

    with interrupts_as_exception():
        handle = Handle()
        ref = weakref.ref(handle, cleanup)  # noqa: F841 (kept alive until `del handle`)
        del handle  # the callback runs now; its Interrupted does not reach this frame
        with pytest.raises(Interrupted, match="SIGTERM"):
            raise_pending()
        raise_pending()  # reported once: nothing pending now
        with pytest.raises(Interrupted):  # one that went through, and that a caller caught ...
            signal.raise_signal(signal.SIGTERM)
    raise_pending()  # ... is not raised again after the block


@pytest.mark.parametrize("option", ["--n", "--dense-n", "--seed", "--states", "--workers"])
def test_huge_numbers_are_one_line(option, tmp_path, capsys):
    code, err = cli(["generate", "ball", option, str(10**23), "--out", tmp_path / "o"], capsys)
    assert code == 1 and f"{option} is too large" in err and len(err.strip().splitlines()) == 1, err
