"""The rows of a dataset file, read in bounded batches: what every exporter writes.

`Source` opens one validated file (its whole-file sha256 checked against the sidecar) and
`batches(rows)` yields the samples of the given row indices in order, a few hundred at a time, as
dicts of NumPy arrays (COLUMNS; `component` only for dense files). Only the states table (one entry
per state) is held whole; the per-row arrays are read a batch at a time, so memory does not grow
with the file. Images are PNG-encoded here too (lossless: decoded, they are the stored bytes).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ndiv_data import __version__
from ndiv_data.errors import DatasetError
from ndiv_data.export.columns import COLUMNS
from ndiv_data.io import schema
from ndiv_data.io.card import dataset_files
from ndiv_data.io.checksums import file_sha256
from ndiv_data.io.reader import NdivDataset
from ndiv_data.io.validate import validate

BATCH_ROWS = 512
# the splits of a file as exported: HF's names for the sparse file's train/val, `test` for dense files
SPLIT_NAMES = {"train": "train", "val": "validation"}


def png(image: np.ndarray) -> bytes:
    """Lossless PNG bytes of one RGB uint8 image (H, W, 3)."""
    ok, buffer = cv2.imencode(".png", np.ascontiguousarray(image[:, :, ::-1]))
    if not ok:
        raise DatasetError("PNG encoding of an image failed")
    return buffer.tobytes()


@dataclass
class Source:
    """One dataset file to export: its header, states table and splits, and its rows in batches."""

    path: Path

    def __post_init__(self):
        self.path = Path(self.path)
        self.info = validate(self.path)  # deep, and the sidecar's sha256: an export never carries a bad file
        self.sha256 = file_sha256(self.path)
        with NdivDataset(self.path) as ds:
            self.state_ids = ds.array("states/id")
            self.states = ds.array("states/state")
            self.state_images = ds.array("states/image")
            self.splits = ({SPLIT_NAMES[s]: ds.split(s) for s in ("train", "val")} if self.info.kind == "sparse"
                           else {"test": np.arange(self.info.num_samples)})
        self.state_pngs = [png(image) for image in self.state_images]

    @property
    def name(self) -> str:
        """sparse, dense or dense_seen: the file's name without .h5."""
        return self.path.stem

    @property
    def dense(self) -> bool:
        return self.info.kind == "dense"

    def columns(self) -> list[str]:
        return [c for c in COLUMNS if c != "component" or self.dense]

    def record(self) -> dict:
        """What an export records of its source: the file, its sha256, kind, sizes, and ndiv's version."""
        return {"file": self.path.name, "sha256": self.sha256, "kind": self.info.kind, "task": self.info.task,
                "seed": self.info.seed, "schema_version": self.info.schema_version,
                "num_samples": self.info.num_samples, "num_states": self.info.num_states,
                "splits": {name: int(len(rows)) for name, rows in self.splits.items()}, "ndiv_version": __version__}

    def attrs(self) -> dict:
        """The root attributes a reader of the export needs beside the rows (names, units, box, layout)."""
        i = self.info
        return {"task": i.task, "kind": i.kind, "seed": i.seed, "action_names": list(i.action_names),
                "action_units": list(i.action_units), "action_low": i.action_low.tolist(),
                "action_high": i.action_high.tolist(), "state_layout": i.state_layout, "image_size": i.image_size,
                "sim_params": i.sim_params, "generator": i.generator}

    def batches(self, rows: np.ndarray, batch_rows: int = BATCH_ROWS):
        """The samples of `rows` (sorted row indices), in order, `batch_rows` at a time: COLUMNS, the
        images as PNG bytes, and as pixels too (`state_pixels`, `next_pixels`: uint8 arrays)."""
        rows = np.asarray(rows, np.int64)
        with NdivDataset(self.path) as ds:
            names = ["action", "state_index", "next_state", "next_image"] + (["constraint/component"] if self.dense else [])
            dsets = {name: ds[name] for name in names}
            for start in range(0, len(rows), batch_rows):
                part = rows[start:start + batch_rows]
                contiguous = part[-1] - part[0] + 1 == len(part)
                select = slice(int(part[0]), int(part[-1]) + 1) if contiguous else part
                try:
                    read = {name: dset[select] for name, dset in dsets.items()}
                except OSError as exc:
                    raise DatasetError(f"{self.path} is corrupt: {str(exc).splitlines()[0]}") from None
                sidx = read["state_index"]
                batch = {
                    "row": part,
                    "state_index": sidx,
                    "state_id": self.state_ids[sidx],
                    "state": self.states[sidx],
                    "state_image": [self.state_pngs[k] for k in sidx],
                    "action": read["action"],
                    "next_state": read["next_state"],
                    "next_image": [png(image) for image in read["next_image"]],
                }
                if self.dense:
                    batch["component"] = read["constraint/component"]
                batch["state_pixels"], batch["next_pixels"] = self.state_images[sidx], read["next_image"]
                yield batch


def sources(path) -> list[Source]:
    """The files to export: `path` itself, or every dataset file of the folder `path` (sorted by name)."""
    return [Source(f) for f in dataset_files(path)]


def manifest(fmt: str, srcs: list[Source], extra: dict | None = None) -> str:
    """The export's `ndiv_export.json`: its format, ndiv's version, and each source file with its sha256."""
    body = {"schema": "ndiv.export", "format": fmt, "ndiv_version": __version__,
            "dataset_schema_version": schema.SCHEMA_VERSION, "sources": [s.record() for s in srcs]} | (extra or {})
    return json.dumps(body, indent=2, sort_keys=True) + "\n"
