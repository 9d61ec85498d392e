"""The training loop: learning, exact resume, the NaN guard, default folders, one-line CLI errors."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from ndiv_cli.common import run as run_cli
from ndiv_cli.train import app
from ndiv_data.errors import NdivError
from ndiv_train.train import steps
from ndiv_train.train.checkpoint import list_checkpoints, load_checkpoint
from ndiv_train.train.config import TrainConfig
from ndiv_train.train.fit import fit
from ndiv_train.train.runlog import read_log
from ndiv_train.train.runs import plan_run
from ndiv_train.sample import load_run
from tests.train_data import TINY, cluster_centres, final_models, train, write_tiny


def test_tiny_overfit_learns_both_clusters_of_each_state(tiny, tmp_path):
    result = train(tiny, tmp_path / "r", method="vae", state_encoder="mlp", ae_steps=100, steps=600,
                   lr_g=3e-3, lr_f=3e-3, kl_weight=0.005)
    log = read_log(tmp_path / "r" / "metrics.csv")
    f_losses = [float(r["f"]) for r in log if r["f"]]
    assert f_losses[-1] < 0.2 * f_losses[0]  # the forward model learns
    run = load_run(tmp_path / "r")
    s, img, _ = run.load_states(tiny)
    a = run.sample_actions(s, img, 400, rng=0)
    centres = cluster_centres(2, 2)
    for k in range(2):  # each state's samples sit near +c_k or -c_k, and both halves are used
        dist = np.minimum(np.linalg.norm(a[k] - centres[k], axis=1), np.linalg.norm(a[k] + centres[k], axis=1))
        assert np.median(dist) < 0.25  # an untrained generator (actions near 0) is 0.35 and 0.85 off
        near_plus = np.linalg.norm(a[k] - centres[k], axis=1) < np.linalg.norm(a[k] + centres[k], axis=1)
        assert 0.15 < near_plus.mean() < 0.85
    assert result.steps == 700


@pytest.mark.parametrize("method,extra", [("ndiv", {}), ("vae", {}),
                                          ("ndiv", {"cond_noise": 1.0, "d_action_scale": 2.0})])
def test_resumed_run_equals_uninterrupted(tiny, tmp_path, method, extra):
    cfg = dict(method=method, ae_steps=10, checkpoint_every=10, **extra)  # the conditioning noise's draws resume too
    train(tiny, tmp_path / "full", steps=30, **cfg)
    train(tiny, tmp_path / "part", steps=10, **cfg)  # stops at step 20 ...
    fit(plan_run(None, tmp_path / "part", True, {"steps": 30}), progress=False)  # ... and goes on to 40
    full, part = final_models(tmp_path / "full"), final_models(tmp_path / "part")
    for net in full:
        for name, value in full[net].items():
            assert torch.equal(value, part[net][name]), f"{net}.{name} differs after resume"
    strip = lambda rows: [{k: v for k, v in r.items() if k != "time_s"} for r in rows]  # noqa: E731
    assert strip(read_log(tmp_path / "full" / "metrics.csv")) == strip(read_log(tmp_path / "part" / "metrics.csv"))
    # TensorBoard hides the resumed run's abandoned steps too (purge_step): the same scalars as uninterrupted
    assert event_scalars(tmp_path / "full") == event_scalars(tmp_path / "part")


def event_scalars(run_dir) -> dict:
    """tag -> [(step, value)] of a run folder's event files, as TensorBoard reads them (wall time left out)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir))
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]
            if tag != "charts/time_s"}


def test_event_files_hold_the_csv_scalars(tiny, tmp_path):
    train(tiny, tmp_path / "r", method="ndiv", ae_steps=10, steps=40, log_every=10)
    scalars = event_scalars(tmp_path / "r")
    rows = read_log(tmp_path / "r" / "metrics.csv")
    assert {"losses/ae", "losses/d", "losses/g", "losses/ndiv", "losses/f"} <= set(scalars)
    for tag, points in scalars.items():
        column = tag.split("/", 1)[1]
        from_csv = [(int(r["step"]), float(r[column])) for r in rows if r[column]]
        assert [s for s, _ in points] == [s for s, _ in from_csv] and len(points) > 0
        assert np.allclose([v for _, v in points], [v for _, v in from_csv], rtol=1e-5)


