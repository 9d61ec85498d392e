"""One row's scores at one test state: the metrics of specs/evaluation.md on its samples.

Every row of the table (a method, an extra row, a reference) goes through `score_sample`, so the
reference rows are computed by exactly the code that scores the methods.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ndiv_train.evaluation import metrics
from ndiv_train.evaluation.truth import StateTruth, Truth

JSD_BINS = 20
INTERP_PAIRS = 100
INTERP_POINTS = np.linspace(0.0, 1.0, 11)[1:-1]  # t = 0.1 .. 0.9


@dataclass(frozen=True)
class Metric:
    key: str
    label: str
    higher_is_better: bool


METRICS = (
    Metric("fd", "FD (action)", False),
    Metric("sw", "SW (action)", False),
    Metric("jsd", "JSD (action)", False),
    Metric("next_fd", "FD (next state)", False),
    Metric("next_sw", "SW (next state)", False),
    Metric("next_jsd", "JSD (next state)", False),
    Metric("validity", "validity", True),
    Metric("coverage", "coverage", True),
    Metric("density", "density", True),
    Metric("precision", "precision", True),
    Metric("recall", "recall", True),
    Metric("modes", "modes hit", True),
    Metric("interp_validity", "interp. validity", True),
    Metric("resim_error", "re-sim error", False),
    Metric("outcome_validity", "outcome validity", True),
    Metric("resim_fd", "FD (re-sim state)", False),
    Metric("resim_sw", "SW (re-sim state)", False),
    Metric("resim_jsd", "JSD (re-sim state)", False),
    Metric("fwd_pos_cm", "F error, position (cm)", False),
    Metric("fwd_angle_deg", "F error, angle (deg)", False),
    Metric("nomove_pos_cm", "no-move error, position (cm)", False),
    Metric("nomove_angle_deg", "no-move error, angle (deg)", False),
    Metric("sim_pos_cm", "simulator error, position (cm)", False),
    Metric("sim_angle_deg", "simulator error, angle (deg)", False),
)
METRIC_BY_KEY = {m.key: m for m in METRICS}


def score_actions(actions: np.ndarray, state: StateTruth, truth: Truth) -> dict:
    """Action-space scores of normalised actions (n, A) against the state's truth half."""
    actions = np.asarray(actions, np.float64)
    labels = state.region.component(truth.denormalize(actions))
    modes, hit = metrics.mode_coverage(labels, state.labels, state.region.num_components)
    return {
        "fd": metrics.frechet_distance(actions, state.actions),
        "sw": metrics.sliced_wasserstein(actions, state.actions),
        "jsd": metrics.jensen_shannon(actions, state.actions, -1.0, 1.0, JSD_BINS),
        "validity": metrics.validity(labels),
        **metrics.manifold_scores(state.actions, actions),
        "modes": modes, "modes_hit": hit, "num_modes": state.region.num_components,
    }


def score_next(next_states: np.ndarray, state: StateTruth, prefix: str = "next_") -> dict:
    """Next-state scores in the truth's frame (section 1): FD and SW standardised, JSD on <= 4 features."""
    frame = state.frame
    x, t = frame.standardise(next_states), frame.standardise(state.next_states)
    return {
        f"{prefix}fd": metrics.frechet_distance(x, t),
        f"{prefix}sw": metrics.sliced_wasserstein(x, t),
        f"{prefix}jsd": metrics.jensen_shannon(frame.features(next_states), frame.features(state.next_states),
                                               frame.low, frame.high, JSD_BINS),
    }


def score_sample(actions: np.ndarray, next_states, state: StateTruth, truth: Truth) -> dict:
    out = score_actions(actions, state, truth)
    if next_states is not None:
        out.update(score_next(next_states, state))
    else:
        out.update({"next_fd": None, "next_sw": None, "next_jsd": None})
    return out


def interpolation_validity(decode, prior, state: StateTruth, truth: Truth, rng: np.random.Generator) -> dict:
    """Fraction valid of interior points on latent segments whose two endpoints decode to valid actions.

    `prior(n, rng)` draws latents (n, dz); `decode(z)` maps them to normalised actions (n, A).
    """
    za, zb = prior(INTERP_PAIRS, rng), prior(INTERP_PAIRS, rng)
    ends = np.concatenate([za, zb])
    end_labels = state.region.component(truth.denormalize(decode(ends)))
    la, lb = end_labels[:INTERP_PAIRS], end_labels[INTERP_PAIRS:]
    keep = (la >= 0) & (lb >= 0)
    if not keep.any():
        return {"interp_validity": None, "interp_bridge": None, "interp_segments": 0}
    t = INTERP_POINTS[None, :, None]
    points = (1.0 - t) * za[keep][:, None] + t * zb[keep][:, None]  # (pairs, points, dz)
    labels = state.region.component(truth.denormalize(decode(points.reshape(-1, za.shape[1]))))
    return {
        "interp_validity": float((labels >= 0).mean()),
        "interp_bridge": float((la[keep] != lb[keep]).mean()),
        "interp_segments": int(keep.sum()),
    }


def mean_over_states(per_state: list[dict]) -> dict:
    """Unweighted mean over test states of each metric (None where no state has a value)."""
    keys = sorted({k for d in per_state for k in d})
    out = {}
    for k in keys:
        values = [d[k] for d in per_state if d.get(k) is not None]
        out[k] = float(np.mean(values)) if values else None
    return out
