"""`ndiv-train evaluate`: score a run's samples (and the reference rows) against a dense file.

The loop is visible here: read the truth, then per test state draw n actions from every row,
predict their next states, score them with `scoring.score_sample`, and write `eval.json` (the
format of specs/evaluation.md, section 6) plus `samples.npz` for re-simulation and the figures.
A row is anything with the `Sampler` methods, so the references, the trained methods and any
extra rows go through the same code. The eval JSON records the dense file's `state_set`: "seen" for
a seen-states file (dense_seen.h5, training states; specs/evaluation.md, section 7).
"""
from __future__ import annotations

import io
import json
import time
from pathlib import Path
from typing import Protocol

import numpy as np

from ndiv_data.errors import NdivError
from ndiv_data.io.atomic import write_bytes_atomic, write_text_atomic
from ndiv_train.evaluation import scoring
from ndiv_train.evaluation.references import (REFERENCES, TrainSamples, check_generated_together,
                                              check_seen_sparse, load_train, reference_samples)
from ndiv_train.evaluation.truth import StateTruth, Truth, load_truth

EVAL_SCHEMA = "ndiv.eval"
EVAL_VERSION = 1
KEEP_SAMPLES = 2000  # actions per row and state saved for re-simulation and figures


class Sampler(Protocol):
    """A row of the table. `prior`/`decode` are optional (latent models: safe interpolation)."""

    def sample(self, state: StateTruth, n: int, rng: np.random.Generator) -> np.ndarray:
        """n normalised actions (n, A) for one test state."""

    def predict(self, state: StateTruth, actions: np.ndarray) -> np.ndarray | None:
        """Next states (n, S) its forward model predicts for normalised actions, or None."""


def _row_samples(name, sampler, state, n, rng, refs):
    """A row's normalised actions at one state and the next states it predicts (None without a model)."""
    if name in REFERENCES:
        return refs[name]
    actions = np.asarray(sampler.sample(state, n, rng), np.float64)
    return actions, sampler.predict(state, actions)


def evaluate_samplers(truth: Truth, train: TrainSamples, samplers: dict, seed: int = 0,
                      progress=None) -> tuple[dict, dict]:
    """({"rows": metric means over states, "per_state": per-state scores}, samples) of the method rows in
    `samplers` plus the five references; `samples` holds the kept actions and next states per row and state."""
    rng = np.random.default_rng(seed)
    names = list(samplers) + list(REFERENCES)
    per_state = {name: [] for name in names}
    samples = {}
    for state in truth.states:
        refs = reference_samples(state, train, truth.n, rng, np.random.default_rng((seed, state.row)))
        keep = rng.permutation(truth.n)[:KEEP_SAMPLES]
        samples[f"truth/{state.row}/actions"] = truth.denormalize(state.actions[keep])
        samples[f"truth/{state.row}/next"] = state.next_states[keep]
        samples[f"state/{state.row}/image"] = state.image
        samples[f"state/{state.row}/state"] = state.state
        for name in names:
            actions, next_states = _row_samples(name, samplers.get(name), state, truth.n, rng, refs)
            scores = scoring.score_sample(actions, next_states, state, truth)
            sampler = samplers.get(name)
            if getattr(sampler, "prior", None) is not None:  # latent models: safe interpolation
                scores.update(scoring.interpolation_validity(
                    lambda z: sampler.decode(state, z, rng), sampler.prior, state, truth, rng))
            per_state[name].append(scores)
            samples[f"{name}/{state.row}/actions"] = truth.denormalize(actions[:KEEP_SAMPLES])
            if next_states is not None:
                samples[f"{name}/{state.row}/next"] = np.asarray(next_states)[:KEEP_SAMPLES]
            if progress:
                progress(1)
    rows = {name: scoring.mean_over_states(per_state[name]) for name in names}
    return {"rows": rows, "per_state": per_state}, samples


