"""The shipped presets: each a complete, valid config file for one row of one registered task."""
from __future__ import annotations

import dataclasses
import json

import pytest

from ndiv_data.tasks import task_names
from ndiv_train.train.config import TrainConfig, config_from_dict, load_config_file
from ndiv_train.train.presets import PRESETS_DIR, RUN_FIELDS, preset_names, preset_path

LEARNING_FIELDS = {f.name for f in dataclasses.fields(TrainConfig)} - set(RUN_FIELDS)


def test_presets_ship_for_the_tuned_rows():
    rows = {"vae", "gan", "ndiv", "ndiv+codes"}
    assert {f"{task}/{row}" for task in ("ball", "rope", "roller") for row in rows} <= set(preset_names())
    assert preset_path("ball", "ndiv") == PRESETS_DIR / "ball" / "ndiv.toml"
    assert preset_path("rope", "msgan") is None and preset_path("no-such-task", "ndiv") is None


@pytest.mark.parametrize("name", preset_names())
def test_a_preset_is_complete_valid_and_names_its_row(name):
    task, row = name.split("/")
    values = load_config_file(PRESETS_DIR / task / f"{row}.toml")
    assert set(values) == LEARNING_FIELDS  # every field that shapes what is learned; none of how a run goes
    cfg = config_from_dict(values, name)
    assert cfg.label == row  # ndiv+codes is ndiv with latent codes, a method's file is that method
    assert task in task_names()


def test_a_new_run_starts_from_its_tasks_preset_and_the_command_line_overrides_it(ball_dir, tmp_path):
    from ndiv_data.errors import NdivError
    from ndiv_train.train.runs import image_states_note, plan_run, preset_line, write_run_files

    sparse = ball_dir / "sparse.h5"
    ndiv = plan_run(sparse, tmp_path / "a", False, {})
    shipped = config_from_dict(load_config_file(preset_path("ball", "ndiv")), "ball/ndiv")
    assert ndiv.cfg.preset == "ball/ndiv" and ndiv.cfg.samples_per_state == shipped.samples_per_state
    assert all(getattr(ndiv.cfg, k) == getattr(shipped, k) for k in LEARNING_FIELDS)
    assert preset_line(ndiv) == "preset ball/ndiv (ndiv_train/presets/ball/ndiv.toml)"
    write_run_files(ndiv)
    assert json.loads((tmp_path / "a" / "config.json").read_text())["preset"] == "ball/ndiv"
    vae = plan_run(sparse, tmp_path / "b", False, {"method": "vae", "steps": 7})
    assert (vae.cfg.preset, vae.cfg.method, vae.cfg.steps) == ("ball/vae", "vae", 7)  # options beat the file
    codes = plan_run(sparse, tmp_path / "c", False, {"latent_codes": 8})
    assert codes.cfg.preset == "ball/ndiv+codes" and codes.cfg.ndiv_lambda == 40.0
    plain = plan_run(sparse, tmp_path / "d", False, {}, preset="none")
    assert plain.cfg == dataclasses.replace(TrainConfig(), preset="none")
    assert preset_line(plain) == "--preset none for ball/ndiv: the trainer's defaults"
    msgan = plan_run(sparse, tmp_path / "e", False, {"method": "msgan"})
    assert msgan.cfg.preset == "none" and preset_line(msgan) == "no preset for ball/msgan: the trainer's defaults"
    blind = plan_run(sparse, tmp_path / "h", False, {"condition": "none"})  # a row of its own: ndiv+blind
    assert blind.cfg.preset == "none" and preset_line(blind) == "no preset for ball/ndiv+blind: the trainer's defaults"
    other = plan_run(sparse, tmp_path / "f", False, {}, preset="rope/ndiv")
    assert other.cfg.preset == "rope/ndiv" and other.cfg.real_noise == 0.01
    assert image_states_note(ndiv) is None  # F reads the autoencoder's feature
    assert image_states_note(other).startswith("note: F's own encoder learns from this file's 1 state image only")
    with pytest.raises(NdivError, match="no preset 'ball/nope'"):
        plan_run(sparse, tmp_path / "g", False, {}, preset="nope")
    with pytest.raises(NdivError, match="--preset does not combine with --resume"):
        plan_run(sparse, tmp_path / "a", True, {}, preset="none")


@pytest.mark.parametrize("task", ["rope", "roller"])
def test_the_blind_preset_is_the_ndiv_preset_conditioned_on_nothing(task):
    plain, blind = (load_config_file(preset_path(task, row)) for row in ("ndiv", "ndiv+blind"))
    # the blind row reads zeros: no feature for the conditioning noise to blur, so it has none; and it keeps
    # d_action_scale = 1, 16,000 steps and (rope) a constant learning rate, the values its rows were measured
    # with (the conditional row: 2, 32,000 and, on rope, ball's schedule)
    differ = {k for k in plain if plain[k] != blind[k]}
    schedule = {"lr_decay", "lr_decay_start"} if task == "rope" else set()
    assert differ == {"condition", "cond_noise", "sample_cond_noise", "d_action_scale", "steps"} | schedule
    assert (blind["lr_decay"], blind["lr_decay_start"]) == ("none", 0.0)
    assert blind["condition"] == "none" and blind["cond_noise"] == 0 and blind["sample_cond_noise"] is False
    assert (blind["d_action_scale"], plain["d_action_scale"]) == (1.0, 2.0)
    assert (blind["steps"], plain["steps"]) == (16000, 32000)


def test_a_saved_config_without_a_later_field_takes_the_value_it_trained_with():
    saved = {k: v for k, v in TrainConfig().to_dict().items() if k != "ndiv_kernel"}  # saved before the field
    assert TrainConfig().ndiv_kernel == "fused"
    assert config_from_dict(saved, "old config.json").ndiv_kernel == "autograd"
    assert config_from_dict(saved | {"ndiv_kernel": "fused"}, "config.json").ndiv_kernel == "fused"
