"""`ndiv-train sample` and the load_run API the evaluation builds on."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from ndiv_cli.common import run as run_cli
from ndiv_cli.train import app
from ndiv_train.train.fit import fit
from ndiv_train.train.runs import plan_run
from ndiv_train.sample import load_run
from tests.train_data import write_tiny

TINY = {"hidden": 32, "feature_dim": 8, "latent_dim": 3, "ae_batch": 8, "samples_per_state": 8,
        "ae_steps": 5, "steps": 10}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sample")
    sparse = write_tiny(folder / "sparse.h5", num_states=3)
    write_tiny(folder / "dense.h5", num_states=2, kind="dense", seed=5)
    fit(plan_run(sparse, folder / "run", False, TINY), progress=False)
    return folder


def test_sample_file_follows_the_dataset_conventions(trained, tmp_path, capsys):
    out = tmp_path / "samples.h5"
    code = run_cli(app, "ndiv-train", ["sample", "--run", str(trained / "run"), "--n", "50", "--out", str(out),
                                       "--images"])
    assert code == 0, capsys.readouterr().err
    with h5py.File(out, "r") as f:
        assert f.attrs["schema"] == "ndiv.samples" and f.attrs["method"] == "ndiv"
        assert f.attrs["num_states"] == 3 and f.attrs["num_samples"] == 150 and f.attrs["latent_dim"] == 3
        assert json.loads(f.attrs["action_names"]) == ["a0", "a1"]
        action, index = f["action"][()], f["state_index"][()]
        assert action.shape == (150, 2) and f["next_state"].shape == (150, 3) and f["latent"].shape == (150, 3)
        assert f["next_image"].shape == (150, 16, 16, 3) and f["next_image"].dtype == np.uint8
        assert (index == np.repeat(np.arange(3), 50)).all()
        assert f["states/state"].shape == (3, 3) and f["states/image"].shape == (3, 16, 16, 3)
        assert np.all(action >= f.attrs["action_low"]) and np.all(action <= f.attrs["action_high"])
        assert "sha256" in f["action"].attrs


def test_held_out_states_of_a_dense_file(trained, tmp_path, capsys):
    out = tmp_path / "s.h5"
    argv = ["sample", "--run", str(trained / "run"), "--n", "20", "--out", str(out), "--data",
            str(trained / "dense.h5"), "--states", "1"]
    assert run_cli(app, "ndiv-train", argv) == 0, capsys.readouterr().err
    with h5py.File(out, "r") as f:
        assert f["action"].shape == (20, 2) and json.loads(f.attrs["source_rows"]) == [1]
        with h5py.File(trained / "dense.h5", "r") as d:
            assert np.array_equal(f["states/state"][0], d["states/state"][1])
    code = run_cli(app, "ndiv-train", argv[:-1] + ["7"])
    err = capsys.readouterr().err
    assert code == 1 and "--states must be rows 0..1" in err


def test_load_run_api(trained):
    run = load_run(trained / "run")
    assert run.latent_dim == 3 and run.latent_prior == "uniform" and run.step == 15
    s, img, ids = run.load_states(trained / "sparse.h5")
    z = run.draw_latents(3, 40, rng=1)
    a = run.sample_actions(s, img, 40, z=z)
    assert a.shape == (3, 40, 2) and np.abs(a).max() <= 1
    assert np.array_equal(a, run.sample_actions(s, img, 40, rng=1))  # same rng, same latents, same actions
    assert not np.array_equal(a[0], a[1])  # conditioned on the state
    nxt = run.predict_next_state(s, img, a)
    assert nxt.shape == (3, 40, 3) and np.isfinite(nxt).all()
    assert run.predict_next_image(s, img, a[:, :4]).shape == (3, 4, 16, 16, 3)
    phys = run.denormalize(a)
    assert np.allclose(phys, (a + 1) * 0.5 * 4.0 - 2.0, atol=1e-5)


def test_noisy_sampling_draws_each_samples_conditioning_noise_after_its_latent(trained):
    """sample_cond_noise: G reads feature + cond_noise * eps, eps drawn per sample from the same rng after z;
    without it G reads the clean feature and the rng gives the same z (the clean stream is unchanged)."""
    import dataclasses
    import torch

    run = load_run(trained / "run")
    s, img, _ = run.load_states(trained / "dense.h5")
    clean = run.sample_actions(s, img, 6, rng=3)
    rng = np.random.default_rng(3)
    z = run.draw_latents(len(s), 6, rng)
    feature = run.conditioning(s, img)
    with torch.no_grad():
        assert np.array_equal(clean, run.nets["gen_ema"](feature, torch.as_tensor(z)).clamp(-1, 1).numpy())
        run.config = dataclasses.replace(run.config, cond_noise=0.5, sample_cond_noise=True)
        eps = rng.standard_normal((len(s), 6, feature.shape[1])).astype(np.float32)
        by_hand = run.nets["gen_ema"](feature[:, None] + 0.5 * torch.as_tensor(eps), torch.as_tensor(z)).clamp(-1, 1)
    noisy = run.sample_actions(s, img, 6, rng=3)
    assert np.allclose(noisy, by_hand.numpy(), rtol=0, atol=1e-6) and not np.allclose(noisy, clean, atol=1e-3)
    assert np.array_equal(noisy, run.sample_actions(s, img, 6, rng=3))  # deterministic for a seed
    run.config = dataclasses.replace(run.config, condition="none")
    assert run.sampling_noise == 0  # a state-blind run reads zeros: nothing to blur


def test_noisy_sampling_needs_conditioning_noise(trained, tmp_path, capsys):
    code = run_cli(app, "ndiv-train", ["fit", "--data", str(trained / "sparse.h5"), "--out", str(tmp_path / "r"),
                                       "--set", "sample_cond_noise=true"])
    err = capsys.readouterr().err
    assert code == 1 and "error: sample_cond_noise = true adds the training's conditioning noise" in err
    assert not (tmp_path / "r" / "config.json").exists()
