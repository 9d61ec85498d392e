"""`export --to lerobot`: the LeRobotDataset v3.0 layout, read as lerobot's loader reads it (datasets, pyarrow,
pandas), every frame against the HDF5 rows. scripts/check_lerobot_export.py loads it with lerobot itself."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ndiv_data import __version__
from ndiv_data.export import export
from ndiv_data.io.checksums import file_sha256
from tests.h5_rows import h5_rows

datasets = pytest.importorskip("datasets", reason="the `loaders` test extra installs datasets")
pq = pytest.importorskip("pyarrow.parquet", reason="the `loaders` test extra installs pyarrow")
pd = pytest.importorskip("pandas", reason="datasets installs pandas")


def features_from_info(features: dict):
    """datasets.Features from info.json, by lerobot's rule (get_hf_features_from_features)."""
    out = {}
    for key, ft in features.items():
        shape = tuple(ft["shape"])
        if ft["dtype"] == "image":
            out[key] = datasets.Image()
        elif shape == (1,):
            out[key] = datasets.Value(ft["dtype"])
        else:
            assert len(shape) == 1, key
            out[key] = datasets.List(datasets.Value(ft["dtype"]), length=shape[0])
    return datasets.Features(out)


def load_frames(root):
    """The frames as lerobot loads them: every data/*/*.parquet, in order, cast to info.json's features."""
    info = json.loads((root / "meta" / "info.json").read_text())
    paths = sorted(str(p) for p in (root / "data").glob("*/*.parquet"))
    return info, datasets.Dataset.from_parquet(paths, features=features_from_info(info["features"]),
                                               cache_dir=str(root.parent.parent / "cache"))


@pytest.fixture(scope="module")
def exported(roller, tmp_path_factory):
    out = tmp_path_factory.mktemp("lerobot") / "out"
    return export(roller, "lerobot", out, frames_per_file=120)  # several data and episode files


@pytest.mark.parametrize("name", ["sparse", "dense"])
def test_every_frame_is_the_hdf5_row(exported, roller, name):
    root = exported / name
    info, frames = load_frames(root)
    want = h5_rows(roller / f"{name}.h5")
    order = (np.concatenate([want["_splits"]["train"], want["_splits"]["val"]]) if name == "sparse"
             else np.arange(len(want["row"])))
    n = len(order)
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == n and info["total_frames"] == 2 * n
    assert info["splits"] == ({"train": f"0:{len(want['_splits']['train'])}", "validation": f"{len(want['_splits']['train'])}:{n}"}
                              if name == "sparse" else {"test": f"0:{n}"})
    assert len(frames) == 2 * n and set(frames.column_names) == set(info["features"])
    got = frames.with_format("numpy")[:]
    np.testing.assert_array_equal(got["index"], np.arange(2 * n))
    np.testing.assert_array_equal(got["episode_index"], np.repeat(np.arange(n), 2))
    np.testing.assert_array_equal(got["frame_index"], np.tile([0, 1], n))
    np.testing.assert_array_equal(got["timestamp"], np.tile([0.0, 1.0 / info["fps"]], n).astype(np.float32))
    np.testing.assert_array_equal(got["next.done"], np.tile([False, True], n))
    np.testing.assert_array_equal(got["task_index"], np.zeros(2 * n))
    np.testing.assert_array_equal(got["ndiv.row"], np.repeat(order, 2))
    np.testing.assert_array_equal(got["ndiv.state_index"], np.repeat(want["state_index"][order], 2))
    state = got["observation.state"].reshape(n, 2, -1)
    np.testing.assert_array_equal(state[:, 0], want["state"][order])
    np.testing.assert_array_equal(state[:, 1], want["next_state"][order])
    action = got["action"].reshape(n, 2, -1)
    np.testing.assert_array_equal(action[:, 0], want["action"][order])
    assert not action[:, 1].any()
    images = np.stack([np.asarray(im) for im in frames["observation.image"]]).reshape(n, 2, *want["next_image"].shape[1:])
    np.testing.assert_array_equal(images[:, 0], want["state_image"][order])
    np.testing.assert_array_equal(images[:, 1], want["next_image"][order])
    assert info["features"]["observation.image"]["shape"] == list(want["next_image"].shape[1:])
    if name == "dense":
        np.testing.assert_array_equal(got["ndiv.component"], np.repeat(want["component"][order], 2))
    else:
        assert not any("component" in key for key in info["features"])


