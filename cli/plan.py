"""What `ndiv-train propose` and `ndiv-train interpolate` share: the state, the goal and the outputs."""
from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import numpy as np

from ndiv_data.errors import NdivError


def numbers(text: str, what: str) -> np.ndarray:
    """Comma-separated numbers, or a .npy file of them."""
    if text.endswith(".npy"):
        try:
            return np.load(text).astype(np.float64).reshape(-1)
        except (OSError, ValueError) as exc:
            raise NdivError(f"{what}: cannot read {text} ({exc})") from None
    try:
        return np.array([float(v) for v in text.split(",") if v.strip()], np.float64)
    except ValueError:
        raise NdivError(f"{what} must be comma-separated numbers or a .npy file, got {text!r}") from None


def state_input(run, data: Optional[Path], state: Optional[int], vector: Optional[str], image: Optional[Path]):
    """The state to propose at: a row of --data (default: the run's training file), a vector or an image."""
    from ndiv_data import outcomes

    given = [x is not None for x in (state, vector, image)]
    if sum(given) != 1:
        raise NdivError("give the state one way: --state ROW (of --data), --state-vector or --image")
    source = data or run.data_path
    if state is not None:
        inp = outcomes.state_from_file(source, state)
    elif vector is not None:
        inp = outcomes.state_from_vector(run.data_path, numbers(vector, "--state-vector"))
    else:
        if run.config.state_encoder != "conv":
            raise NdivError(f"{run.run_dir} reads state vectors (state_encoder = {run.config.state_encoder}), "
                            "not images: give --state or --state-vector")
        inp = outcomes.state_from_image(run.data_path, image)
    if inp.task != run.info.task:
        raise NdivError(f"{source} is a {inp.task} file; the run was trained on {run.info.task}")
    return inp


def state_vector(run, inp) -> np.ndarray:
    """The state vector G and F are given: the input's, or zeros for an image alone (which state_input
    accepts for conv-encoder runs only: they read the image, not the vector)."""
    return inp.state if inp.state is not None else np.zeros(run.info.state_dim, np.float32)


def picture(run, inp, goal, actions, predicted, checked) -> np.ndarray:
    """The state with the actions, their predicted outcomes, the goal and (verified) the true outcomes."""
    from ndiv_data import outcomes

    return outcomes.proposal_picture(inp, actions, predicted, goal.target, goal.part(run.info.state_layout),
                                     None if checked is None else checked["next_states"],
                                     goal.tolerances(run.info.task).get("pos_cm"))


def goal_of(run, goal: Optional[str], goal_data: Optional[Path], goal_row: Optional[int], fields: List[str],
            point: Optional[int], tol_cm: Optional[float], tol_deg: Optional[float]):
    """The goal: a next-state vector (--goal; with --goal-field or --goal-point, the numbers of that part
    alone will do) or the next state of row --goal-row of --goal-data; --goal-field and --goal-point
    choose the part that counts."""
    from ndiv_data.io.reader import NdivDataset
    from ndiv_train.plan import TOLERANCES, Goal

    layout = run.info.state_layout
    if (goal is None) == (goal_row is None):
        raise NdivError("give the goal one way: --goal NUMBERS or --goal-row ROW (of --goal-data)")
    if goal is not None:
        target = numbers(goal, "--goal")
        part = Goal(np.zeros(layout["dim"]), tuple(fields) or None, point).part(layout)["fields"]
        if target.size != layout["dim"] and target.size == sum(f["stop"] - f["start"] for f in part):
            full, start = np.zeros(layout["dim"]), 0  # the part alone: the rest of the vector is not read
            for f in part:
                full[f["start"]:f["stop"]] = target[start:start + f["stop"] - f["start"]]
                start += f["stop"] - f["start"]
            target = full
    else:
        path = goal_data or run.data_path
        with NdivDataset(path) as ds:
            if not 0 <= goal_row < ds.info.num_samples:
                raise NdivError(f"--goal-row must be a row 0..{ds.info.num_samples - 1} of {path}, got {goal_row}")
            target = ds.array("next_state")[goal_row].astype(np.float64)
    tol = None
    if tol_cm is not None or tol_deg is not None:
        given = {k: v for k, v in (("pos_cm", tol_cm), ("angle_deg", tol_deg)) if v is not None}
        tol = TOLERANCES.get(run.info.task, {}) | given
    return Goal(target, tuple(fields) or None, point, tol).check(layout)


def write_outputs(answer: dict, out: Optional[Path], png: Optional[Path], picture) -> list[str]:
    """answer as JSON (stdout when out is None) and the picture as a PNG; the lines to print."""
    from ndiv_data import render

    text = json.dumps(answer, indent=1)
    lines = []
    if out is None:
        print(text)
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.write_text(text + "\n")
        tmp.replace(out)
        lines.append(f"wrote {out}")
    if png is not None:
        png.parent.mkdir(parents=True, exist_ok=True)
        render.write_png(png, picture())
        lines.append(f"wrote {png}")
    return lines
