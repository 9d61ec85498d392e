"""Helpers of the fault-injection tests: run a command as a user would, under a fault, and check how it ended.

A command ends well when it prints exactly one `PROG: error: ...` line, exits non-zero, shows no
traceback, and leaves no temporary, staging or marker file behind.
"""
from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HIDDEN_LEFTOVERS = (".tmp-", ".ndiv-staging-", ".ndiv-commit.json", ".ndiv-writer-")


def env() -> dict:
    """The environment of a child: this checkout's packages first."""
    path = [str(ROOT / ".pp"), str(ROOT)] if (ROOT / ".pp").is_dir() else [str(ROOT)]
    return os.environ | {"PYTHONPATH": os.pathsep.join(path + [os.environ.get("PYTHONPATH", "")])}


def command(prog: str, *args) -> list[str]:
    module = {"ndiv-data": "ndiv_cli.data", "ndiv-train": "ndiv_cli.train"}[prog]
    return [sys.executable, "-m", module, *map(str, args)]


def file_size_limit(limit: int):
    """preexec_fn: writes beyond `limit` bytes fail with EFBIG, as on a full disk (SIGXFSZ ignored)."""
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def run(prog: str, *args, cwd=None, fsize: int | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(command(prog, *args), capture_output=True, text=True, cwd=cwd, env=env(), timeout=timeout,
                          preexec_fn=file_size_limit(fsize) if fsize else None)


def start(prog: str, *args, cwd=None, code: str | None = None) -> subprocess.Popen:
    """A command in its own process group (so a Ctrl-C reaches it and its workers, as in a terminal).

    `code`: Python run before the command's main, e.g. to patch a function so the fault lands at one point.
    """
    argv = command(prog, *args)
    if code is not None:
        module = argv[2]
        main = f"import sys, runpy; sys.argv = [{prog!r}] + {argv[3:]!r}; runpy.run_module({module!r}, run_name='__main__')"
        argv = [sys.executable, "-c", code + "\n" + main]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd, env=env(),
                            start_new_session=True)


def wait_for(predicate, timeout: float = 60, step: float = 0.02) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return False


def children(pid: int) -> list[int]:
    """The pids whose parent is `pid` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def assert_one_error_line(rc: int, stderr: str, prog: str, needle: str = "") -> str:
    """The command failed in one `PROG: error:` line (progress bars aside), without a traceback."""
    assert rc not in (0, None) and rc > 0, (rc, stderr)
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and errors[0].startswith(f"{prog}: error: "), stderr
    assert needle in errors[0], (needle, errors[0])
    return errors[0]


def leftovers(*folders) -> list[str]:
    """Hidden temporaries, staging folders, journals and writer markers left in `folders` (recursively)."""
    found = []
    for folder in folders:
        for path in Path(folder).rglob("*"):
            if any(mark in path.name for mark in HIDDEN_LEFTOVERS):
                found.append(str(path))
    return found


def snapshot(folder) -> dict:
    """name -> bytes of every visible file in `folder` (what must survive a fault unchanged)."""
    return {p.name: p.read_bytes() for p in sorted(Path(folder).iterdir()) if p.is_file() and not p.name.startswith(".")}


def reseal(path) -> None:
    """Make a changed file's sidecar describe it again: only the checks inside the file can then refuse it."""
    import json

    from ndiv_data.io.checksums import file_sha256, sidecar_path

    side = sidecar_path(path)
    body = json.loads(side.read_text()) | {"sha256": file_sha256(path), "size_bytes": Path(path).stat().st_size}
    side.write_text(json.dumps(body))
