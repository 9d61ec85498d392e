"""`ndiv-data export DIR --to lerobot`: each dataset file as a LeRobotDataset (codebase v3.0), with images.

Every sample is an episode of two frames: frame 0 is the state (`observation.state`,
`observation.image`) with the action taken in it (`action`), frame 1 the outcome once at rest
(`next_state`, `next_image`), with a zero action and `next.done` set. OUT/NAME/ is the root of one
LeRobot dataset per file (NAME = sparse, dense, dense_seen), laid out as lerobot's loader reads it:

    meta/info.json                              codebase_version v3.0, fps, features, counts, path templates, splits
    meta/stats.json                             min, max, mean, std, count per feature (images per channel, in [0, 1])
    meta/tasks.parquet                          the one task (its summary), index = task string, column task_index
    meta/episodes/chunk-000/file-000.parquet    per episode: episode_index, tasks, length, data/ and meta/episodes/
                                                chunk and file indices, dataset_from_index, dataset_to_index
    data/chunk-000/file-000.parquet             the frames; images as datasets.Image (PNG), FRAMES_PER_FILE a file
    meta/ndiv_export.json                       the source file's sha256, its root attributes, ndiv's version

Episodes are the file's rows in order (sparse files: the train split, then val, as `splits` in
info.json says). Frames also carry `ndiv.row` (the HDF5 row), `ndiv.state_index` and, for dense files,
`ndiv.component`. fps is 1: frame 1 is one step of the episode's clock after frame 0, not a measured time.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ndiv_data.export import arrow
from ndiv_data.export.folder import atomic_folder
from ndiv_data.export.rows import Source, manifest, sources
from ndiv_data.io.atomic import atomic_write, write_text_atomic

CODEBASE_VERSION = "v3.0"
FPS = 1
FRAMES_PER_FILE = 20_000  # even, so that no episode straddles two files; ~60 MB of 64 x 64 PNGs
CHUNKS_SIZE = 1000  # files per chunk folder (lerobot's default)
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = None  # images are stored in the Parquet files, not as videos


def _names(info) -> list[str]:
    out = []
    for f in info.state_layout["fields"]:
        size = f["stop"] - f["start"]
        out += [f["name"]] if size == 1 else [f"{f['name']}_{k}" for k in range(size)]
    return out


def lerobot_features(src: Source) -> dict:
    """info.json's `features`: dtype, shape and names of every frame column."""
    info = src.info
    size = info.image_size
    scalar = lambda dtype: {"dtype": dtype, "shape": [1], "names": None}  # noqa: E731
    features = {
        "observation.image": {"dtype": "image", "shape": [size, size, 3], "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": [info.state_dim], "names": _names(info)},
        "action": {"dtype": "float32", "shape": [info.action_dim], "names": list(info.action_names)},
        "next.done": scalar("bool"),
        "ndiv.row": scalar("int64"),
        "ndiv.state_index": scalar("int64"),
    }
    if src.dense:
        features["ndiv.component"] = scalar("int64")
    for name, dtype in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                        ("index", "int64"), ("task_index", "int64")):
        features[name] = scalar(dtype)
    return features


def hf_features(features: dict):
    """The datasets.Features lerobot's loader casts the frames to (images, scalars, vectors)."""
    from datasets import Features, Image, Value

    return Features({key: Image() if ft["dtype"] == "image" else
                     Value(ft["dtype"]) if ft["shape"] == [1] else arrow.vector(ft["dtype"], ft["shape"][0])
                     for key, ft in features.items()})


def episode_features():
    from datasets import Features, List, Value

    names = ["episode_index", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
             "dataset_to_index", "meta/episodes/chunk_index", "meta/episodes/file_index"]
    return Features({"episode_index": Value("int64"), "tasks": List(Value("string"))}
                    | {n: Value("int64") for n in names[1:]})