@pytest.mark.parametrize("name", ["sparse", "dense"])
def test_meta_episodes_tasks_and_stats(exported, roller, name):
    root = exported / name
    info, frames = load_frames(root)
    n = info["total_episodes"]
    episodes = datasets.Dataset.from_parquet(sorted(str(p) for p in (root / "meta" / "episodes").glob("*/*.parquet")),
                                             cache_dir=str(exported.parent / "cache")).with_format("numpy")[:]
    np.testing.assert_array_equal(episodes["episode_index"], np.arange(n))
    np.testing.assert_array_equal(episodes["length"], np.full(n, 2))
    np.testing.assert_array_equal(episodes["dataset_from_index"], 2 * np.arange(n))
    np.testing.assert_array_equal(episodes["dataset_to_index"], 2 * np.arange(n) + 2)
    index = frames.with_format("numpy")["index"]
    starts = np.cumsum([0] + [pq.read_metadata(p).num_rows for p in sorted((root / "data").glob("*/*.parquet"))])
    for e in (0, n // 2, n - 1):  # the file an episode names holds its frames
        chunk, file = int(episodes["data/chunk_index"][e]), int(episodes["data/file_index"][e])
        path = root / info["data_path"].format(chunk_index=chunk, file_index=file)
        k = sorted((root / "data").glob("*/*.parquet")).index(path)
        assert starts[k] <= 2 * e < 2 * e + 2 <= starts[k + 1] and index[2 * e] == 2 * e
        assert (int(episodes["meta/episodes/chunk_index"][e]), int(episodes["meta/episodes/file_index"][e])) == (chunk, file)
    assert len(starts) - 1 == -(-2 * n // 120)  # frames_per_file=120
    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    assert list(tasks["task_index"]) == [0] and tasks.index[0].startswith("roller: ")
    assert all(list(t) == [tasks.index[0]] for t in episodes["tasks"])
    stats = json.loads((root / "meta" / "stats.json").read_text())
    got = frames.with_format("numpy")[:]
    for key in ("observation.state", "action", "timestamp", "index"):
        values = got[key].reshape(2 * n, -1).astype(np.float64)
        for stat, fn in (("min", np.min), ("max", np.max), ("mean", np.mean), ("std", np.std)):
            np.testing.assert_allclose(stats[key][stat], fn(values, axis=0), rtol=1e-9, atol=1e-12, err_msg=f"{key} {stat}")
        assert stats[key]["count"] == [2 * n]
    pixels = np.stack([np.asarray(im) for im in frames["observation.image"]]).astype(np.float64) / 255
    np.testing.assert_allclose(np.asarray(stats["observation.image"]["mean"]).reshape(3), pixels.mean(axis=(0, 1, 2)), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(stats["observation.image"]["std"]).reshape(3), pixels.std(axis=(0, 1, 2)), rtol=1e-7)
    assert np.asarray(stats["observation.image"]["min"]).shape == (3, 1, 1)
    record = json.loads((root / "meta" / "ndiv_export.json").read_text())
    assert record["sha256"] == file_sha256(roller / f"{name}.h5") and record["ndiv_version"] == __version__
    meta = json.loads(pq.read_schema(root / "data" / "chunk-000" / "file-000.parquet").metadata[b"ndiv"])
    assert meta["sha256"] == record["sha256"]


def test_a_sparse_export_holds_nothing_of_the_dense_file(roller, tmp_path):
    out = export(roller / "sparse.h5", "lerobot", tmp_path / "out")
    assert sorted(p.name for p in out.iterdir()) == ["ndiv_export.json", "sparse"]
    for path in out.rglob("*.json"):
        text = path.read_text()
        assert "component" not in text and "constraint" not in text, path
    info, frames = load_frames(out / "sparse")
    assert not any("component" in c for c in frames.column_names)


def test_frames_per_file_must_keep_episodes_whole(roller, tmp_path):
    with pytest.raises(ValueError, match="even"):
        export(roller, "lerobot", tmp_path / "x", frames_per_file=7)
    assert not (tmp_path / "x").exists()
