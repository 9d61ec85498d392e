"""The shipped presets: each a complete, valid config file for one row of one registered task."""
from __future__ import annotations

import dataclasses

import pytest

from ndiv_data.tasks import task_names
from ndiv_train.train.config import TrainConfig, config_from_dict, load_config_file
from ndiv_train.train.presets import PRESETS_DIR, RUN_FIELDS, preset_names, preset_path

LEARNING_FIELDS = {f.name for f in dataclasses.fields(TrainConfig)} - set(RUN_FIELDS)


def test_presets_ship_for_the_tuned_rows():
    assert {"ball/vae", "ball/gan", "ball/ndiv", "ball/ndiv+codes", "rope/ndiv", "roller/ndiv"} <= set(preset_names())
    assert preset_path("ball", "ndiv") == PRESETS_DIR / "ball" / "ndiv.toml"
    assert preset_path("rope", "vae") is None and preset_path("no-such-task", "ndiv") is None


@pytest.mark.parametrize("name", preset_names())
def test_a_preset_is_complete_valid_and_names_its_row(name):
    task, row = name.split("/")
    values = load_config_file(PRESETS_DIR / task / f"{row}.toml")
    assert set(values) == LEARNING_FIELDS  # every field that shapes what is learned; none of how a run goes
    cfg = config_from_dict(values, name)
    assert cfg.label == row  # ndiv+codes is ndiv with latent codes, a method's file is that method
    assert task in task_names()
