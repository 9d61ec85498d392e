"""Several runs' forward models as one: each predicts, and the prediction is their mean.

    from ndiv_train.sample import load_run
    from ndiv_train.sample.forward_mean import MeanForward
    fs = [load_run(f"runs/rope-f-s{s}") for s in range(3)]
    run.forward_from(MeanForward(fs))     # run's proposals ranked by the mean of the three F

An ensemble of forward models trained on one file with different seeds: their errors are partly
independent, so the mean is nearer the truth than any one of them (rope, the three F-only runs given
the state, ndiv seed 0's samples: 1.02 cm against 1.13-1.14 cm alone; docs/results.md). Each run keeps
its own f_current; setting the mean's sets them all.
"""
from __future__ import annotations

import numpy as np

from ndiv_data.errors import NdivError


class MeanForward:
    """The mean of `runs`' F (TrainedRun.forward_from takes it where it takes one run)."""

    def __init__(self, runs):
        self.runs = list(runs)
        if not self.runs:
            raise NdivError("a mean of forward models needs at least one run")
        files = {r.data_path.resolve() for r in self.runs}
        if len(files) > 1:
            raise NdivError("the forward models of a mean must be trained on one file, got "
                            + ", ".join(sorted(map(str, files))))
        currents = {r.f_current for r in self.runs}
        if len(currents) > 1:
            raise NdivError(f"the forward models of a mean read the current state alike, got {sorted(currents)}")
        self.data_path = self.runs[0].data_path
        self.run_dir = "mean of " + ", ".join(str(r.run_dir) for r in self.runs)

    @property
    def f_current(self) -> str:
        return self.runs[0].f_current

    @f_current.setter
    def f_current(self, value: str) -> None:
        """Every run's F reads its current state from `value` (TrainedRun.f_current)."""
        for run in self.runs:
            run.f_current = value

    @property
    def f_symmetric(self) -> bool:
        """Whether every run's F averages a chain's symmetries (TrainedRun.f_symmetric)."""
        return all(r.f_symmetric for r in self.runs)

    @f_symmetric.setter
    def f_symmetric(self, value: bool) -> None:
        for run in self.runs:
            run.f_symmetric = value

    def predict_next_state(self, states, images, actions) -> np.ndarray:
        """(M, n, S): the mean of the runs' predictions (TrainedRun.predict_next_state)."""
        return np.mean([r.predict_next_state(states, images, actions) for r in self.runs], axis=0)

    def predict_next_image(self, states, images, actions) -> np.ndarray:
        raise NdivError("a mean of forward models predicts next states, not images")