@pytest.mark.parametrize("kernel, name", [("fused", "ndiv_loss_fused"), ("autograd", "ndiv_loss")])
def test_nan_guard_stops_and_keeps_the_last_good_checkpoint(tiny, tmp_path, monkeypatch, kernel, name):
    real, calls = getattr(steps.losses, name), {"n": 0}

    def poisoned(z, a, alpha=0.8):
        calls["n"] += 1
        return real(z, a, alpha) * (float("nan") if calls["n"] > 12 else 1.0)

    monkeypatch.setattr(steps.losses, name, poisoned)
    with pytest.raises(NdivError, match=r"step 18: a loss is not finite .*step_0000015\.pt"):
        train(tiny, tmp_path / "r", ae_steps=5, steps=30, checkpoint_every=5, ndiv_kernel=kernel)
    assert [p.name for p in list_checkpoints(tmp_path / "r")][-1] == "step_0000015.pt"
    good = load_checkpoint(list_checkpoints(tmp_path / "r")[-1])
    assert all(torch.isfinite(v).all() for v in good["models"]["gen"].values())


def cli(argv, capsys):
    code = run_cli(app, "ndiv-train", [str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_bare_fit_finds_the_data_folder_and_writes_under_runs(tiny, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(["fit"], capsys)
    assert code == 1 and "ndiv-data generate ball" in err
    write_tiny(tmp_path / "data" / "tiny" / "sparse.h5")
    code, _, err = cli(["fit", "--steps", 5, "--ae-steps", 2, "--quiet", "--set", "hidden=16"], capsys)
    assert code == 0, err
    assert "runs/tiny-ndiv-s0" in err and (tmp_path / "runs/tiny-ndiv-s0/config.json").exists()
    assert json.loads((tmp_path / "runs/tiny-ndiv-s0/config.json").read_text())["hidden"] == 16
    write_tiny(tmp_path / "data" / "other" / "sparse.h5")
    code, _, err = cli(["fit"], capsys)
    assert code == 1 and "--data data/other/sparse.h5 or --data data/tiny/sparse.h5" in err


def test_bad_input_is_one_line_and_exit_1(tiny, tmp_path, capsys):
    foreign = tmp_path / "notes.h5"
    foreign.write_text("not hdf5")
    toml = tmp_path / "c.toml"
    toml.write_text("ndiv_lamda = 3\n")
    broken = tmp_path / "b.toml"
    broken.write_text("steps = \n")
    out = ["--out", tmp_path / "r"]
    cases = {
        "dense evaluation file": ["fit", "--data", tiny.parent / "dense.h5", *out],
        "no such file": ["fit", "--data", tmp_path / "missing.h5", *out],
        "not an HDF5 file": ["fit", "--data", foreign, *out],
        "unknown method 'gen'": ["fit", "--data", tiny, "--method", "gen", *out],
        "did you mean 'ndiv_lambda'": ["fit", "--data", tiny, "--config", toml, *out],
        "does not parse": ["fit", "--data", tiny, "--config", broken, *out],
        "unknown config field 'lr'": ["fit", "--data", tiny, "--set", "lr=1", *out],
        "hidden must be a int": ["fit", "--data", tiny, "--set", "hidden=big", *out],
        "unknown condition 'image' (choose one of state, none)": ["fit", "--data", tiny, "--set", "condition=image", *out],
        "--resume needs --out": ["fit", "--data", tiny, "--resume"],
        "holds no run to resume": ["fit", "--data", tiny, "--resume", *out],
        "no such run folder": ["sample", "--run", tmp_path / "nope", "--out", tmp_path / "s.h5"],
    }
    for needle, argv in cases.items():
        code, _, err = cli(argv, capsys)
        assert code == 1, (needle, err)
        assert needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_d_steps_one_is_the_plain_alternation(tiny, tmp_path):
    train(tiny, tmp_path / "a", method="gan", ae_steps=5, steps=15)
    train(tiny, tmp_path / "b", method="gan", ae_steps=5, steps=15, d_steps=1)
    train(tiny, tmp_path / "c", method="gan", ae_steps=5, steps=15, d_steps=3)
    a, b, c = (final_models(tmp_path / k)["disc"] for k in "abc")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(not torch.equal(a[k], c[k]) for k in a)


def test_latent_codes_add_one_hot_dims_and_mark_the_row(tiny, tmp_path):
    train(tiny, tmp_path / "r", method="ndiv", ae_steps=5, steps=10, latent_codes=4)
    run = load_run(tmp_path / "r")
    z = run.draw_latents(2, 300, rng=1)
    assert z.shape == (2, 300, TINY["latent_dim"] + 4)
    codes = z[..., TINY["latent_dim"]:]
    assert np.array_equal(codes.sum(-1), np.ones((2, 300))) and set(np.unique(codes)) == {0.0, 1.0}
    assert (codes.mean((0, 1)) > 0.15).all()  # every code is drawn
    assert run.config.label == "ndiv+codes"
    with pytest.raises(NdivError, match="latent_codes"):
        train(tiny, tmp_path / "v", method="vae", latent_codes=2)


def test_real_noise_is_a_seeded_gaussian_kernel_on_the_real_actions():
    from types import SimpleNamespace

    data = SimpleNamespace(action=torch.linspace(-0.9, 0.9, 8000).reshape(4000, 2))
    rows = torch.arange(4000).reshape(40, 100)
    plain = steps.real_actions(TrainConfig(), data, rows, torch.Generator().manual_seed(0))
    assert torch.equal(plain, data.action[rows])  # real_noise 0: the training actions themselves
    cfg = TrainConfig(real_noise=0.1)
    noisy = steps.real_actions(cfg, data, rows, torch.Generator().manual_seed(0))
    again = steps.real_actions(cfg, data, rows, torch.Generator().manual_seed(0))
    assert torch.equal(noisy, again)  # drawn from the run's generator: resumable, reproducible
    noise = noisy - plain
    assert noise.shape == plain.shape and abs(float(noise.std()) - 0.1) < 0.005 and abs(float(noise.mean())) < 0.005
    with pytest.raises(NdivError, match="real_noise"):
        TrainConfig(real_noise=-0.1).check()


def test_real_noise_changes_what_the_cvae_and_the_gan_fit(tiny, tmp_path):
    for method in ("vae", "gan"):
        train(tiny, tmp_path / f"{method}0", method=method, ae_steps=5, steps=10)
        train(tiny, tmp_path / f"{method}1", method=method, ae_steps=5, steps=10, real_noise=0.05)
        a, b = final_models(tmp_path / f"{method}0")["gen"], final_models(tmp_path / f"{method}1")["gen"]
        assert any(not torch.equal(a[k], b[k]) for k in a), method


def test_fs_row_subset_leaves_g_and_d_bit_identical(tiny, tmp_path):
    """F trains on the first f_samples_per_state of the step's rows: G, D and their EMA do not change."""
    runs = {}
    for f_rows in (8, 2):
        train(tiny, tmp_path / f"f{f_rows}", method="ndiv", ae_steps=10, steps=40, f_samples_per_state=f_rows)
        runs[f_rows] = final_models(tmp_path / f"f{f_rows}")
    for name in ("gen", "disc", "gen_ema", "ae"):
        for key, value in runs[8][name].items():
            assert torch.equal(value, runs[2][name][key]), f"{name}.{key}"
    assert any(not torch.equal(v, runs[2]["dyn"][k]) for k, v in runs[8]["dyn"].items())  # F itself did change


def test_f_steps_stops_f_and_leaves_g_and_d_bit_identical(tiny, tmp_path):
    """F with f_steps = K: G, D and the EMA as without it, F as in a run of K stage-2 steps."""
    base = dict(method="ndiv", ae_steps=10, dynamics="residual")
    train(tiny, tmp_path / "all", steps=40, **base)
    train(tiny, tmp_path / "stop", steps=40, f_steps=15, **base)
    train(tiny, tmp_path / "short", steps=15, **base)
    every, stop, short = (final_models(tmp_path / n) for n in ("all", "stop", "short"))
    for name in ("gen", "disc", "gen_ema", "ae"):
        for key, value in every[name].items():
            assert torch.equal(value, stop[name][key]), f"{name}.{key}"
    for key, value in short["dyn"].items():
        assert torch.equal(value, stop["dyn"][key]), f"dyn.{key}"
    assert any(not torch.equal(v, stop["dyn"][k]) for k, v in every["dyn"].items())
    log = read_log(tmp_path / "stop" / "metrics.csv")
    assert all(bool(r["f"]) == (int(r["step"]) <= 25) for r in log if r["stage"] == "ndiv")


def test_a_pushed_chain_with_a_coordinate_encoder_trains_and_predicts(tmp_path):
    from tests.train_data import write_tiny

    data = write_tiny(tmp_path / "chain.h5", state_dim=6, action_dim=2, action_units=["m", "rad"])
    train(data, tmp_path / "r", method="ndiv", ae_steps=10, steps=20, dynamics="residual_chain", f_encoder="state",
          f_encoder_steps=20, f_coords=True, f_readout="encoder", checkpoint_every=10, keep_checkpoints=5)
    run = load_run(tmp_path / "r")
    assert run.nets["f_enc"].conv[0].in_channels == 5 and run.nets["dyn"].chain_net.net[0].in_channels == 2 + 9
    head, readout = run.nets["f_enc"].head.state_dict(), run.nets["dyn"].readout.state_dict()
    assert head.keys() == readout.keys() and all(torch.equal(head[k], readout[k]) for k in head)  # F reads with it
    first = load_checkpoint(list_checkpoints(tmp_path / "r")[0])["models"]
    assert not torch.equal(first["dyn"]["readout.0.weight"], readout["0.weight"])  # copied when stage 2 began
    s, img, _ = run.load_states(data)
    nxt = run.predict_next_state(s, img, run.sample_actions(s, img, 5, rng=0))
    assert nxt.shape == (len(s), 5, 6) and np.isfinite(nxt).all()


@pytest.mark.parametrize("dynamics", ["residual", "residual_action"])
def test_a_residual_forward_model_and_a_state_head_train_and_predict(tiny, tmp_path, dynamics):
    train(tiny, tmp_path / "r", method="ndiv", ae_steps=20, steps=40, dynamics=dynamics, ae_state_weight=1.0)
    log = read_log(tmp_path / "r" / "metrics.csv")
    assert any(r["ae_state"] for r in log if r["stage"] == "ae") and all(r["f"] for r in log if r["stage"] == "ndiv")
    run = load_run(tmp_path / "r")
    s, img, _ = run.load_states(tiny)
    nxt = run.predict_next_state(s, img, run.sample_actions(s, img, 5, rng=0))
    assert nxt.shape == (len(s), 5, s.shape[1]) and np.isfinite(nxt).all()


def test_a_motion_trained_on_the_true_state_moves_with_a_given_chain(tmp_path):
    """f_motion_state = true: G, D and the autoencoder as with the read-out state (F shares nothing with
    them), F's motion changed; F given a chain moved on the table predicts its next state moved with it,
    and a run whose F has no motion to add refuses a given state."""
    from tests.train_data import write_tiny

    data = write_tiny(tmp_path / "chain.h5", state_dim=6, action_dim=2, action_units=["m", "rad"])
    base = dict(method="ndiv", ae_steps=10, steps=20, dynamics="residual_chain")
    for name in ("read", "true"):
        train(data, tmp_path / name, f_motion_state=name, **base)
    read, true = (final_models(tmp_path / n) for n in ("read", "true"))
    for name in ("gen", "disc", "gen_ema", "ae"):
        for key, value in read[name].items():
            assert torch.equal(value, true[name][key]), f"{name}.{key}"
    assert any(not torch.equal(v, true["dyn"][k]) for k, v in read["dyn"].items() if k.startswith("chain_net."))
    run = load_run(tmp_path / "true")
    s, img, _ = run.load_states(data)
    actions = run.sample_actions(s, img, 4, rng=0)
    run.f_current = "given"
    shift = np.tile(np.array([0.3, -0.2], np.float32), 3)
    here, there = run.predict_next_state(s, img, actions), run.predict_next_state(s + shift, img, actions)
    assert np.allclose(there - here, shift, atol=1e-5)
    run.f_current = "read"
    assert not np.allclose(run.predict_next_state(s + shift, img, actions) - here, shift, atol=1e-3)
    with pytest.raises(NdivError, match="one of read, given"):
        run.f_current = "true"
    train(data, tmp_path / "direct", method="ndiv", ae_steps=10, steps=10)
    with pytest.raises(NdivError, match="cannot be given the current state"):
        load_run(tmp_path / "direct").f_current = "given"
    with pytest.raises(NdivError, match="needs a residual dynamics"):
        TrainConfig(f_motion_state="true").check()


def test_conditioning_noise_is_drawn_only_when_asked_for():
    feats = {"state": torch.randn(50, 16)}
    rows = torch.arange(50)
    gen = torch.Generator().manual_seed(3)
    before = gen.get_state()
    assert torch.equal(steps.conditioning(TrainConfig(), feats, rows, gen), feats["state"])
    assert torch.equal(gen.get_state(), before)  # no draw: runs without the noise keep their random stream
    noisy = steps.conditioning(TrainConfig(cond_noise=0.5), feats, rows, gen) - feats["state"]
    assert 0.45 < noisy.std().item() < 0.55 and abs(noisy.mean().item()) < 0.05


def test_fs_own_encoder_leaves_the_autoencoder_g_and_d_bit_identical(tiny, tmp_path):
    """f_encoder = state adds an encoder that only F reads: the autoencoder, G, D and the EMA are unchanged."""
    for name, extra in (("shared", {}), ("state", {"f_encoder": "state", "f_encoder_steps": 130, "dynamics": "residual"})):
        train(tiny, tmp_path / name, method="ndiv", ae_steps=90, steps=30, checkpoint_every=130 if extra else 90, **extra)
    a, b = final_models(tmp_path / "shared"), final_models(tmp_path / "state")
    for name in ("ae", "gen", "disc", "gen_ema"):
        for key, value in a[name].items():
            assert torch.equal(value, b[name][key]), f"{name}.{key}"
    assert "f_enc" in b and "f_enc" not in a
    log = read_log(tmp_path / "state" / "metrics.csv")
    assert len([r for r in log if r["f_enc"]]) == 26  # its loss is logged through stage 1 (130 steps, every 5)
    assert {r["stage"] for r in log} == {"ae", "f_enc", "ndiv"} and int(log[-1]["step"]) == 160
    at_stage_end, final = (load_checkpoint(p)["models"]["f_enc"] for p in list_checkpoints(tmp_path / "state"))
    assert all(torch.equal(at_stage_end[k], final[k]) for k in final)  # stage 2 never moves it
    run = load_run(tmp_path / "state")
    s, img, _ = run.load_states(tiny)
    assert np.isfinite(run.predict_next_state(s, img, run.sample_actions(s, img, 4, rng=0))).all()


def test_a_run_resumed_inside_fs_encoder_steps_equals_uninterrupted(tiny, tmp_path):
    """Stage 1's extra steps of F's own encoder draw from (seed, step): a resume there needs nothing more saved."""
    cfg = dict(method="ndiv", ae_steps=10, f_encoder="state", f_encoder_steps=30, dynamics="residual", steps=20,
               checkpoint_every=10, keep_checkpoints=10)
    train(tiny, tmp_path / "full", **cfg)
    shutil.copytree(tmp_path / "full", tmp_path / "part")
    for path in list_checkpoints(tmp_path / "part"):
        if int(load_checkpoint(path)["step"]) > 20:  # back to step 20: inside F's encoder's own steps
            path.unlink()
    fit(plan_run(None, tmp_path / "part", True, {}), progress=False)
    full, part = final_models(tmp_path / "full"), final_models(tmp_path / "part")
    for net in full:
        for name, value in full[net].items():
            assert torch.equal(value, part[net][name]), f"{net}.{name} differs after resume"


@pytest.mark.parametrize("method", ["ndiv", "vae"])
def test_a_state_blind_run_samples_the_same_actions_for_every_state(tiny, tmp_path, method):
    train(tiny, tmp_path / "blind", method=method, ae_steps=5, steps=20, condition="none")
    train(tiny, tmp_path / "seen", method=method, ae_steps=5, steps=20)
    for name, same in (("blind", True), ("seen", False)):
        run = load_run(tmp_path / name)
        s, img, _ = run.load_states(tiny)
        z = np.repeat(run.draw_latents(1, 50, rng=0), len(s), axis=0)  # one set of latents for every state
        a = run.sample_actions(s, img, 50, z=z)
        assert np.array_equal(a[0], a[1]) == same  # the blind G ignores the state; the conditional one does not
        assert not np.array_equal(run.features(s, img)[0], run.features(s, img)[1])  # F still sees it


F_OWN = dict(ae_steps=10, f_encoder="state", f_encoder_steps=30, dynamics="residual", steps=20, checkpoint_every=10)


@pytest.mark.parametrize("method", ["vae", "gan"])
def test_a_run_taking_f_from_another_has_its_f_and_its_own_generative_model(tiny, tmp_path, method):
    """f_from: the baseline's autoencoder, G, D (or posterior) and EMA are those it trains alone, tensor for tensor;
    its F and F's encoder are the source's; its stage 1 trains no F encoder and stage 2 updates no F."""
    train(tiny, tmp_path / "ndiv", method="ndiv", **F_OWN)
    train(tiny, tmp_path / "alone", method=method, **F_OWN)
    train(tiny, tmp_path / "taking", method=method, f_from=str(tmp_path / "ndiv"), **F_OWN)
    source, alone, taking = (final_models(tmp_path / n) for n in ("ndiv", "alone", "taking"))
    for name in alone:
        if name in ("dyn", "f_enc"):
            for key, value in source[name].items():
                assert torch.equal(value, taking[name][key]), f"{name}.{key}"
            if name == "dyn" and method == "vae":  # the cVAE's own F learns from other batches than ndiv's
                assert any(not torch.equal(v, taking[name][k]) for k, v in alone[name].items())
        else:
            for key, value in alone[name].items():
                assert torch.equal(value, taking[name][key]), f"{name}.{key}"
    log = read_log(tmp_path / "taking" / "metrics.csv")
    assert not any(r["f_enc"] or r["f"] for r in log) and int(log[-1]["step"]) == 50  # no F work, the same steps
    run = load_run(tmp_path / "taking")
    s, img, _ = run.load_states(tiny)
    assert np.isfinite(run.predict_next_state(s, img, run.sample_actions(s, img, 4, rng=0))).all()


def test_f_from_refuses_a_source_with_another_f_or_unfinished_in_one_line(tiny, tmp_path):
    train(tiny, tmp_path / "ndiv", method="ndiv", **F_OWN)
    source = str(tmp_path / "ndiv")
    with pytest.raises(NdivError, match=r"has another F: seed \(0 there, 1 here\)"):
        train(tiny, tmp_path / "x", method="vae", f_from=source, **(F_OWN | {"seed": 1}))
    with pytest.raises(NdivError, match="has another F: f_encoder_steps"):
        train(tiny, tmp_path / "x", method="vae", f_from=source, **(F_OWN | {"f_encoder_steps": 40}))
    with pytest.raises(NdivError, match="needs f_encoder = state"):
        train(tiny, tmp_path / "x", method="vae", f_from=source, **(F_OWN | {"f_encoder": "shared"}))
    with pytest.raises(NdivError, match="is not a training run"):
        train(tiny, tmp_path / "x", method="vae", f_from=str(tmp_path), **F_OWN)
    for path in list_checkpoints(tmp_path / "ndiv")[1:]:
        path.unlink()
    with pytest.raises(NdivError, match=r"is not finished \(step 30 of 50\)"):
        train(tiny, tmp_path / "x", method="vae", f_from=source, **F_OWN)
    assert not (tmp_path / "x").exists()  # refused before the run folder was made
