"""Generate a task's dataset files from a GenerateRequest: states, sampled rows, splits, hidden constraint.

`generate` plans each file's work units, has them sampled (ndiv_data/rejection.py), spools the rows to a
scratch file as they come (io/stream.py, so memory does not grow with the file) and assembles and
writes sparse.h5 and dense.h5; with a shard (K, N) it writes only shard K's rows, as a shard file
(ndiv_data/io/shards.py) for ndiv_data/merge.py to join. With `seen_states` K > 0 (multi-state tasks)
a third file, dense_seen.h5, holds dense rows of the first K training states (the sparse file's ids
0..K-1), sampled exactly as dense.h5's rows are. With `image_states` K > 0 the sparse file's states table
also holds K image-only states (ids IMAGE_STATE_ID0 + k, no rows): a render each, for the encoders.
"""
from __future__ import annotations

import os
import platform
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ndiv_data.constraints import stack_params
from ndiv_data.errors import NdivError
from ndiv_data.io import schema
from ndiv_data.io.atomic import check_writable_folder
from ndiv_data.io.card import refresh_card
from ndiv_data.io.commit import dataset_transaction
from ndiv_data.io.pairing import request_id
from ndiv_data.io.shards import shard_path, write_shard
from ndiv_data.io.writer import write_dataset
from ndiv_data.io.stream import Spool
from ndiv_data.rejection import Job, empty_rows, iter_parallel, make_splits, plan_units, run_parallel, split_counts
from ndiv_data.tasks import get_task

MAX_IMAGE_SIZE = 128
MIN_IMAGE_SIZE = 16
# bounds that keep every count and seed inside the int64/int32 fields they are stored in, far above any
# file a disk holds (10^8 rows of 16x16 images are 77 GB before compression)
MAX_SEED = 2**63 - 1
MAX_ROWS = 10**8
MAX_STATES = 10**6
IMAGE_STATE_ID0 = 2**32  # image-only states take ids 2^32 + k: apart from every training and held-out id
MAX_WORKERS = 1024
# the options that fix a file's content; workers, the shard and the output folder do not
CONTENT_FIELDS = ("task", "n", "dense_n", "dense", "states", "test_states", "seed", "image_size", "device",
                  "task_overrides")


