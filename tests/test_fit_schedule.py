"""The stage-2 schedules in a fit: the learning-rate decay, the samples_start stretch, and resuming runs
that follow them."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from ndiv_data.errors import NdivError
from ndiv_train.sample import load_run
from ndiv_train.train.checkpoint import list_checkpoints, load_checkpoint
from ndiv_train.train.config import TrainConfig
from ndiv_train.train.fit import fit
from ndiv_train.train.runs import plan_run
from tests.train_data import TINY, final_models, train


def test_run_killed_mid_schedule_resumes_exactly(tiny, tmp_path):
    """With the lr schedule, G's moving average, several D steps, latent codes and instance noise: drop the last
    checkpoint of a finished run (as if killed after step 20) and resume to the same weights."""
    cfg = dict(method="ndiv", ae_steps=10, steps=20, checkpoint_every=10, ema=0.9, lr_decay="linear", d_steps=2,
               latent_codes=3, real_noise=0.05)
    train(tiny, tmp_path / "full", **cfg)
    shutil.copytree(tmp_path / "full", tmp_path / "part")
    list_checkpoints(tmp_path / "part")[-1].unlink()
    fit(plan_run(None, tmp_path / "part", True, {}), progress=False)
    full, part = final_models(tmp_path / "full"), final_models(tmp_path / "part")
    assert set(full) == set(part) and "gen_ema" in full
    for net in full:
        for name, value in full[net].items():
            assert torch.equal(value, part[net][name]), f"{net}.{name} differs after resume"


def test_resume_refuses_a_new_length_under_a_decaying_lr(tiny, tmp_path):
    """lr_decay=linear spans `steps`: a longer resume would bend the schedule mid-run, unlike a fresh run of that
    length, so it is refused; the same length resumes (the test above), and so does a new length without decay.
    So is a samples_start stretch, which ends at a fraction of the steps."""
    train(tiny, tmp_path / "r", method="ndiv", ae_steps=5, steps=10, lr_decay="linear")
    with pytest.raises(NdivError, match=r"lr_decay=linear keeps its steps \(10\)"):
        plan_run(None, tmp_path / "r", True, {"steps": 20})
    train(tiny, tmp_path / "flat", method="ndiv", ae_steps=5, steps=10)
    assert plan_run(None, tmp_path / "flat", True, {"steps": 20}).cfg.steps == 20
    train(tiny, tmp_path / "n", method="ndiv", ae_steps=5, steps=10, samples_start=4, samples_start_until=0.5)
    with pytest.raises(NdivError, match=r"samples_start=4 keeps its steps \(10\)"):  # its switch is a fraction too
        plan_run(None, tmp_path / "n", True, {"steps": 20})


def test_linear_lr_decay_reaches_zero_and_ema_lags_the_generator(tiny, tmp_path):
    train(tiny, tmp_path / "r", method="ndiv", ae_steps=5, steps=20, lr_decay="linear", ema=0.9)
    saved = load_checkpoint(list_checkpoints(tmp_path / "r")[-1])
    last_lr = saved["optimizers"]["gen"]["param_groups"][0]["lr"]
    assert last_lr == pytest.approx(TINY.get("lr_g", TrainConfig().lr_g) / 20)  # the lr of the 20th (last) stage-2 step
    gen, ema = saved["models"]["gen"], saved["models"]["gen_ema"]
    assert set(gen) == set(ema) and any(not torch.equal(gen[k], ema[k]) for k in gen)
    run = load_run(tmp_path / "r")
    s, img, _ = run.load_states(tiny)
    z = run.draw_latents(len(s), 50, rng=0)
    with torch.no_grad():
        feature = run.features(s, img)
        want = run.nets["gen_ema"](feature, torch.as_tensor(z)).clamp(-1, 1).numpy()
    assert np.array_equal(run.sample_actions(s, img, 50, z=z), want)  # sampling uses the moving average


def test_samples_start_is_a_run_at_that_n_then_switches(tiny, tmp_path):
    """Over its whole stage 2, samples_start = 4 trains the same nets, bit for bit, as N = 4 with ndiv_lambda
    scaled by 4 / 8. Over its first half, the run equals that one up to the switch and leaves it after; resumed
    from inside the stretch, it equals the uninterrupted run."""
    every = dict(ae_steps=10, steps=40, checkpoint_every=10, keep_checkpoints=5)
    train(tiny, tmp_path / "start", ndiv_lambda=10.0, samples_start=4, samples_start_until=1.0, **every)
    train(tiny, tmp_path / "plain", ndiv_lambda=5.0, samples_per_state=4, **every)
    train(tiny, tmp_path / "full", ndiv_lambda=10.0, samples_start=4, samples_start_until=0.5, **every)

    def same(a, b):
        return all(torch.equal(v, b[net][k]) for net in a for k, v in a[net].items())

    ckpt = lambda run, i: load_checkpoint(list_checkpoints(tmp_path / run)[i])["models"]  # noqa: E731
    assert same(ckpt("plain", -1), ckpt("start", -1))
    assert same(ckpt("full", 2), ckpt("start", 2))  # step 30: the end of the first 20 stage-2 steps
    assert not same(ckpt("full", -1), ckpt("start", -1))  # from step 30 on N = 8
    shutil.copytree(tmp_path / "full", tmp_path / "part")
    for path in list_checkpoints(tmp_path / "part")[2:]:  # as if killed at step 20, inside the N = 4 stretch
        path.unlink()
    fit(plan_run(None, tmp_path / "part", True, {}), progress=False)
    assert same(ckpt("full", -1), ckpt("part", -1))
