"""A trained run as rows of the evaluation table: the method itself and its DRS extra row.

Wraps `ndiv_train.sample.TrainedRun` (the trainer's documented API) in the `evaluation.evaluate.Sampler`
methods; one test state at a time, so held-out states of the dense file are the conditioning.
"""
from __future__ import annotations

import numpy as np
import torch

from ndiv_data.errors import NdivError
from ndiv_train.evaluation.truth import StateTruth, Truth

DRS_BURN_IN = 10_000
DRS_PERCENTILE = 80.0
DRS_EPS = 1e-6
DRS_MAX_ROUNDS = 200


class RunSampler:
    """The method row: actions from G at the test state, next states from F."""

    def __init__(self, run):
        self.run = run

    def sample(self, state: StateTruth, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.run.sample_actions(state.state[None], state.image[None], n, rng=rng)[0].astype(np.float64)

    def predict(self, state: StateTruth, actions: np.ndarray) -> np.ndarray:
        return self.run.predict_next_state(state.state[None], state.image[None], actions[None])[0].astype(np.float64)

    def prior(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.run.draw_latents(1, n, rng)[0]

    def decode(self, state: StateTruth, z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """G's actions for the latents z; `rng` draws the conditioning noise of a sample_cond_noise run (only)."""
        actions = self.run.sample_actions(state.state[None], state.image[None], len(z), z=z[None], rng=rng)
        return actions[0].astype(np.float64)


class DrsSampler(RunSampler):
    """Discriminator rejection sampling (Azadi et al. 2019) with the run's critic as the logit.

    F(x) = D(x) - D_max - log(1 - exp(D(x) - D_max - eps)), accepted with probability
    sigmoid(F(x) - gamma); D_max is the running maximum (starting from a burn-in), gamma the
    80th percentile of F over the burn-in. The hinge critic is not a calibrated logit, so this is
    the paper's recipe applied to an uncalibrated score: an extra row, never the method's row.
    """

    prior = None  # rejection changes which samples are kept, not the latent map: no interpolation row

    @torch.no_grad()
    def _critic(self, state: StateTruth, actions: np.ndarray) -> np.ndarray:
        feature = self.run.conditioning(state.state[None], state.image[None])
        a = torch.as_tensor(np.asarray(actions, np.float32)[None], device=self.run.device)
        return self.run.nets["disc"](a, feature).reshape(-1).cpu().numpy().astype(np.float64)

    @staticmethod
    def _f(logits: np.ndarray, d_max: float) -> np.ndarray:
        delta = logits - d_max
        return delta - np.log1p(-np.exp(np.minimum(delta - DRS_EPS, -DRS_EPS)))

    def sample(self, state: StateTruth, n: int, rng: np.random.Generator) -> np.ndarray:
        burn = super().sample(state, DRS_BURN_IN, rng)
        logits = self._critic(state, burn)
        d_max = float(logits.max())
        gamma = float(np.percentile(self._f(logits, d_max), DRS_PERCENTILE))
        kept, have = [], 0
        for _ in range(DRS_MAX_ROUNDS):
            cand = super().sample(state, max(n, 1024), rng)
            logits = self._critic(state, cand)
            d_max = max(d_max, float(logits.max()))
            accept = rng.random(len(cand)) < 1.0 / (1.0 + np.exp(-(self._f(logits, d_max) - gamma)))
            kept.append(cand[accept])
            have += int(accept.sum())
            if have >= n:
                break
        if have < n:
            raise NdivError(f"DRS accepted only {have} of the {n} samples needed in {DRS_MAX_ROUNDS} rounds")
        return np.concatenate(kept)[:n]


class CheckSampler(RunSampler):
    """G's draws kept by the learned outcome check (sample/outcome_check.py): n / KEEP candidates drawn, F
    predicts each one's outcome, and the n the check finds likeliest valid are kept, in the order drawn."""

    prior = None  # a filter changes which samples are kept, not the latent map: no interpolation row

    def __init__(self, run, check):
        super().__init__(run)
        self.check = check

    def sample(self, state: StateTruth, n: int, rng: np.random.Generator) -> np.ndarray:
        from ndiv_train.sample.outcome_check import KEEP, likeliest

        cand = super().sample(state, int(np.ceil(n / KEEP)), rng)
        return cand[likeliest(self.check.probability(state.image, self.predict(state, cand)), n)]


def open_run_samplers(run_dir, truth: Truth, drs: bool = True, f_current: str = "read", drawing=None,
                      check: bool = False):
    """(row, seed, {row: sampler}, the run's sparse file) of a run, checked against the dense file; the
    row is the method, or the method marked with its variant (ndiv+codes), so variants never merge.
    F predicts from `f_current` (TrainedRun.f_current), "fitted" refined on `drawing` (TrainedRun.drawing).
    `check`: add the row `<method>+check`, G's draws kept by an outcome check fitted here (the run's seed)
    on the training file, which needs `drawing`."""
    from ndiv_train.sample import load_run

    run = load_run(run_dir)
    run.f_current, run.drawing = f_current, drawing
    if check and drawing is None:
        raise NdivError("the outcome check draws F's outcomes on the task's drawing: it needs the drawing")
    if run.info.task != truth.task:
        raise NdivError(f"{run_dir} was trained on task {run.info.task}, but the dense file is task {truth.task}")
    if not (np.allclose(run.info.action_low, truth.low) and np.allclose(run.info.action_high, truth.high)):
        raise NdivError(f"{run_dir} and {truth.path} use different action boxes")
    row = run.config.label  # the method, or e.g. ndiv+codes for a latent with a discrete part
    samplers = {row: RunSampler(run)}
    if drs and "disc" in run.nets:
        samplers[f"{row}+drs"] = DrsSampler(run)
    if check:
        from ndiv_train.sample.outcome_check import fit_check

        samplers[f"{row}+check"] = CheckSampler(run, fit_check(run, seed=int(run.config.seed)))
    return row, int(run.config.seed), samplers, run.data_path
