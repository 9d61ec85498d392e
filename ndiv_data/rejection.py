"""Rejection sampling of valid actions through the simulator, in deterministic work units, over worker processes.

Every state's samples are cut into blocks of BLOCK accepted actions; block b of state id s draws its
candidates from its own random stream (seed, kind, s, b), keeps those inside the hidden region,
simulates them, keeps those whose outcome is allowed, and stops at its quota. A unit's result
depends on nothing but its key, so any split of the units over worker processes (or shards on
other machines) gives the same rows in the same order.
"""
from __future__ import annotations

import math
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from itertools import islice
from multiprocessing import get_context

import numpy as np

from ndiv_data.errors import NdivError
from ndiv_data.io.signals import ignore_interrupts, interrupts_blocked
from ndiv_data.tasks.base import STREAM_DENSE, STREAM_SPARSE, STREAM_SPLIT, rng_for

BLOCK = 256  # accepted samples per work unit
VAL_FRACTION = 0.1
MAX_ROUNDS = 200  # a unit that cannot fill its quota in this many rounds has an (almost) empty region
MAX_UNITS_PER_CHUNK = 8  # units simulated together in one call: 2,048 rows, ~25 MB with 64 x 64 images
IN_FLIGHT_PER_WORKER = 3  # chunks per worker submitted ahead of the one being consumed


@dataclass(frozen=True)
class Unit:
    state_row: int  # row in this file's states table
    state_id: int  # the task's state id (seeds the state and its region)
    block: int
    count: int


@dataclass(frozen=True)
class Job:
    """Everything a worker process needs to run units (picklable)."""

    task_name: str
    task_overrides: dict
    kind: str
    seed: int
    image_size: int
    device: str


def plan_units(per_state: list[int], state_ids: list[int]) -> list[Unit]:
    units = []
    for row, (count, sid) in enumerate(zip(per_state, state_ids)):
        for block in range(math.ceil(count / BLOCK)):
            units.append(Unit(row, sid, block, min(BLOCK, count - block * BLOCK)))
    return units