def frames(batch: dict, first_episode: int, dense: bool) -> dict:
    """The 2 frames of each sample of `batch` (rows.py's columns), interleaved."""
    n = len(batch["row"])
    two = lambda a, b: np.stack([a, b], axis=1).reshape(2 * n, *np.shape(a)[1:])  # noqa: E731
    episodes = first_episode + np.arange(n)
    out = {
        "observation.image": [png for pair in zip(batch["state_image"], batch["next_image"]) for png in pair],
        "observation.state": two(batch["state"], batch["next_state"]),
        "action": two(batch["action"], np.zeros_like(batch["action"])),
        "next.done": np.tile([False, True], n),
        "ndiv.row": np.repeat(batch["row"], 2),
        "ndiv.state_index": np.repeat(batch["state_index"], 2).astype(np.int64),
        "timestamp": np.tile(np.array([0.0, 1.0 / FPS], np.float32), n),
        "frame_index": np.tile(np.array([0, 1], np.int64), n),
        "episode_index": np.repeat(episodes, 2),
        "index": 2 * np.repeat(episodes, 2) + np.tile([0, 1], n),
        "task_index": np.zeros(2 * n, np.int64),
    }
    if dense:
        out["ndiv.component"] = np.repeat(batch["component"], 2).astype(np.int64)
    return out


class Stats:
    """Running min, max, mean, std and count of each numeric feature (lerobot's stats.json entries):
    per dimension for vectors and scalars, per channel in [0, 1] for images, over every frame."""

    def __init__(self):
        self.sums: dict[str, list] = {}
        self.histograms: dict[str, np.ndarray] = {}  # images: (3, 256) counts per channel
        self.frames: dict[str, int] = {}

    def update(self, name: str, values: np.ndarray) -> None:
        """`values`: (frames, ...) with the statistic's axis last (dimension or channel)."""
        x = np.asarray(values, np.float64).reshape(-1, np.shape(values)[-1])
        self._merge(name, [x.min(axis=0), x.max(axis=0), x.sum(axis=0), (x * x).sum(axis=0), x.shape[0], len(values)])

    def update_pixels(self, name: str, pixels: np.ndarray) -> None:
        """Images (frames, H, W, 3) uint8: a histogram of each channel's 256 values, from which the
        statistics follow exactly (scaled to [0, 1])."""
        channels = pixels.reshape(-1, 3).T
        hist = np.stack([np.bincount(c, minlength=256) for c in channels]).astype(np.int64)
        self.histograms[name] = self.histograms.get(name, 0) + hist
        self.frames[name] = self.frames.get(name, 0) + len(pixels)

    def _merge(self, name: str, part: list) -> None:
        old = self.sums.get(name)
        self.sums[name] = part if old is None else [np.minimum(old[0], part[0]), np.maximum(old[1], part[1]),
                                                     *(a + b for a, b in zip(old[2:], part[2:]))]

    def add(self, frame: dict, pixels: np.ndarray) -> None:
        """One batch of frames; `pixels`: its images as uint8 (frames, H, W, 3)."""
        for name, value in frame.items():
            if name == "observation.image":
                self.update_pixels(name, pixels)
            else:
                value = np.asarray(value)
                self.update(name, value.reshape(len(value), -1))

    def result(self) -> dict:
        values = np.arange(256) / 255.0
        for name, hist in self.histograms.items():
            seen = hist > 0
            low = np.array([values[row].min() for row in seen])
            high = np.array([values[row].max() for row in seen])
            self.sums[name] = [low, high, hist @ values, hist @ (values * values), hist.sum(axis=1)[0], self.frames[name]]
        out = {}
        for name, (low, high, total, squares, elements, frames) in self.sums.items():
            mean = total / elements
            std = np.sqrt(np.maximum(squares / elements - mean * mean, 0.0))
            shape = (3, 1, 1) if name == "observation.image" else (-1,)
            out[name] = {key: np.reshape(value, shape).tolist() for key, value in
                         (("min", low), ("max", high), ("mean", mean), ("std", std))} | {"count": [int(frames)]}
        return out


