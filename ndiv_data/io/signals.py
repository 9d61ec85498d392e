"""Ctrl-C and SIGTERM as one interrupt, held back while a file is being written.

h5py runs parts of its cleanup in weakref callbacks, and Python swallows an exception raised inside
one ("Exception ignored in ... KeyboardInterrupt"): a Ctrl-C that lands during an HDF5 write would be
lost and the command would go on. So every file write runs inside `deferred_signals()`: a SIGINT or
SIGTERM that arrives there is recorded and delivered again once the block ends, to the handler that
was in place before (KeyboardInterrupt by default, `Interrupted` under the command-line programs),
where the caller (io/atomic.py) removes its temporary file and leaves the previous file in place.

`interrupts_as_exception()` makes SIGINT and SIGTERM raise `Interrupted` (the command-line programs
run under it). Outside a write, a raise that lands in a finalizer is lost the same way; the handler
keeps it, and `raise_pending()` (once a fit step) raises it again. `ignore_interrupts()` is the
initializer of worker processes: only the parent reports an interrupt, once.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

from ndiv_data.errors import Interrupted

HELD = (signal.SIGINT, signal.SIGTERM)
_state = {"depth": 0, "pending": None, "raised": None}


def _record(signum, _frame) -> None:
    _state["pending"] = signum


def _raise_interrupt(signum, _frame) -> None:
    # Kept as well as raised: a raise that lands in a finalizer or a weakref callback is printed as
    # "Exception ignored in ..." and lost, and the command would go on; raise_pending() raises it again.
    _state["raised"] = signum
    raise Interrupted(signal.Signals(signum).name)


def raise_pending() -> None:
    """Raise the interrupt again if its first raise was lost (swallowed in a finalizer). Long loops (a
    fit's steps) call this once a round; where the first raise went through, the command has ended."""
    signum, _state["raised"] = _state.get("raised"), None
    if signum is not None:
        raise Interrupted(signal.Signals(signum).name)


@contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT/SIGTERM back for the block; deliver one that arrived right after it."""
    if threading.current_thread() is not threading.main_thread():
        yield  # handlers can only be set in the main thread; other threads never receive signals
        return
    if _state["depth"] > 0:  # nested: the outermost block reports
        _state["depth"] += 1
        try:
            yield
        finally:
            _state["depth"] -= 1
        return
    _state["depth"], _state["pending"] = 1, None
    try:
        with _handling(_record):
            yield
    finally:
        _state["depth"] = 0
        pending, _state["pending"] = _state["pending"], None
        if pending is not None:
            signal.raise_signal(pending)  # the restored handler runs now: it raises (or ends the process)


@contextmanager
def interrupts_as_exception() -> Iterator[None]:
    """SIGINT and SIGTERM raise `Interrupted` in the block (main thread only); the handlers before come back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _state["raised"] = None  # kept only for this block: an interrupt the caller caught never comes back later
    try:
        with _handling(_raise_interrupt):
            yield
    finally:
        _state["raised"] = None


@contextmanager
def _handling(handler) -> Iterator[None]:
    """`handler` for SIGINT and SIGTERM in the block (main thread); the handlers before come back after."""
    previous = {sig: signal.getsignal(sig) for sig in HELD}
    for sig in HELD:
        signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@contextmanager
def interrupts_blocked() -> Iterator[None]:
    """SIGINT blocked in the block: processes started in it inherit the blocked mask (so a Ctrl-C during
    their start-up cannot end them mid-import), and this process receives a pending SIGINT after it."""
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


def ignore_interrupts() -> None:
    """A worker process's initializer: SIGINT (sent to the whole process group by Ctrl-C) is the parent's."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
