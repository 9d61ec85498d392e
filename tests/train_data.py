"""Tiny synthetic sparse/dense files for the trainer's tests (no Warp, well under a second each).

Every state s has two clusters of actions, centred at +/-c_s, so a model that ignores the state or
drops a mode is visible; next_state = state + action (padded), images are flat colours per state.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ndiv_data.io import schema
from ndiv_data.io.writer import write_dataset
from ndiv_train.train.checkpoint import list_checkpoints, load_checkpoint
from ndiv_train.train.fit import fit
from ndiv_train.train.runs import plan_run

# the trainer's tests fit small nets on these files
TINY = {"hidden": 32, "feature_dim": 8, "latent_dim": 2, "ae_batch": 8, "samples_per_state": 8, "log_every": 5}


def train(data, out, **values):
    """A fit of the TINY nets (and `values` over them) on `data`, into `out`."""
    return fit(plan_run(data, out, False, TINY | values), progress=False)


def final_models(run_dir) -> dict:
    """The networks' tensors of a run's last checkpoint."""
    return load_checkpoint(list_checkpoints(run_dir)[-1])["models"]


def cluster_centres(num_states: int, action_dim: int) -> np.ndarray:
    """(M, A) centres in the normalised box, one per state (the clusters are at +c and -c)."""
    t = np.linspace(0.25, 0.6, num_states)[:, None]
    return np.repeat(t, action_dim, axis=1) * np.where(np.arange(action_dim) % 2, -1.0, 1.0)


def write_tiny(path: Path, num_states: int = 2, per_state: int = 24, state_dim: int = 3, action_dim: int = 2,
               image_size: int = 16, kind: str = "sparse", task: str = "tiny", seed: int = 0,
               noise: float = 0.03, action_units: list[str] | None = None) -> Path:
    rng = np.random.default_rng(seed)
    low, high = -2.0 * np.ones(action_dim), 2.0 * np.ones(action_dim)
    centres = cluster_centres(num_states, action_dim)
    states = rng.normal(size=(num_states, state_dim)).astype(np.float32)
    index = np.repeat(np.arange(num_states), per_state).astype(np.int32)
    sign = np.where(rng.random(len(index)) < 0.5, -1.0, 1.0)[:, None]
    norm_action = np.clip(sign * centres[index] + noise * rng.normal(size=(len(index), action_dim)), -1, 1)
    action = ((norm_action + 1) * 0.5 * (high - low) + low).astype(np.float32)
    next_state = states[index].copy()
    k = min(state_dim, action_dim)
    next_state[:, :k] += action[:, :k]
    colours = (np.linspace(40, 220, num_states)[:, None] * np.ones(3)).astype(np.uint8)
    images = np.broadcast_to(colours[:, None, None, :], (num_states, image_size, image_size, 3)).copy()
    next_images = images[index].copy()
    next_images[:, : image_size // 2] = (np.abs(action[:, :1, None]) * 60).astype(np.uint8)[:, None]
    n = len(index)
    arrays = {"action": action, "state_index": index, "next_state": next_state.astype(np.float32),
              "next_image": next_images, "states/id": np.arange(num_states, dtype=np.int64),
              "states/state": states, "states/image": images}
    group_attrs = {}
    if kind == "sparse":
        perm = rng.permutation(n)
        cut = max(1, n // 10)
        arrays["splits/train"], arrays["splits/val"] = np.sort(perm[cut:]).astype(np.int64), np.sort(perm[:cut]).astype(np.int64)
    else:
        arrays["constraint/component"] = (sign[:, 0] > 0).astype(np.int16)
        arrays["constraint/params/low"] = np.zeros((num_states, 2, action_dim), np.float32)
        arrays["constraint/params/high"] = np.ones((num_states, 2, action_dim), np.float32)
        arrays["constraint/params/period"] = np.zeros((num_states, action_dim), np.float32)
        group_attrs["constraint"] = {"family": "boxes", "num_components": np.full(num_states, 2, np.int32),
                                     "description": "test"}
    attrs = {
        "schema": schema.SCHEMA_NAME, "schema_version": schema.SCHEMA_VERSION, "task": task, "kind": kind,
        "seed": seed, "num_states": num_states, "num_samples": n,
        "action_names": [f"a{i}" for i in range(action_dim)], "action_units": action_units or ["m"] * action_dim,
        "action_low": low, "action_high": high,
        "state_layout": {"dim": state_dim, "fields": [{"name": "x", "units": "m", "start": 0, "stop": state_dim,
                                                       "description": "test state"}]},
        "image_size": image_size, "sim_params": {}, "generator": {"ndiv": "test"},
    }
    return write_dataset(path, attrs, arrays, group_attrs)
