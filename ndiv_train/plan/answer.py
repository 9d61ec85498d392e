"""The answer of `ndiv-train propose` as one JSON-ready dict: the goal, then each proposal with its action
in physical units, F's predicted outcome and distance to the goal, D's score and, when the proposals
were run through the simulator (`verified`, from ndiv_data.outcomes.verify), the true outcome, its
distance to the goal, whether the action was valid and whether it reached the goal."""
from __future__ import annotations

import numpy as np

from ndiv_train.plan.goals import Goal, goal_distance
from ndiv_train.plan.propose import Proposals


def _floats(x) -> list:
    return np.asarray(x, np.float64).round(6).tolist()


def _distance(d: dict, i: int) -> dict:
    return {key: round(float(v[i]), 6) for key, v in d.items()}


def proposal_answer(run, goal: Goal, props: Proposals, source: str, verified: dict | None = None) -> dict:
    layout, task = run.info.state_layout, run.info.task
    names = list(run.info.action_names)
    true_dist = goal_distance(layout, task, goal, verified["next_states"]) if verified is not None else None
    rows = []
    for i in range(len(props.actions)):
        row = {"rank": i + 1, "action": dict(zip(names, _floats(props.actions[i]))),
               "normalized_action": _floats(props.normalized[i]),
               "predicted_next_state": _floats(props.predicted[i]),
               "predicted_distance": _distance(props.distance, i),
               "plausibility": None if props.plausibility is None else round(float(props.plausibility[i]), 6)}
        if verified is not None:
            row |= {"simulated_next_state": _floats(verified["next_states"][i]),
                    "simulated_distance": _distance(true_dist, i),
                    "cell_valid": bool(verified["cell_valid"][i]), "outcome_valid": bool(verified["outcome_valid"][i]),
                    "valid": bool(verified["valid"][i]),
                    "at_goal": bool(verified["valid"][i] and true_dist["ratio"][i] <= 1.0)}
        rows.append(row)
    out = {"run": str(run.run_dir), "checkpoint_step": run.step, "method": run.method, "task": task, "state": source,
           "goal": {"target": _floats(goal.target), "fields": list(goal.fields) if goal.fields else None,
                    "point": goal.point, "tolerance": goal.tolerances(task)},
           "forward_model": run.forward_model, "candidates": props.candidates, "proposals": rows}
    if verified is not None:
        out["verified"] = {"valid": int(np.sum(verified["valid"])), "at_goal": sum(r["at_goal"] for r in rows),
                           "of": len(rows)}
    return out


def interpolation_answer(run, path: dict, verified: dict | None = None) -> dict:
    """The decoded latent path (interpolate()) as JSON: per point t, the action, F's outcome, D's score
    and its predicted validity (D's score >= 0, the hinge's boundary between real and generated; None
    for a run without D), with `verified` the true outcome and validity."""
    names = list(run.info.action_names)
    points = []
    for i, t in enumerate(path["t"]):
        score = None if path["plausibility"] is None else float(path["plausibility"][i])
        row = {"t": round(float(t), 6), "action": dict(zip(names, _floats(path["actions"][i]))),
               "predicted_next_state": _floats(path["predicted"][i]),
               "plausibility": None if score is None else round(score, 6),
               "predicted_valid": None if score is None else bool(score >= 0.0)}
        if verified is not None:
            row |= {"simulated_next_state": _floats(verified["next_states"][i]), "valid": bool(verified["valid"][i])}
        points.append(row)
    out = {"run": str(run.run_dir), "method": run.method, "task": run.info.task, "forward_model": run.forward_model,
           "points": points}
    if verified is not None:
        out["verified"] = {"valid": int(np.sum(verified["valid"])), "of": len(points)}
    return out
