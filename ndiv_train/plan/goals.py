"""A goal for action proposals: a target next state, or the part of it that matters, and how near is near.

A goal names a next state in physical units (the file's `state_layout`) and the fields of it that count:
all of them (the default), some by name (`fields=("position",)`: the capsule's centre, not its heading),
or one point of a point field (`point=39`: the rope's free end). The distance of a predicted or simulated
next state to the goal is the forward model's error measure restricted to that part (mean point distance
in cm over the metre fields, mean wrapped angle difference in degrees over the radian fields), and its
`ratio` is the larger of the two divided by the tolerance (specs/evaluation.md, section 8): a next state
is at the goal when ratio <= 1. Proposals are ranked by that ratio, so a goal with a position and a
heading weighs each by its own tolerance.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ndiv_data.errors import NdivError
from ndiv_train.evaluation.forward_error import ANGLE_KEY, POSITION_KEY, row_errors

# The default tolerances of a goal per task (specs/evaluation.md, section 8).
TOLERANCES = {
    "ball": {POSITION_KEY: 2.0},
    "roller": {POSITION_KEY: 2.0, ANGLE_KEY: 10.0},
    "rope": {POSITION_KEY: 1.0},
}


@dataclass(frozen=True)
class Goal:
    """target (S,) next state, physical units; fields: names of `state_layout` fields (None: all);
    point: one point (x, y) of the point fields, by index (None: every point); tolerance: {pos_cm,
    angle_deg} (None: the task's default)."""

    target: np.ndarray
    fields: tuple[str, ...] | None = None
    point: int | None = None
    tolerance: dict | None = field(default=None)

    def part(self, layout: dict) -> dict:
        """The layout restricted to the goal's part: a state_layout with only the fields (or the point) kept."""
        fields = layout["fields"]
        if self.fields is not None:
            names = [f["name"] for f in fields]
            unknown = [n for n in self.fields if n not in names]
            if unknown:
                raise NdivError(f"goal field {unknown[0]!r} is not a field of this task's state "
                                f"(fields: {', '.join(names)})")
            fields = [f for f in fields if f["name"] in self.fields]
        if self.point is not None:
            points = [f for f in fields if f["units"] == "m" and (f["stop"] - f["start"]) % 2 == 0]
            count = sum((f["stop"] - f["start"]) // 2 for f in points)
            if not 0 <= self.point < count:
                raise NdivError(f"goal point {self.point} is out of range: the goal's fields hold {count} points")
            fields, left = [], self.point
            for f in points:
                n = (f["stop"] - f["start"]) // 2
                if left < n:
                    start = f["start"] + 2 * left
                    fields = [dict(f, start=start, stop=start + 2)]
                    break
                left -= n
        return {"dim": layout["dim"], "fields": fields}

    def tolerances(self, task: str) -> dict:
        if self.tolerance is not None:
            return dict(self.tolerance)
        if task not in TOLERANCES:
            raise NdivError(f"no default goal tolerance for task {task!r}: pass one (pos_cm, angle_deg)")
        return dict(TOLERANCES[task])

    def check(self, layout: dict) -> "Goal":
        target = np.asarray(self.target, np.float64).reshape(-1)
        if target.shape != (layout["dim"],):
            raise NdivError(f"the goal has {target.size} numbers; this task's next state has {layout['dim']} "
                            f"({', '.join(f['name'] for f in layout['fields'])})")
        if not np.all(np.isfinite(target)):
            raise NdivError("the goal state has a non-finite number")
        self.part(layout)
        return self


def goal_distance(layout: dict, task: str, goal: Goal, next_states: np.ndarray) -> dict:
    """{pos_cm, angle_deg, ratio}, one value per row of next_states (N, S): their distance to the goal's
    part; ratio = max over the goal's units of distance / tolerance (<= 1: at the goal)."""
    next_states = np.asarray(next_states, np.float64).reshape(-1, layout["dim"])
    target = np.repeat(np.asarray(goal.target, np.float64).reshape(1, -1), len(next_states), axis=0)
    errors = row_errors(goal.part(layout), next_states, target)
    tol = goal.tolerances(task)
    ratio = np.zeros(len(next_states))
    for key, value in errors.items():
        if value is not None:
            if key not in tol:
                raise NdivError(f"the goal measures {key} but its tolerance has none: give {key}")
            ratio = np.maximum(ratio, value / float(tol[key]))
    return {k: v for k, v in errors.items() if v is not None} | {"ratio": ratio}
