"""A state to act on, and the true outcome of actions there: what `ndiv-train propose --verify` reports.

A state comes from a row of an ndiv file (its vector, image, id and the file's generation seed), from a
state vector (rendered as the file's images are) or from an image alone (which can be proposed for but
not verified: the simulator needs the vector). `verify` simulates actions from the state with the
file's physics and checks each against the task's hidden valid set, rebuilt from the generation seed
exactly as `ndiv-data generate` drew it: the action in a valid cell and its outcome within the limits
(table edge, keep-out disc, self-contact; specs/tasks.md). No torch here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ndiv_data import render
from ndiv_data.errors import NdivError
from ndiv_data.io.reader import NdivDataset


@dataclass
class StateInput:
    task: str
    sim_params: dict
    seed: int  # the generation seed of the file the state belongs to (its hidden cells)
    image: np.ndarray  # (H, W, 3) uint8
    state: np.ndarray | None  # (S,) float32; None for an image alone
    state_id: int | None  # the task's id of the state (None: a vector or an image)
    source: str

    def task_object(self):
        from ndiv_data.tasks import get_task

        return get_task(self.task, **self.sim_params)


def _info(path):
    with NdivDataset(path) as ds:
        return ds.info


def drawing(path):
    """The task's drawing of the file's states alone: states (N, S) and a size -> (N, size, size, 3) uint8,
    as the file's images draw them less the keep-out disc. `TrainedRun.drawing`: the drawing that
    f_current = "fitted" refines its fit on."""
    from ndiv_data.tasks import get_task

    info = _info(path)
    params = dict(info.sim_params)
    if "show_keepout" in params:
        params["show_keepout"] = False
    return get_task(info.task, **params).render


def state_from_file(path, row: int) -> StateInput:
    """Row `row` of the states table of any ndiv file."""
    with NdivDataset(path) as ds:
        info, count = ds.info, ds.info.num_states
        if not 0 <= row < count:
            raise NdivError(f"--state must be a row 0..{count - 1} of {path}'s states table, got {row}")
        state, image = ds.array("states/state")[row], ds.array("states/image")[row]
        state_id = int(ds.array("states/id")[row])
    return StateInput(info.task, dict(info.sim_params), info.seed, image, state.astype(np.float32), state_id,
                      f"{path} state {row}")


def state_from_vector(path, vector) -> StateInput:
    """A state vector of the task of file `path`, rendered at that file's image size."""
    info = _info(path)
    state = np.asarray(vector, np.float32).reshape(-1)
    if state.shape != (info.state_dim,):
        raise NdivError(f"a {info.task} state has {info.state_dim} numbers, got {state.size}")
    if not np.all(np.isfinite(state)):
        raise NdivError("the state vector has a non-finite number")
    inp = StateInput(info.task, dict(info.sim_params), info.seed, None, state, None, "a state vector")
    task = inp.task_object()
    image = task.render(state[None], info.image_size)
    task.draw_keepouts(image, state[None])
    inp.image = image[0]
    return inp


def state_from_image(path, png) -> StateInput:
    """A state image (PNG) of the task of file `path`, at that file's image size."""
    import cv2

    info = _info(path)
    bgr = cv2.imread(str(png), cv2.IMREAD_COLOR)
    if bgr is None:
        raise NdivError(f"{png} is not an image OpenCV can read")
    if bgr.shape[:2] != (info.image_size, info.image_size):
        size = info.image_size
        raise NdivError(f"{png} is {bgr.shape[1]}x{bgr.shape[0]}; the run's states are {size}x{size}")
    return StateInput(info.task, dict(info.sim_params), info.seed, bgr[..., ::-1].copy(), None, None, str(png))


