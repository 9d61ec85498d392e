"""The forward model's error in physical units (specs/evaluation.md, section 3), read off the state layout.

A state's fields (the file's `state_layout`) say what its numbers are: a field in metres holds planar
points (x0, y0, x1, y1, ...), a field in radians holds angles. The error of a predicted next state
against the simulated one is then the mean distance between corresponding points in centimetres (the
ball's and the capsule's centre, the rope's 40 particles) and the mean wrapped angle difference in
degrees (the capsule's heading). Every predictor is scored by this one function: the forward model F,
`no-move` (the next state is the current state) and the simulator itself (0 by construction).
"""
from __future__ import annotations

import numpy as np

POSITION_KEY, ANGLE_KEY = "pos_cm", "angle_deg"


def _fields(layout: dict, units: str) -> list[slice]:
    return [slice(f["start"], f["stop"]) for f in layout["fields"] if f["units"] == units]


def row_errors(layout: dict, predicted: np.ndarray, actual: np.ndarray) -> dict:
    """{pos_cm, angle_deg}, one value per row (N,): the mean point distance (cm) over the metre fields
    and the mean |wrapped angle difference| (degrees) over the radian fields; None where the layout has
    no such field."""
    p, a = np.asarray(predicted, np.float64), np.asarray(actual, np.float64)
    if p.shape != a.shape:
        raise ValueError(f"predicted {p.shape} and actual {a.shape} next states differ in shape")
    points = [(p[:, s] - a[:, s]).reshape(len(p), -1, 2) for s in _fields(layout, "m") if (s.stop - s.start) % 2 == 0]
    angles = [np.angle(np.exp(1j * (p[:, s] - a[:, s]))) for s in _fields(layout, "rad")]
    pos = np.concatenate([np.linalg.norm(d, axis=-1) for d in points], axis=1).mean(1) * 100.0 if points else None
    ang = np.degrees(np.abs(np.concatenate(angles, axis=1)).mean(1)) if angles else None
    return {POSITION_KEY: pos, ANGLE_KEY: ang}


def physical_error(layout: dict, predicted: np.ndarray, actual: np.ndarray) -> dict:
    """{pos_cm, angle_deg}: row_errors averaged over the rows."""
    rows = row_errors(layout, predicted, actual)
    return {k: None if v is None else float(np.mean(v)) for k, v in rows.items()}


def forward_scores(layout: dict, current: np.ndarray, simulated: np.ndarray, predicted: np.ndarray | None) -> dict:
    """The re-simulation's physical-unit scores of one row at one state: F's error (`fwd_*`, when the
    row predicts next states), no-move's (`nomove_*`) and the simulator's (`sim_*`), all by physical_error."""
    simulated = np.asarray(simulated, np.float64)
    still = np.repeat(np.asarray(current, np.float64)[None], len(simulated), axis=0)
    out = {}
    for name, guess in (("fwd", predicted), ("nomove", still), ("sim", simulated)):
        if guess is not None:
            out |= {f"{name}_{k}": v for k, v in physical_error(layout, guess, simulated).items() if v is not None}
    return out