def split_counts(total: int, parts: int) -> list[int]:
    """`total` samples over `parts` states, as evenly as possible, the first ones taking the remainder."""
    return [total // parts + (k < total % parts) for k in range(parts)]


def run_units(job: Job, units: list[Unit]) -> dict:
    """Accepted actions, next states, component labels and next images of `units`, in unit order."""
    from ndiv_data.tasks import get_task

    task = get_task(job.task_name, **job.task_overrides)
    stream = STREAM_SPARSE if job.kind == "sparse" else STREAM_DENSE
    states = {u.state_id: task.state_for(job.seed, u.state_id) for u in units}
    regions = {sid: task.region_for(job.seed, sid, s) for sid, s in states.items()}
    rngs = [rng_for(job.seed, stream, u.state_id, u.block) for u in units]
    kept = [[] for _ in units]  # per unit: list of (actions, next_states, components) chunks
    have = [0] * len(units)
    for _ in range(MAX_ROUNDS):
        todo = [k for k, u in enumerate(units) if have[k] < u.count]
        if not todo:
            break
        batch_a, batch_s, owner, comp = [], [], [], []
        for k in todo:
            u = units[k]
            cand = task.sample_box(rngs[k], max(64, 4 * (u.count - have[k])))
            c = regions[u.state_id].component(cand)
            cand, c = cand[c >= 0], c[c >= 0]
            batch_a.append(cand)
            batch_s.append(np.repeat(states[u.state_id][None], len(cand), axis=0))
            owner.append(np.full(len(cand), k))
            comp.append(c)
        actions = np.concatenate(batch_a).astype(np.float32)
        starts = np.concatenate(batch_s)
        owner, comp = np.concatenate(owner), np.concatenate(comp)
        nxt = task.simulate(starts, actions, job.device)
        ok = task.outcome_valid(starts, actions, nxt)
        for k in todo:
            sel = np.flatnonzero((owner == k) & ok)[: units[k].count - have[k]]
            kept[k].append((actions[sel], nxt[sel], comp[sel]))
            have[k] += len(sel)
    short = [u for k, u in enumerate(units) if have[k] < u.count]
    if short:
        raise NdivError(f"task {task.name}: state {short[0].state_id} found too few valid actions (its region is nearly empty)")
    rows = [c for chunks in kept for c in chunks]
    action = np.concatenate([r[0] for r in rows]).astype(np.float32)
    next_state = np.concatenate([r[1] for r in rows]).astype(np.float32)
    return {
        "action": action,
        "next_state": next_state,
        "component": np.concatenate([r[2] for r in rows]).astype(np.int16),
        "state_index": np.concatenate([np.full(u.count, u.state_row, np.int32) for u in units]),
        "next_image": task.render(next_state, job.image_size),
    }


def empty_rows(task, image_size: int) -> dict:
    """run_units' result for no units (a shard with nothing to do)."""
    return {
        "action": np.zeros((0, task.action_dim), np.float32),
        "next_state": np.zeros((0, task.state_dim), np.float32),
        "component": np.zeros(0, np.int16),
        "state_index": np.zeros(0, np.int32),
        "next_image": np.zeros((0, image_size, image_size, 3), np.uint8),
    }


def _concat(parts: list[dict]) -> dict:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def chunk_units(units: list[Unit], workers: int) -> list[list[Unit]]:
    """Contiguous chunks of `units`: at least 4 per worker, and at most MAX_UNITS_PER_CHUNK units each,
    so that a chunk's rows stay small whatever the file's size."""
    n_chunks = min(len(units), max(max(1, workers) * 4, math.ceil(len(units) / MAX_UNITS_PER_CHUNK)))
    bounds = np.linspace(0, len(units), n_chunks + 1).round().astype(int)
    return [units[a:b] for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def iter_parallel(job: Job, units: list[Unit], workers: int = 1, progress=None):
    """run_units over chunks of `units` in `workers` processes, each chunk's rows yielded in unit order;
    `progress(rows)` per chunk. At most IN_FLIGHT_PER_WORKER chunks per worker are running or waiting
    for their turn, so memory holds a bounded number of chunks."""
    if not units:
        raise ValueError("no work units")
    chunks = chunk_units(units, workers)
    if workers <= 1:
        for chunk in chunks:
            part = run_units(job, chunk)
            if progress:
                progress(sum(u.count for u in chunk))
            yield part
        return
    # workers ignore SIGINT: Ctrl-C reaches the whole process group, and only the parent reports it
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=ignore_interrupts)
    try:
        pending = deque()
        todo = iter(chunks)
        with interrupts_blocked():  # the workers start on these submits, before their initializer runs
            for chunk in islice(todo, workers * IN_FLIGHT_PER_WORKER):
                pending.append((pool.submit(run_units, job, chunk), chunk))
        while pending:
            future, chunk = pending.popleft()
            part = future.result()
            for more in islice(todo, 1):
                pending.append((pool.submit(run_units, job, more), more))
            if progress:
                progress(sum(u.count for u in chunk))
            yield part
    except BrokenProcessPool:
        _stop(pool)
        raise NdivError("a worker process died (killed by a signal or out of memory); nothing was written") from None
    except BaseException:  # GeneratorExit too: a consumer that stops early ends the workers
        _stop(pool)
        raise
    pool.shutdown()


def run_parallel(job: Job, units: list[Unit], workers: int = 1, progress=None) -> dict:
    """Every row of `units` in memory (small requests and tests; files are written from iter_parallel)."""
    return _concat(list(iter_parallel(job, units, workers, progress)))


def _stop(pool: ProcessPoolExecutor) -> None:
    """End the workers now: an interrupt or a failure must not wait for the chunks still running."""
    processes = list((pool._processes or {}).values())  # the executor offers no public way to kill them
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5)


def make_splits(num_samples: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    perm = rng_for(seed, STREAM_SPLIT).permutation(num_samples)
    n_val = int(round(VAL_FRACTION * num_samples)) if num_samples > 1 else 0
    return np.sort(perm[n_val:]).astype(np.int64), np.sort(perm[:n_val]).astype(np.int64)

