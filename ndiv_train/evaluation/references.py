"""The reference rows of every table (specs/evaluation.md, section 4): oracle, train, smoothed, gaussian,
uniform.

`oracle` is the dense file's second half of rows; `train`, `smoothed` (evaluation/smoothing.py),
`gaussian` and `uniform` come from the sparse file's training split. On a seen-states file
(dense_seen.h5, `state_set = "seen"`) the test states are training states, and `train`, `smoothed` and
`gaussian` use each state's own training actions.
Pure NumPy/h5py (no torch, no Warp).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ndiv_data.errors import DatasetError
from ndiv_data.io.pairing import check_pair
from ndiv_data.io.reader import NdivDataset
from ndiv_data.io.verify import verified_info
from ndiv_train.evaluation import smoothing
from ndiv_train.evaluation.truth import StateTruth, Truth

REFERENCES = ("oracle", "train", "smoothed", "gaussian", "uniform")
MIN_STATE_ACTIONS = 2  # a state's own Gaussian reference needs a covariance


@dataclass
class TrainSamples:
    """The sparse file's training-split actions (normalised) and, for a fixed-state task, next states.

    `per_state` (seen-states files): test-state row -> that state's own (actions, next states).
    `kernel_std`: the `smoothed` row's, picked on the pooled training actions (0: `train` resampled).
    """

    actions: np.ndarray
    next_states: np.ndarray | None
    per_state: dict | None = None
    kernel_std: float = 0.0

    def for_state(self, row: int) -> tuple[np.ndarray, np.ndarray | None]:
        return self.per_state[row] if self.per_state is not None else (self.actions, self.next_states)


def check_seen_source(ds: NdivDataset, truth: Truth) -> None:
    """A seen-states file must come from this sparse file: same task, seed, state ids and state vectors."""
    where = f"{truth.path} (seen states of task {truth.task}, seed {truth.seed})"
    if ds.info.task != truth.task or ds.info.seed != truth.seed:
        raise DatasetError(f"{ds.path} (task {ds.info.task}, seed {ds.info.seed}) is not the sparse file {where} "
                           "was generated with")
    ids, states = ds.array("states/id"), ds.array("states/state")
    for k, (sid, state) in enumerate(zip(truth.state_ids, truth.states)):
        if k >= len(ids) or ids[k] != sid or states[k].tobytes() != np.asarray(state.state, np.float32).tobytes():
            raise DatasetError(f"{ds.path} does not hold state id {sid} of {where} as its row {k}: "
                               "not the sparse file it was generated with")


def seen_samples(ds: NdivDataset, train: np.ndarray, truth: Truth) -> dict:
    """Test-state row -> its own training-split actions (normalised) and their simulated next states."""
    index = ds.array("state_index")[train]
    actions, next_states = ds.array("action")[train], ds.array("next_state")[train]
    out = {}
    for k, state in enumerate(truth.states):
        mine = index == k
        if mine.sum() < MIN_STATE_ACTIONS:
            raise DatasetError(f"{ds.path}: state id {truth.state_ids[k]} has {int(mine.sum())} training actions; "
                               f"the seen-states references need at least {MIN_STATE_ACTIONS}")
        out[state.row] = (ds.normalize_action(actions[mine]).astype(np.float64), next_states[mine].astype(np.float64))
    return out


def load_train(sparse_path, truth: Truth) -> TrainSamples:
    """The train references from a verified sparse file generated with the dense file (io/pairing.py)."""
    check_generated_together(sparse_path, truth)
    with NdivDataset(sparse_path) as ds:
        if ds.info.kind != "sparse":
            raise DatasetError(f"{sparse_path} is a {ds.info.kind} file; the train references need the sparse file")
        if ds.info.task != truth.task or not np.allclose(ds.info.action_low, truth.low) \
                or not np.allclose(ds.info.action_high, truth.high):
            raise DatasetError(f"{sparse_path} (task {ds.info.task}) does not match the dense file {truth.path} (task {truth.task})")
        train = ds.split("train")
        actions = ds.normalize_action(ds.array("action")[train]).astype(np.float64)
        fixed = ds.info.num_states == 1 and len(truth.states) == 1 and np.allclose(
            ds.array("states/state")[0], truth.states[0].state)
        next_states = ds.array("next_state")[train].astype(np.float64) if fixed else None
        h = smoothing.pick_std(actions)
        if not truth.seen:
            return TrainSamples(actions, next_states, kernel_std=h)
        check_seen_source(ds, truth)
        return TrainSamples(actions, next_states, seen_samples(ds, train, truth), kernel_std=h)


def check_generated_together(sparse_path, truth: Truth) -> None:
    """Verify the sparse file and refuse a dense file of another request (seed, task parameters, ...)."""
    info = verified_info(sparse_path)
    if info.kind != "sparse":
        raise DatasetError(f"{sparse_path} is a {info.kind} file; the train references need the sparse file")
    check_pair(info, truth.info, "the sparse file")


def check_seen_sparse(sparse_path, truth: Truth) -> None:
    """check_seen_source on a sparse file given by path (e.g. the one a run was trained on)."""
    with NdivDataset(sparse_path) as ds:
        check_seen_source(ds, truth)


def reference_samples(state: StateTruth, train: TrainSamples, n: int, rng: np.random.Generator,
                      smooth_rng: np.random.Generator) -> dict:
    """name -> (normalised actions, next states or None) for the five reference rows.

    `train`, its smoothed replay and the Gaussian fitted to it: the pooled training actions, or on a
    seen-states file the state's own. `smoothed` draws from `smooth_rng`, so adding it left every other
    row's draws as they were.
    """
    actions, next_states = train.for_state(state.row)
    dim = actions.shape[1]
    mean, cov = actions.mean(0), np.atleast_2d(np.cov(actions, rowvar=False))
    periodic = smoothing.periodic_dims(state.region, dim)
    return {
        "oracle": (state.oracle_actions, state.oracle_next),
        "train": (actions, next_states),
        "smoothed": (smoothing.smoothed(actions, train.kernel_std, n, periodic, smooth_rng), None),
        "gaussian": (rng.multivariate_normal(mean, cov, size=n), None),
        "uniform": (rng.uniform(-1.0, 1.0, size=(n, dim)), None),
    }