def verify(inp: StateInput, actions, device: str = "cpu") -> dict:
    """Simulate actions (k, A), physical units, from the state: {next_states (k, S), cell_valid,
    outcome_valid, valid (k,) bool}; valid = in a valid cell and within the outcome limits."""
    if inp.state is None:
        raise NdivError(f"{inp.source} is an image alone: --verify needs the state vector "
                        "(give --state or --state-vector)")
    task = inp.task_object()
    cells = getattr(task.params, "cells", "per_state")
    if inp.state_id is None and cells != "shared":
        raise NdivError(f"{inp.task}'s hidden cells differ per state: verify a state given as a row of a file "
                        "(--state)")
    region = task.region_for(inp.seed, inp.state_id if inp.state_id is not None else 0, inp.state)
    return simulate_checked(task, region, inp.state, actions, device)


def simulate_checked(task, region, state, actions, device: str = "cpu") -> dict:
    """Simulate actions (k, A), physical units, from one state (S,) of `task` whose hidden set is `region`:
    {next_states (k, S), cell_valid, outcome_valid, valid (k,) bool}; valid = in a valid cell and within
    the outcome limits (what re-simulation scores as outcome validity, specs/evaluation.md)."""
    actions = np.asarray(actions, np.float32).reshape(-1, task.action_dim)
    starts = np.repeat(np.asarray(state, np.float32)[None], len(actions), axis=0)
    next_states = task.simulate(starts, actions, device)
    cell = region.component(actions) >= 0
    outcome = np.asarray(task.outcome_valid(starts, actions, next_states), bool)
    return {"next_states": next_states, "cell_valid": cell, "outcome_valid": outcome, "valid": cell & outcome}


GOAL_RGB, SIMULATED_RGB = (0, 0, 0), (20, 150, 40)
DOT = 0.008  # radius (m) of a predicted or simulated point


def proposal_picture(inp: StateInput, actions, predicted, goal, goal_layout: dict | None = None, simulated=None,
                     tolerance_cm: float | None = None, size: int = 384) -> np.ndarray:
    """The state enlarged to `size` px with the proposals as arrows (the best red, then towards yellow),
    each one's predicted next state in its colour (a dot per point, or a line for a chain), with
    `simulated` the true outcomes in green, and the goal in black (the fields of `goal_layout`, a
    state_layout of the part that counts; default all): a ring of the tolerance around a goal point."""
    task = inp.task_object()
    big = render.enlarge(inp.image, size)
    k = len(actions)
    shades = np.array([[220, 30 + 170 * i // max(k - 1, 1), 30] for i in range(k)], np.uint8)
    if inp.state is not None:
        big = task.draw_actions(big, inp.state, np.asarray(actions), shades)
    layout, view = task.state_layout(), task.view_half()

    def draw(vector, rgb, fields, mark):
        for f in fields:
            if f["units"] != "m" or (f["stop"] - f["start"]) % 2:
                continue
            px = render.world_to_pixel(np.asarray(vector[f["start"]:f["stop"]], np.float64).reshape(-1, 2), view, size)
            if len(px) > 1:
                render.polyline(big, px, 2 if mark == "goal" else 1, rgb)
            elif mark == "goal":
                render.ring(big, px[0], (tolerance_cm or 1.0) / 100.0, view, rgb, 2)
            elif mark == "simulated":
                render.ring(big, px[0], DOT, view, rgb, 2)
            else:
                render.disc(big, px[0], DOT, view, rgb)

    for vec, rgb in list(zip(predicted, shades))[::-1]:  # the best drawn last, on top
        draw(vec, tuple(int(c) for c in rgb), layout["fields"], "predicted")
    for vec in simulated if simulated is not None else []:
        draw(vec, SIMULATED_RGB, layout["fields"], "simulated")
    draw(np.asarray(goal, np.float64), GOAL_RGB, (goal_layout or layout)["fields"], "goal")
    lines = [("goal: black" + (", ring = tolerance" if tolerance_cm else "")) + "; arrows: proposals, red = best",
             "dots: predicted outcomes" + ("; green rings: simulated" if simulated is not None else "")]
    legend = np.full((16 * len(lines) + 6, size, 3), 255, np.uint8)
    for i, line in enumerate(lines):
        render.put_text(legend, line, (4, 14 + 16 * i), 0.4)
    return np.concatenate([legend, big])