def file_paths(root: Path, template: str, count: int) -> list[Path]:
    return [root / template.format(chunk_index=k // CHUNKS_SIZE, file_index=k % CHUNKS_SIZE) for k in range(count)]


def write_dataset(root: Path, src: Source, frames_per_file: int) -> dict:
    """One LeRobot dataset of the file `src` under `root`; return its info.json."""
    import pandas as pd

    features = lerobot_features(src)
    order = [name for name in ("train", "validation", "test") if name in src.splits]
    n_episodes = sum(len(src.splits[s]) for s in order)
    n_files = arrow.num_files(2 * n_episodes, frames_per_file)
    data_schema = arrow.schema(hf_features(features), src.record())
    episode_schema = arrow.schema(episode_features(), {"file": src.path.name, "sha256": src.sha256})
    stats, episode, task = Stats(), 0, src_task(src)
    per_file = frames_per_file // 2
    with arrow.ParquetFiles(file_paths(root, DATA_PATH, n_files), data_schema, frames_per_file) as data, \
            arrow.ParquetFiles(file_paths(root, EPISODES_PATH, n_files), episode_schema, per_file) as episodes:
        for split in order:
            for batch in src.batches(src.splits[split]):
                frame = frames(batch, episode, src.dense)
                data.write(frame)
                pixels = np.stack([batch["state_pixels"], batch["next_pixels"]], axis=1)
                stats.add(frame, pixels.reshape(-1, *pixels.shape[2:]))
                ids = episode + np.arange(len(batch["row"]))
                file_index = ids // per_file
                episodes.write({
                    "episode_index": ids, "tasks": [[task]] * len(ids), "length": np.full(len(ids), 2),
                    "data/chunk_index": file_index // CHUNKS_SIZE, "data/file_index": file_index % CHUNKS_SIZE,
                    "dataset_from_index": 2 * ids, "dataset_to_index": 2 * ids + 2,
                    "meta/episodes/chunk_index": file_index // CHUNKS_SIZE,
                    "meta/episodes/file_index": file_index % CHUNKS_SIZE})
                episode += len(ids)
    with atomic_write(root / "meta" / "tasks.parquet") as tmp:
        pd.DataFrame({"task_index": [0]}, index=[task]).to_parquet(tmp)
    bounds = np.cumsum([0] + [len(src.splits[s]) for s in order])
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": None, "total_episodes": int(n_episodes),
        "total_frames": int(2 * n_episodes), "total_tasks": 1, "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100, "video_files_size_in_mb": 200, "fps": FPS,
        "splits": {s: f"{a}:{b}" for s, a, b in zip(order, bounds[:-1], bounds[1:])},
        "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": features,
    }
    write_text_atomic(root / "meta" / "info.json", json.dumps(info, indent=4) + "\n")
    write_text_atomic(root / "meta" / "stats.json", json.dumps(stats.result(), indent=4) + "\n")
    write_text_atomic(root / "meta" / "ndiv_export.json", json.dumps(src.record() | {"attrs": src.attrs()},
                                                                     indent=2, sort_keys=True) + "\n")
    return info


def src_task(src: Source) -> str:
    """The episode's task string: the ndiv task's one-line summary."""
    from ndiv_data.errors import NdivError
    from ndiv_data.tasks import task_class

    try:
        return f"{src.info.task}: {task_class(src.info.task).summary}"
    except NdivError:  # a task whose package is not installed here: its name alone
        return src.info.task


def export_lerobot(path, out, frames_per_file: int = FRAMES_PER_FILE) -> Path:
    """Export the dataset file `path` (or every file of the folder `path`) to OUT/NAME/; return OUT."""
    arrow.require()
    if frames_per_file <= 0 or frames_per_file % 2:
        raise ValueError("frames_per_file must be a positive even number (two frames an episode)")
    srcs = sources(path)
    with atomic_folder(out) as tmp:
        for src in srcs:
            write_dataset(tmp / src.name, src, frames_per_file)
        write_text_atomic(tmp / "ndiv_export.json", manifest("lerobot", srcs, {"datasets": [s.name for s in srcs]}))
    return Path(out)
