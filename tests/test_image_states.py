"""Image-only states (`generate --image-states K`): more renders in sparse.h5's states table, no rows."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

import ndiv_data
from ndiv_data.errors import DatasetError
from ndiv_data.generate import IMAGE_STATE_ID0, GenerateRequest, generate
from ndiv_data.io.validate import validate

SMALL = {"n": 40, "dense_n": 32, "states": 4, "test_states": 2, "seed": 3, "image_size": 16}
K = 12
SPEC = json.loads((Path(__file__).resolve().parents[1] / "specs" / "dataset.schema.json").read_text())


@pytest.fixture(scope="module")
def roller(tmp_path_factory):
    root = tmp_path_factory.mktemp("image_states")
    generate(GenerateRequest("roller", root / "with", image_states=K, **SMALL))
    generate(GenerateRequest("roller", root / "without", **SMALL))
    return root


def test_image_states_extend_the_states_table_and_change_nothing_else(roller):
    info = validate(roller / "with" / "sparse.h5")
    assert info.image_states == K and info.num_states == SMALL["states"] + K
    with ndiv_data.open(roller / "with" / "sparse.h5") as ds, ndiv_data.open(roller / "without" / "sparse.h5") as base:
        ids = ds.array("states/id")
        np.testing.assert_array_equal(ids[: SMALL["states"]], np.arange(SMALL["states"]))
        np.testing.assert_array_equal(ids[SMALL["states"]:], IMAGE_STATE_ID0 + np.arange(K))
        assert ds.array("state_index").max() < SMALL["states"]  # no row points at an image-only state
        for name in ("action", "state_index", "next_state", "next_image", "splits/train", "splits/val"):
            assert ds.array(name).tobytes() == base.array(name).tobytes(), name
        for name in ("states/state", "states/image"):
            assert ds.array(name)[: SMALL["states"]].tobytes() == base.array(name).tobytes(), name
        images = ds.array("states/image")[SMALL["states"]:]
        assert len({im.tobytes() for im in images}) == K  # K distinct states, each rendered
        assert "image_states" not in base.file.attrs and base.info.image_states == 0
    with ndiv_data.open(roller / "with" / "dense.h5") as dense, ndiv_data.open(roller / "without" / "dense.h5") as base:
        for name in ("action", "next_state", "states/id", "states/image", "constraint/component"):
            assert dense.array(name).tobytes() == base.array(name).tobytes(), name
    side = json.loads((roller / "with" / "sparse.json").read_text())
    assert side["image_states"] == K and SPEC["properties"]["image_states"]["minimum"] == 1


def test_the_request_id_of_a_file_without_image_states_is_unchanged():
    key = GenerateRequest("roller", Path("x"), **SMALL).content_key()
    assert "image_states" not in key  # the id files had before the option existed
    assert GenerateRequest("roller", Path("x"), image_states=3, **SMALL).content_key()["image_states"] == 3


def test_a_row_that_points_at_an_image_only_state_is_refused(roller, tmp_path):
    import shutil

    from ndiv_data.io.checksums import array_sha256

    bad = tmp_path / "sparse.h5"
    shutil.copy(roller / "with" / "sparse.h5", bad)
    with h5py.File(bad, "r+") as f:
        index = f["state_index"][:]
        index[0] = SMALL["states"]  # the first image-only state
        f["state_index"][:] = index
        f["state_index"].attrs["sha256"] = array_sha256(index)
    with pytest.raises(DatasetError, match="outside the 4 states that have rows"):
        validate(bad, check_sidecar=False)


def test_the_trainer_draws_rows_from_acting_states_and_images_from_all(roller):
    from ndiv_train.train.config import TrainConfig
    from ndiv_train.train.data import TrainingData
    from ndiv_train.train.steps import stage1_batch

    data = TrainingData(roller / "with" / "sparse.h5")
    assert len(data.states_image) == SMALL["states"] + K
    gen = torch.Generator().manual_seed(0)
    drawn = torch.cat([data.draw_states(3, gen)[1] for _ in range(50)])
    assert drawn.max() < SMALL["states"]
    cfg = TrainConfig(ae_batch=64)
    seen = set()
    for _ in range(20):
        _, vectors = stage1_batch(cfg, data, gen)
        seen |= {tuple(v.tolist()) for v in vectors}
    image_only = {tuple(v.tolist()) for v in data.states_state[SMALL["states"]:]}
    assert image_only <= seen  # stage 1 (the autoencoder, F's encoder) sees the image-only states


def test_cli_image_states_on_a_fixed_state_task_is_one_line(tmp_path):
    tool = str(Path(sys.executable).parent / "ndiv-data")
    for argv, message in ((["ball", "--image-states", "4"], "needs a multi-state task"),
                          (["roller", "--image-states", "-1"], "--image-states must be 0")):
        done = subprocess.run([tool, "generate", *argv, "--out", str(tmp_path / "o")], capture_output=True,
                              text=True, cwd=tmp_path)
        lines = done.stderr.strip().splitlines()
        assert done.returncode != 0 and len(lines) == 1 and message in lines[0], done.stderr
        assert not list(tmp_path.rglob("*.h5"))


def test_a_loader_yields_the_rows_only_and_their_own_states(roller):
    from ndiv_data.loaders.core import RowReader, make_options

    path = roller / "with" / "sparse.h5"
    reader = RowReader(path, make_options(split=None))
    base = RowReader(roller / "without" / "sparse.h5", make_options(split=None))
    assert len(reader) == len(base) == SMALL["n"]
    got, want = reader.batch(list(range(len(reader)))), base.batch(list(range(len(base))))
    assert got["state_index"].max() < SMALL["states"]
    for name in ("state", "state_image", "action", "next_state"):
        np.testing.assert_array_equal(got[name], want[name])