@dataclass(frozen=True)
class GenerateRequest:
    task: str
    out: Path
    n: int = 600
    dense_n: int = 10_000
    dense: bool = True
    states: int | None = None  # training states (sparse); None = the task's default
    test_states: int | None = None  # held-out states (dense); None = the task's default
    seed: int = 0
    image_size: int = 64
    device: str = "cpu"
    workers: int = 1
    task_overrides: dict = field(default_factory=dict)
    shard: tuple[int, int] | None = None  # (K, N): write only shard K of N (0 <= K < N), for `merge`
    seen_states: int = 0  # K > 0: also dense_seen.h5, the dense file of training states 0..K-1
    image_states: int = 0  # K > 0: K more states in sparse.h5's states table, with images and no rows

    def check(self) -> None:
        self.check_bounds()
        if self.n <= 0:
            raise NdivError(f"--n must be a positive number of samples, got {self.n}")
        if self.dense and self.dense_n <= 0:
            raise NdivError(f"--dense-n must be positive, got {self.dense_n}")
        if not MIN_IMAGE_SIZE <= self.image_size <= MAX_IMAGE_SIZE:
            raise NdivError(f"--image-size must lie in [{MIN_IMAGE_SIZE}, {MAX_IMAGE_SIZE}], got {self.image_size}")
        for name, value in (("--states", self.states), ("--test-states", self.test_states)):
            if value is not None and value <= 0:
                raise NdivError(f"{name} must be positive, got {value}")
        if self.workers <= 0:
            raise NdivError(f"--workers must be positive, got {self.workers}")
        if self.seed < 0:
            raise NdivError(f"--seed must be non-negative, got {self.seed}")
        if self.shard is not None and not (self.shard[1] >= 1 and 0 <= self.shard[0] < self.shard[1]):
            raise NdivError(f"--shard K/N needs 0 <= K < N, got {self.shard[0]}/{self.shard[1]}")
        self.check_seen_states()
        self.check_image_states()
        check_writable_folder(Path(self.out))

    def check_bounds(self) -> None:
        for name, value, bound in (("--n", self.n, MAX_ROWS), ("--dense-n", self.dense_n, MAX_ROWS),
                                   ("--states", self.states, MAX_STATES), ("--test-states", self.test_states, MAX_STATES),
                                   ("--seen-states", self.seen_states, MAX_STATES), ("--seed", self.seed, MAX_SEED),
                                   ("--image-states", self.image_states, MAX_STATES),
                                   ("--workers", self.workers, MAX_WORKERS)):
            if value is not None and value > bound:
                raise NdivError(f"{name} is too large ({value}; at most {bound})")
        if self.dense and self.dense_n * (self.test_states or 1) > MAX_ROWS:
            raise NdivError(f"--dense-n times --test-states is too large (at most {MAX_ROWS} rows in dense.h5)")

    def check_seen_states(self) -> None:
        if self.seen_states < 0:
            raise NdivError(f"--seen-states must be 0 (off) or positive, got {self.seen_states}")
        if self.seen_states == 0 or seen_states_note(self) is not None:
            return
        n_train = self.states or get_task(self.task, **self.task_overrides).default_states
        if self.seen_states > n_train:
            raise NdivError(f"--seen-states {self.seen_states} exceeds the {n_train} training states of {self.task}")
        if self.shard is not None:
            raise NdivError("--seen-states does not combine with --shard: write dense_seen.h5 in an unsharded run")

    def check_image_states(self) -> None:
        if self.image_states < 0:
            raise NdivError(f"--image-states must be 0 (off) or positive, got {self.image_states}")
        if self.image_states > 0 and get_task(self.task, **self.task_overrides).fixed_state:
            raise NdivError(f"--image-states needs a multi-state task: {self.task} has one fixed state")

    def content_key(self) -> dict:
        """The options that fix the content (CONTENT_FIELDS, and image_states when set: a request without
        it keeps the id it had before the option existed), as a shard file records its request."""
        key = {name: getattr(self, name) for name in CONTENT_FIELDS}
        return key | ({"image_states": self.image_states} if self.image_states else {})

    @property
    def kinds(self) -> list[str]:
        """The files this request writes, by name: sparse, dense (unless --no-dense), dense_seen (K > 0)."""
        kinds = ["sparse", "dense"] if self.dense else ["sparse"]
        return kinds + ([schema.SEEN_FILE] if self.seen_states > 0 and seen_states_note(self) is None else [])


def versions() -> dict:
    """The software that generates the rows (the `generator` attribute of every file)."""
    import cv2
    import h5py
    import warp

    from ndiv_data import __version__

    return {"ndiv": __version__, "warp": warp.__version__, "numpy": np.__version__, "h5py": h5py.__version__,
            "opencv": cv2.__version__, "python": platform.python_version()}


def seen_states_note(req: GenerateRequest) -> str | None:
    """Why --seen-states is ignored for this request (a fixed-state task), or None."""
    if req.seen_states > 0 and get_task(req.task, **req.task_overrides).fixed_state:
        return (f"note: --seen-states ignored: {req.task} has one fixed state, which dense.h5 already holds "
                "(it is the training state)")
    return None


def state_ids(task, kind: str, n_train: int, n_test: int, n_seen: int = 0, n_image: int = 0) -> list[int]:
    """Sparse files hold states 0..M-1 (then the image-only 2^32..2^32+K-1), dense files the held-out
    M..M+T-1 (a fixed-state task: 0 in both); dense_seen files the first K training states 0..K-1."""
    if task.fixed_state:
        return [0]
    if kind == schema.SEEN_FILE:
        return list(range(n_seen))
    if kind == "sparse":
        return list(range(n_train)) + [IMAGE_STATE_ID0 + k for k in range(n_image)]
    return list(range(n_train, n_train + n_test))


