"""The ground truth of an evaluation, read once from a dense file (specs/evaluation.md, section 1).

Per test state: the truth half and the oracle half of its rows, its hidden region, and the
next-state frame fitted on the truth half (the frame every next-state metric is computed in).
Pure NumPy/h5py (no torch, no Warp).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ndiv_data.errors import DatasetError
from ndiv_data.io import schema
from ndiv_data.io.reader import NdivDataset
from ndiv_data.io.verify import verified_info

MAX_JSD_FEATURES = 4  # next states with more components are projected on the truth's leading axes
BOX_MARGIN = 0.1  # the next-state JSD grid extends 10 % of the truth's range on each side


@dataclass(frozen=True)
class StateFrame:
    """The truth-fitted frame of next states: centred, one isotropic scale, <= 4 JSD features."""

    mean: np.ndarray
    scale: float
    axes: np.ndarray  # (S, k) projection for the JSD features
    low: np.ndarray
    high: np.ndarray

    @classmethod
    def fit(cls, truth_next: np.ndarray) -> "StateFrame":
        x = np.asarray(truth_next, np.float64)
        mean = x.mean(0)
        scale = float(np.sqrt(((x - mean) ** 2).sum(1).mean())) or 1.0  # a truth that never moves: unscaled
        centred = (x - mean) / scale
        if x.shape[1] <= MAX_JSD_FEATURES:
            axes = np.eye(x.shape[1])
        else:
            axes = np.linalg.svd(centred, full_matrices=False)[2][:MAX_JSD_FEATURES].T
        feats = centred @ axes
        lo, hi = feats.min(0), feats.max(0)
        pad = BOX_MARGIN * np.maximum(hi - lo, 1e-6)
        return cls(mean, scale, axes, lo - pad, hi + pad)

    def standardise(self, next_states: np.ndarray) -> np.ndarray:
        return (np.asarray(next_states, np.float64) - self.mean) / self.scale

    def features(self, next_states: np.ndarray) -> np.ndarray:
        return self.standardise(next_states) @ self.axes


@dataclass
class StateTruth:
    row: int  # row in the dense file's states table
    state: np.ndarray
    image: np.ndarray
    region: object  # ndiv_data.constraints region, physical units
    actions: np.ndarray  # truth half, normalised
    labels: np.ndarray
    next_states: np.ndarray
    oracle_actions: np.ndarray
    oracle_next: np.ndarray
    frame: StateFrame


@dataclass
class Truth:
    """Everything an evaluation compares with, read once from a dense file."""

    path: str
    task: str
    low: np.ndarray
    high: np.ndarray
    sim_params: dict
    n: int
    states: list[StateTruth]
    seed: int = 0  # the generation seed of the dense file
    state_ids: tuple[int, ...] = ()  # the task's id of each test state (states/id)
    state_set: str | None = None  # the file's `state_set` (None: written before the attribute)
    info: object = None  # the dense file's DatasetInfo (its generation, for the pairing check)

    @property
    def seen(self) -> bool:
        """True for a seen-states file: the test states are training states of the sparse file."""
        return self.state_set == "seen"

    def normalize(self, actions: np.ndarray) -> np.ndarray:
        return 2.0 * (np.asarray(actions, np.float64) - self.low) / (self.high - self.low) - 1.0

    def denormalize(self, actions: np.ndarray) -> np.ndarray:
        return (np.asarray(actions, np.float64) + 1.0) * 0.5 * (self.high - self.low) + self.low


def load_truth(dense_path, n: int | None = None, max_states: int | None = None) -> Truth:
    """Split each state's dense rows into the truth and oracle halves of n rows (default: half).

    The file is verified as `ndiv-data validate` does first (sidecar and whole-file sha256 included).
    """
    verified_info(dense_path)
    with NdivDataset(dense_path) as ds:
        if ds.info.kind != "dense" or not ds.info.has_constraint:
            raise DatasetError(f"{dense_path} is a {ds.info.kind} file; evaluation needs a dense file (with the hidden constraint)")
        index = ds.array("state_index")
        actions, next_states = ds.array("action"), ds.array("next_state")
        images, states = ds.array("states/image"), ds.array("states/state")
        rows = range(min(ds.info.num_states, max_states or ds.info.num_states))
        counts = np.bincount(index, minlength=ds.info.num_states)
        half = int(min(counts[list(rows)]) // 2)
        n = half if n is None else int(n)
        if not 1 < n <= half:
            raise DatasetError(f"--n {n} is out of range: {dense_path} has {2 * half} rows per state, so n must lie in [2, {half}]")
        out = []
        for r in rows:
            sel = np.flatnonzero(index == r)
            a, s = actions[sel], next_states[sel]
            region = ds.constraint(r)
            out.append(StateTruth(
                row=r, state=states[r], image=images[r], region=region,
                actions=ds.normalize_action(a[:n]).astype(np.float64), labels=region.component(a[:n]),
                next_states=s[:n].astype(np.float64),
                oracle_actions=ds.normalize_action(a[n:2 * n]).astype(np.float64),
                oracle_next=s[n:2 * n].astype(np.float64), frame=StateFrame.fit(s[:n]),
            ))
        ids = tuple(int(i) for i in ds.array("states/id")[list(rows)])
        return Truth(str(dense_path), ds.info.task, ds.info.action_low, ds.info.action_high,
                     ds.info.sim_params, n, out, ds.info.seed, ids, schema.state_set(ds.file.attrs), ds.info)


