"""The stage-2 schedules as functions of the step: G's moving-average decay and the learning-rate factor."""
from __future__ import annotations

import pytest

from ndiv_data.errors import NdivError
from ndiv_train.train.config import TrainConfig


def test_ema_decay_warms_up_then_holds():
    cfg = TrainConfig(ae_steps=5, steps=10000, ema=0.999, lr_decay="linear")
    assert cfg.ema_decay(5) == pytest.approx(0.1)  # the first stage-2 step: mostly the new weights
    assert cfg.ema_decay(5 + 80) == pytest.approx(0.9)
    assert cfg.ema_decay(5 + 999) == pytest.approx(1000 / 1009)  # a window of ~10% of the steps so far
    assert cfg.ema_decay(5 + 9000) == 0.999
    assert [cfg.lr_factor(s) for s in (0, 5, 5005, 10004)] == [1.0, 1.0, 0.5, pytest.approx(0.0001)]


def test_lr_decay_start_holds_the_lr_then_falls_to_zero():
    """lr_decay_start = 0.5: the factor stays 1 over the first half of stage 2, then falls linearly to 0."""
    late = TrainConfig(ae_steps=5, steps=10000, lr_decay="linear", lr_decay_start=0.5)
    assert [late.lr_factor(s) for s in (0, 5, 2005, 5005, 7505, 10004)] == [1.0, 1.0, 1.0, 1.0, 0.5,
                                                                          pytest.approx(0.0002)]
    plain = TrainConfig(ae_steps=5, steps=10000, lr_decay="linear")
    assert all(plain.lr_factor(s) == 1.0 - (s - 5) / 10000 for s in range(5, 10005, 7))  # 0 is the old formula
    with pytest.raises(NdivError, match=r"lr_decay_start must lie in \[0, 1\), got 1.0"):
        TrainConfig(lr_decay="linear", lr_decay_start=1.0).check()


def test_samples_start_draws_fewer_samples_first_with_the_ndiv_weight_scaled():
    """samples_start = 128 over the first 0.25 of stage 2: N = 128 and ndiv_lambda * 128 / 512 there, then the
    config itself; nothing else changes."""
    cfg = TrainConfig(ae_steps=5, steps=1000, samples_per_state=512, ndiv_lambda=80.0, samples_start=128,
                      samples_start_until=0.25).check()
    early = cfg.at_step(5)
    assert (early.samples_per_state, early.ndiv_lambda, early.samples_start) == (128, 20.0, 0)
    assert {k: v for k, v in early.to_dict().items() if k not in ("samples_per_state", "ndiv_lambda", "samples_start")} \
        == {k: v for k, v in cfg.to_dict().items() if k not in ("samples_per_state", "ndiv_lambda", "samples_start")}
    assert cfg.at_step(5 + 249).samples_per_state == 128 and cfg.at_step(5 + 250) is cfg
    assert TrainConfig(samples_per_state=512).at_step(300) == TrainConfig(samples_per_state=512)
    for bad, match in (({"samples_start": 1}, "samples_start must be at least 2"),
                       ({"samples_start_until": 1.5}, r"samples_start_until must lie in \[0, 1\]")):
        with pytest.raises(NdivError, match=match):
            TrainConfig(**bad).check()