def file_kind(kind: str) -> str:
    """The `kind` attribute of a file: dense_seen.h5 is a dense file."""
    return "sparse" if kind == "sparse" else "dense"


def state_set(task, kind: str) -> str | None:
    """The `state_set` attribute of a file (dense files only; specs/dataset.md)."""
    if kind == "sparse":
        return None
    return "fixed" if task.fixed_state else ("seen" if kind == schema.SEEN_FILE else "held_out")


def root_attrs(task, kind: str, seed: int, num_states: int, num_samples: int, image_size: int) -> dict:
    attrs = {
        "schema": schema.SCHEMA_NAME,
        "schema_version": schema.SCHEMA_VERSION,
        "task": task.name,
        "kind": file_kind(kind),
        "seed": int(seed),
        "num_states": int(num_states),
        "num_samples": int(num_samples),
        "action_names": list(task.action_names),
        "action_units": list(task.action_units),
        "action_low": np.asarray(task.action_low, np.float64),
        "action_high": np.asarray(task.action_high, np.float64),
        "state_layout": task.state_layout(),
        "image_size": int(image_size),
        "sim_params": task.sim_params(),
        "generator": versions(),
    }
    chosen = state_set(task, kind)
    if chosen is not None:
        attrs["state_set"] = chosen
    return attrs


@dataclass(frozen=True)
class KindPlan:
    """What one file holds: its task, state ids and the work units that sample its rows."""

    task: object
    kind: str  # sparse, dense or dense_seen
    ids: list[int]
    total: int
    units: list


def plan_kind(req: GenerateRequest, kind: str) -> KindPlan:
    task = get_task(req.task, **req.task_overrides)
    n_train = 1 if task.fixed_state else (req.states or task.default_states)
    n_test = 1 if task.fixed_state else (req.test_states or task.default_test_states)
    ids = state_ids(task, kind, n_train, n_test, req.seen_states, req.image_states)
    acting = ids[:n_train] if kind == "sparse" else ids  # the states that get rows
    total = req.n if kind == "sparse" else req.dense_n * len(ids)
    per_state = split_counts(req.n, len(acting)) if kind == "sparse" else [req.dense_n] * len(ids)
    if min(per_state) <= 0:
        raise NdivError(f"--n {req.n} is fewer than the {len(acting)} training states; give each state at least one sample")
    return KindPlan(task, kind, ids, total, plan_units(per_state, acting))


def job_for(req: GenerateRequest, kind: str) -> Job:
    """The sampling job of one file; dense_seen's rows come from the dense stream, as dense.h5's."""
    return Job(req.task, dict(req.task_overrides), file_kind(kind), req.seed, req.image_size, req.device)


def build_kind(req: GenerateRequest, kind: str, progress_factory=None) -> tuple[dict, dict, dict]:
    """(attrs, arrays, group_attrs) of one file; `progress_factory(kind, rows)` makes a per-chunk callback."""
    plan = plan_kind(req, kind)
    progress = progress_factory(kind, plan.total) if progress_factory else None
    rows = run_parallel(job_for(req, kind), plan.units, req.workers, progress)
    return assemble_kind(req, plan, rows)


@contextmanager
def spool_rows(req: GenerateRequest, kind: str, units: list, target: Path, progress=None):
    """The sampled rows of `units`, spooled to a scratch file beside `target` as chunks finish: a dict
    of io.stream.Rows for the writers to copy a slab at a time. The scratch file goes when the block ends."""
    task = get_task(req.task, **req.task_overrides)
    specs = {name: (a.shape[1:], a.dtype) for name, a in empty_rows(task, req.image_size).items()}
    for stale in target.parent.glob(f".{target.name}.rows-*"):  # left by a killed run
        stale.unlink(missing_ok=True)
    spool = Spool(target.with_name(f".{target.name}.rows-{os.getpid()}"), sum(u.count for u in units), specs)
    try:
        for part in (iter_parallel(job_for(req, kind), units, req.workers, progress) if units else ()):
            spool.append(part)
        yield spool.rows()
    finally:
        spool.close()


