"""The training data of one sparse.h5, in memory as tensors, read through ndiv_data's reader.

A dense file is refused (it is the evaluation ground truth); so is any file `ndiv-data validate`
rejects: the full check runs first, sidecar and whole-file sha256 included (ndiv_data/io/verify.py).
Actions are normalised to [-1, 1] with the file's action_low/high; low-dimensional states are
standardised with the training states' mean and std (kept in every checkpoint).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ndiv_data.errors import DatasetError, NdivError
from ndiv_data.io.reader import DatasetInfo, NdivDataset
from ndiv_data.io.verify import verified_info

DEFAULT_DATA_ROOT = Path("data")


def find_default_data(root: Path = DEFAULT_DATA_ROOT) -> Path:
    """The one `root/*/sparse.h5` that `ndiv-data generate TASK` wrote; a clear error for none or several."""
    found = sorted(root.glob("*/sparse.h5")) + ([root / "sparse.h5"] if (root / "sparse.h5").exists() else [])
    if not found:
        raise NdivError(f"no training data under {root}/: run `ndiv-data generate ball` first, or pass --data PATH/sparse.h5")
    if len(found) > 1:
        options = " or ".join(f"--data {p}" for p in found)
        raise NdivError(f"several training sets under {root}/: pass {options}")
    return found[0]


@dataclass
class Standardizer:
    """x -> (x - mean) / std per column; constant columns (std 0) keep std 1."""

    mean: torch.Tensor
    std: torch.Tensor

    @classmethod
    def fit(cls, x: np.ndarray) -> "Standardizer":
        x = np.asarray(x, np.float64)
        std = x.std(0)
        return cls(torch.tensor(x.mean(0), dtype=torch.float32),
                   torch.tensor(np.where(std > 1e-8, std, 1.0), dtype=torch.float32))

    def to(self, device) -> "Standardizer":
        return Standardizer(self.mean.to(device), self.std.to(device))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def inverse(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean


def open_training_file(path) -> DatasetInfo:
    """Verify `path` as training data: a valid ndiv sparse file (dense files are for evaluation only)."""
    path = Path(path)
    if path.is_dir():
        hint = f" (did you mean --data {path / 'sparse.h5'}?)" if (path / "sparse.h5").exists() else ""
        raise DatasetError(f"{path} is a folder, not a dataset file{hint}")
    info = verified_info(path)
    if info.kind != "sparse":
        raise DatasetError(f"{path} is a {info.kind} evaluation file, not training data: train on the sparse.h5 beside it")
    return info


class TrainingData:
    """Tensors of the training split (and the states table), on `device`."""

    def __init__(self, path, device: str = "cpu", info: DatasetInfo | None = None):
        """`info`: the file's DatasetInfo when the caller has validated it already (a RunPlan has)."""
        self.path = Path(path).resolve()
        self.info = info if info is not None else open_training_file(path)
        with NdivDataset(path) as ds:
            rows = np.sort(ds.split("train"))
            if rows.size == 0:
                raise DatasetError(f"{path}: the train split is empty")
            action = ds.normalize_action(ds.array("action")[rows])
            state_index = ds.array("state_index")[rows].astype(np.int64)
            next_state = ds.array("next_state")[rows]
            next_image = ds.array("next_image")[rows]
            self.states_state = torch.from_numpy(ds.array("states/state")).to(device)
            self.states_image = torch.from_numpy(ds.array("states/image")).to(device)
        self.state_norm = Standardizer.fit(np.concatenate([self.states_state.cpu().numpy(), next_state]))
        self.state_norm = self.state_norm.to(device)
        self.action = torch.from_numpy(action).to(device)
        self.state_index = torch.from_numpy(state_index).to(device)
        self.next_state = torch.from_numpy(next_state).to(device)
        self.next_image = torch.from_numpy(next_image).to(device)
        self._index_table(state_index)

    def _index_table(self, state_index: np.ndarray) -> None:
        """Per state, its training rows padded into one (M_train, max_count) table for batched draws."""
        states, counts = np.unique(state_index, return_counts=True)
        table = np.zeros((len(states), counts.max()), np.int64)
        for k, s in enumerate(states):
            found = np.flatnonzero(state_index == s)
            table[k, : len(found)] = found
        self.train_states = torch.from_numpy(states.astype(np.int64))  # state rows that have training samples
        self.row_table = torch.from_numpy(table)
        self.row_counts = torch.from_numpy(counts.astype(np.int64))

    @property
    def num_rows(self) -> int:
        return len(self.action)

    def draw_states(self, count: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """(k, state rows): `count` distinct training states (all of them when there are fewer)."""
        k = torch.randperm(len(self.train_states), generator=gen)[: min(count, len(self.train_states))]
        return k, self.train_states[k]

    def draw_rows(self, k: torch.Tensor, per_state: int, gen: torch.Generator) -> torch.Tensor:
        """(len(k), per_state) training rows of the chosen states, drawn with replacement."""
        u = torch.rand(len(k), per_state, generator=gen)
        pick = (u * self.row_counts[k, None]).long()
        return torch.gather(self.row_table[k], 1, pick).to(self.action.device)

    def draw_pooled_rows(self, groups: int, per_group: int, gen: torch.Generator) -> torch.Tensor:
        """(groups, per_group) training rows of any state, drawn uniformly with replacement."""
        return torch.randint(0, self.num_rows, (groups, per_group), generator=gen).to(self.action.device)