def write_eval(out: Path, result: dict, samples: dict) -> Path:
    """eval.json and its samples.npz beside it, each atomically; the json last, so an eval.json is never
    newer than the samples it describes."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()  # built in memory: its size is checked against the free space before writing
    np.savez_compressed(buffer, **{k: np.asarray(v) for k, v in samples.items()})
    write_bytes_atomic(samples_path(out), buffer.getvalue())
    write_text_atomic(out, json.dumps(result, indent=1, sort_keys=True))
    return out


def samples_path(eval_json: Path) -> Path:
    return Path(eval_json).with_name(Path(eval_json).stem + "_samples.npz")


def read_eval(path) -> dict:
    path = Path(path)
    if path.is_dir():
        path = path / "eval.json"
    if not path.exists():
        raise NdivError(f"no evaluation at {path} (run `ndiv-train evaluate` first)")
    try:
        result = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise NdivError(f"{path} is not valid JSON ({exc})") from None
    if result.get("schema") != EVAL_SCHEMA:
        raise NdivError(f"{path} is not an ndiv evaluation (no schema {EVAL_SCHEMA!r})")
    if result.get("eval_version") != EVAL_VERSION:
        raise NdivError(f"{path} is evaluation version {result.get('eval_version')}, this ndiv reads {EVAL_VERSION}: re-run evaluate")
    result["_path"] = str(path)
    return result


def evaluate(truth: Truth, train: TrainSamples, samplers: dict, meta: dict, seed: int, progress=None):
    """The eval.json payload (and samples) of `samplers` against `truth`, with provenance in `meta`."""
    start = time.perf_counter()
    body, samples = evaluate_samplers(truth, train, samplers, seed, progress)
    result = {"schema": EVAL_SCHEMA, "eval_version": EVAL_VERSION, "task": truth.task, "seed": seed,
              "dense": truth.path, "n": truth.n, "num_states": len(truth.states),
              "state_set": truth.state_set or "held_out", **meta, **body}
    result["runtime_s"] = round(time.perf_counter() - start, 2)
    return result, samples


def evaluate_run(run_dir, dense, out, sparse=None, n=None, max_states=None, progress_factory=None,
                 f_current: str = "read", drawing=None, check: bool = False) -> dict:
    """Evaluate a trained run (and its extra rows) against `dense`; write `out` (eval.json). F predicts the
    next states from `f_current` (TrainedRun.f_current; "fitted" refined on `drawing`, TrainedRun.drawing);
    `check` adds the `<method>+check` row (method_rows.CheckSampler, on `drawing`)."""
    from ndiv_train.evaluation.method_rows import open_run_samplers

    truth = load_truth(dense, n=n, max_states=max_states)
    method, seed, samplers, run_sparse = open_run_samplers(run_dir, truth, f_current=f_current, drawing=drawing,
                                                           check=check)
    sparse = sparse or run_sparse
    if sparse is None:
        raise NdivError(f"{run_dir} does not say which sparse file it was trained on: pass --sparse")
    if run_sparse is not None and Path(run_sparse).resolve() != Path(sparse).resolve():
        check_generated_together(run_sparse, truth)  # the run's own training file, too, must match
        if truth.seen:
            check_seen_sparse(run_sparse, truth)  # the states must be the ones the run was trained on
    train = load_train(sparse, truth)
    total = len(truth.states) * (len(samplers) + len(REFERENCES))
    progress = progress_factory(total) if progress_factory else None
    meta = {"method": method, "run": str(run_dir), "sparse": str(sparse), "f_current": f_current}
    result, samples = evaluate(truth, train, samplers, meta, seed, progress)
    write_eval(out, result, samples)
    return result


def summary_lines(result: dict, keys=("jsd", "sw", "fd", "validity", "coverage", "modes", "next_jsd")) -> list[str]:
    """A short plain-text table of one evaluation (rows x a few metrics)."""
    widths = [max(10, len(k)) + 1 for k in keys]
    lines = [f"{'row':<14}" + "".join(f"{k:>{w}}" for k, w in zip(keys, widths))]
    for name, scores in result["rows"].items():
        cells = "".join(f"{'-' if scores.get(k) is None else format(scores[k], '.4f'):>{w}}"
                        for k, w in zip(keys, widths))
        lines.append(f"{name:<14}{cells}")
    return lines