@contextmanager
def spooled_kind(req: GenerateRequest, kind: str, target: Path, progress_factory=None):
    """build_kind's (attrs, arrays, group_attrs), the row arrays spooled beside `target` (spool_rows)."""
    plan = plan_kind(req, kind)
    progress = progress_factory(kind, plan.total) if progress_factory else None
    with spool_rows(req, kind, plan.units, target, progress) as rows:
        yield assemble_kind(req, plan, rows)


def assemble_kind(req: GenerateRequest, plan: KindPlan, rows: dict, generator: dict | None = None
                  ) -> tuple[dict, dict, dict]:
    """The file's (attrs, arrays, group_attrs) from its sampled rows (all units, in order).

    `generator`: the software versions that sampled the rows, when they were sampled elsewhere (shards).
    """
    task, kind, ids = plan.task, plan.kind, plan.ids
    states = np.stack([task.state_for(req.seed, sid) for sid in ids]).astype(np.float32)
    arrays = {
        "action": rows["action"],
        "state_index": rows["state_index"],
        "next_state": rows["next_state"],
        "next_image": rows["next_image"],
        "states/id": np.asarray(ids, np.int64),
        "states/state": states,
        "states/image": task.render(states, req.image_size),
    }
    group_attrs = {}
    if file_kind(kind) == "sparse":
        arrays["splits/train"], arrays["splits/val"] = make_splits(plan.total, req.seed)
    else:
        regions = [task.region_for(req.seed, sid, s) for sid, s in zip(ids, states)]
        arrays["constraint/component"] = rows["component"]
        for name, value in stack_params(regions).items():
            arrays[f"constraint/params/{name}"] = value
        group_attrs["constraint"] = {
            "family": regions[0].family,
            "num_components": np.asarray([r.num_components for r in regions], np.int32),
            "description": f"{task.name}: see specs/tasks.md",
        }
    attrs = root_attrs(task, kind, req.seed, len(ids), plan.total, req.image_size)
    attrs["request"] = request_id(req.content_key())
    if kind == "sparse" and req.image_states:
        attrs["image_states"] = int(req.image_states)
    if generator is not None:
        attrs["generator"] = generator
    return attrs, arrays, group_attrs


def generate(req: GenerateRequest, progress_factory=None) -> list[Path]:
    """Write req.out/sparse.h5 (and dense.h5, dense_seen.h5) with their sidecars; return the paths written.

    With req.shard = (K, N), write shard files instead (KIND.shard-K-of-N.h5, see io/shards.py):
    the rows of shard K's contiguous range of work units, for `merge_shards` (merge.py) to join.
    The files of one request are staged and committed together (io/commit.py): the folder holds the
    previous request's files until every new one is written and verified, and the new ones after.
    """
    req.check()
    if req.shard is not None:
        return [generate_shard(req, kind, progress_factory) for kind in req.kinds]
    with dataset_transaction(req.out) as stage:
        for kind in req.kinds:
            path = stage / f"{kind}.h5"
            with spooled_kind(req, kind, path, progress_factory) as (attrs, arrays, group_attrs):
                write_dataset(path, attrs, arrays, group_attrs)
    refresh_card(req.out)  # a card lists every file's sha256: it follows the new files
    return [Path(req.out) / f"{kind}.h5" for kind in req.kinds]


def generate_shard(req: GenerateRequest, kind: str, progress_factory=None) -> Path:
    index, count = req.shard
    plan = plan_kind(req, kind)
    start, stop = shard_bounds(len(plan.units), index, count)
    units = plan.units[start:stop]
    progress = progress_factory(kind, sum(u.count for u in units)) if progress_factory else None
    path = shard_path(req.out, kind, index, count)
    with spool_rows(req, kind, units, path, progress) as rows:
        return write_shard(path, kind, req.content_key(), versions(), req.shard, (start, stop, len(plan.units)), rows)


def shard_bounds(num_units: int, index: int, count: int) -> tuple[int, int]:
    """Shard `index` of `count`: a contiguous range of the work units (some are empty if count > num_units)."""
    return index * num_units // count, (index + 1) * num_units // count

