"""What a task is: its states, action box, hidden valid set, simulator and renderer.

A task is data plus a few functions. Adding one means a new file in this folder and one line in
the registry (tasks/__init__.py), or a subclass in another package registered through an entry point
(docs/tasks-from-packages.md); generation, files, previews and the trainer need nothing else.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ndiv_data import render
from ndiv_data.errors import NdivError

# Independent random streams, keyed by purpose, so that (seed, purpose, state id, block) fixes
# every draw whatever the number of workers or shards (np.random.SeedSequence spawn keys).
STREAM_STATE = 1
STREAM_REGION = 2
STREAM_SPARSE = 3
STREAM_DENSE = 4
STREAM_SPLIT = 5
CELL_MODES = ("shared", "per_state")
KEEPOUT_RGB = (120, 120, 120)


def check_cells(params) -> None:
    """A task's `cells` parameter must name a mode; one NdivError line otherwise."""
    if params.cells not in CELL_MODES:
        raise NdivError(f"unknown cells {params.cells!r} (choose one of {', '.join(CELL_MODES)})")


def rng_for(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key)))


@dataclass(frozen=True)
class StateField:
    name: str
    units: str
    size: int
    description: str


class Task:
    """Base class; subclasses set the class attributes and implement the methods."""

    name: str
    summary: str
    action_names: tuple[str, ...]
    action_units: tuple[str, ...]
    action_low: np.ndarray
    action_high: np.ndarray
    state_fields: tuple[StateField, ...]
    fixed_state = False  # True: one state, shared by the sparse and dense files
    default_states = 1  # training states in sparse.h5
    default_test_states = 1  # held-out states in dense.h5
    params: object  # a frozen dataclass of simulation and rendering parameters

    # Convention: __init__(**overrides) builds `params` from keyword overrides, so that
    # get_task(info.task, **info.sim_params) rebuilds the task exactly as a file recorded it.

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    @property
    def state_dim(self) -> int:
        return sum(f.size for f in self.state_fields)

    def state_layout(self) -> dict:
        fields, start = [], 0
        for f in self.state_fields:
            fields.append({"name": f.name, "units": f.units, "start": start, "stop": start + f.size,
                           "description": f.description})
            start += f.size
        return {"dim": start, "fields": fields}

    def sim_params(self) -> dict:
        return dataclasses.asdict(self.params)

    def view_half(self) -> float:
        """Half-width (m) of the square region the images show: the table plus a margin."""
        return 1.08 * float(self.params.half_extent)

    def state_point(self, states: np.ndarray) -> np.ndarray:
        """One (x, y) point per state, in metres, for scatter plots; by default the first two numbers."""
        return np.asarray(states)[:, :2]

    # --- to implement -------------------------------------------------------------------------
    def make_state(self, rng: np.random.Generator) -> np.ndarray:
        """One initial state (S,) float32."""
        raise NotImplementedError

    def make_region(self, state: np.ndarray, rng: np.random.Generator):
        """The hidden valid set of one state: a constraints region."""
        raise NotImplementedError

    def simulate(self, states: np.ndarray, actions: np.ndarray, device: str = "cpu") -> np.ndarray:
        """Next states (N, S) float32 for states (N, S) and actions (N, A) in physical units."""
        raise NotImplementedError

    def outcome_valid(self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray,
                      simulated: bool = True) -> np.ndarray:
        """Outcome limits checked after simulation (N,) bool; by default every outcome is allowed.
        `simulated = False`: next_states are a model's prediction, so the checks that only a simulated
        rest state can meet (the rope's segment lengths) are skipped."""
        return np.ones(len(actions), dtype=bool)

    def render(self, states: np.ndarray, size: int) -> np.ndarray:
        """Top-down RGB images (N, size, size, 3) uint8."""
        raise NotImplementedError

    def draw_actions(self, image: np.ndarray, state: np.ndarray, actions: np.ndarray, colors) -> np.ndarray:
        """The state image with actions drawn on it (arrows), for previews."""
        raise NotImplementedError

    # --- shared -------------------------------------------------------------------------------
    def state_for(self, seed: int, state_id: int) -> np.ndarray:
        return np.asarray(self.make_state(rng_for(seed, STREAM_STATE, state_id)), dtype=np.float32)

    def region_for(self, seed: int, state_id: int, state: np.ndarray):
        """The hidden valid set of a state. With `cells = "shared"` its cells come from one stream of the seed,
        the same for every state (the state still shapes the set through the outcome limits); with
        "per_state" from the state id's own stream."""
        key = (STREAM_REGION,) if getattr(self.params, "cells", "per_state") == "shared" else (STREAM_REGION, state_id)
        return self.make_region(state, rng_for(seed, *key))

    def draw_keepouts(self, images: np.ndarray, states: np.ndarray) -> None:
        """Paint each state's keep-out disc (grey) into its image in place, when `show_keepout` is set."""
        if not getattr(self.params, "show_keepout", False):
            return
        view, size = self.view_half(), images.shape[1]
        for img, state in zip(images, states):
            x, y, r = self.keepout(state)
            render.disc(img, render.world_to_pixel(np.array([x, y]), view, size), r, view, KEEPOUT_RGB)

    def sample_box(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(self.action_low, self.action_high, size=(n, self.action_dim))
