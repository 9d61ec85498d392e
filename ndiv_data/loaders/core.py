"""The framework-free part of every loader: rows of a dataset file as numpy samples and batches.

A `RowReader` checks the file once (header and structure), keeps the small arrays in RAM (actions,
next states, the states table) and reads images lazily through an h5py handle that it opens in
the process that reads: a handle opened before a fork and used in the child corrupts reads
(pytorch#11887), so the handle is keyed by process id and dropped when the reader is pickled.
Every failure, at open or at any later read, is one DatasetError line.
"""
from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, fields as dataclass_fields
from pathlib import Path

import h5py
import numpy as np

from ndiv_data.errors import DatasetError
from ndiv_data.io import schema
from ndiv_data.io.card import verify_card
from ndiv_data.io.checksums import array_sha256, sidecar_path
from ndiv_data.io.reader import NdivDataset
from ndiv_data.io.validate import validate, verify_sidecar
from ndiv_data.loaders.chunks import direct_reader

# What one sample holds. `state`/`state_image` are the state the action was applied to (the row's
# entry of the states table), `next_state`/`next_image` the outcome, `row` the row in the file
# (to look up e.g. constraint/component of a dense file).
FIELDS = ("state", "state_image", "action", "next_state", "next_image", "state_index", "row")
IMAGE_FIELDS = ("state_image", "next_image")
# h5py chunk cache per open handle. 0 (the default) reads the stored chunks directly (chunks.py,
# the fastest for a pass over data not yet cached); a cache > 0 reads through h5py and pays off from
# the second epoch only if it holds the decoded file (every worker holds its own; in_memory=True
# shares one copy with forked workers instead). benchmarks/bench_loaders.py measures the choice.
DEFAULT_CACHE_BYTES = 0
VERIFY_LEVELS = ("none", "sha256", "deep")


@dataclass(frozen=True)
class LoaderOptions:
    """How a loader presents the rows; every framework's loader takes these as keyword arguments."""

    split: str | None = None  # 'train' or 'val' (sparse files); None = every row
    fields: tuple[str, ...] = FIELDS
    image_dtype: str = "uint8"  # 'uint8' (0-255) or 'float32' (scaled to [0, 1])
    image_layout: str = "HWC"  # 'HWC' as stored, or 'CHW' for convolution layers
    normalize_actions: bool = True  # actions in [-1, 1] (see NdivDataset.normalize_action)
    in_memory: bool = False  # read every image into RAM at open (small files)
    cache_bytes: int = DEFAULT_CACHE_BYTES
    # 'sha256': at open, the whole file's sha256 against its sidecar JSON (or card) if any (cheap,
    # and a flipped byte anywhere fails here, before any worker starts); 'deep': every array
    # against its own sha256 (a full read); 'none': header and structure only.
    verify: str = "sha256"

    def check(self) -> None:
        unknown = [f for f in self.fields if f not in FIELDS]
        if unknown or not self.fields:
            raise DatasetError(f"unknown fields {unknown or '(none given)'}: choose from {', '.join(FIELDS)}")
        if self.split not in (None, "train", "val"):
            raise DatasetError(f"split must be 'train', 'val' or None, got {self.split!r}")
        if self.image_dtype not in ("uint8", "float32"):
            raise DatasetError(f"image_dtype must be 'uint8' or 'float32', got {self.image_dtype!r}")
        if self.image_layout not in ("HWC", "CHW"):
            raise DatasetError(f"image_layout must be 'HWC' or 'CHW', got {self.image_layout!r}")
        if self.verify not in VERIFY_LEVELS:
            raise DatasetError(f"verify must be one of {', '.join(VERIFY_LEVELS)}, got {self.verify!r}")
        if self.cache_bytes < 0:
            raise DatasetError(f"cache_bytes must be >= 0, got {self.cache_bytes}")


def make_options(**kwargs) -> LoaderOptions:
    known = {f.name for f in dataclass_fields(LoaderOptions)}
    unknown = sorted(set(kwargs) - known)
    if unknown:
        raise DatasetError(f"unknown loader option(s) {', '.join(unknown)}: choose from {', '.join(sorted(known))}")
    if "fields" in kwargs:
        kwargs["fields"] = tuple(kwargs["fields"])
    options = LoaderOptions(**kwargs)
    options.check()
    return options


def _first_line(exc: BaseException) -> str:
    return (str(exc).splitlines() or [type(exc).__name__])[0]


def _load_checked(ds: NdivDataset, name: str) -> np.ndarray:
    """A whole array, read through fletcher32 and compared with its stored sha256."""
    data = ds.array(name)
    stored = ds[name].attrs.get(schema.CHECKSUM_ATTR)
    stored = stored.decode() if isinstance(stored, bytes) else stored
    if stored is not None and array_sha256(data) != stored:
        raise DatasetError(f"{ds.path} is corrupt: array {name!r} does not match its sha256")
    return data


class RowReader:
    """Samples of one ndiv dataset file as dicts of numpy arrays (see FIELDS)."""

    decode_direct = True  # False: images always through h5py's filter pipeline (benchmarks, debugging)

    def __init__(self, path, options: LoaderOptions | None = None):
        self.path = Path(path)
        self.options = options or LoaderOptions()
        self.options.check()
        try:
            self.info = validate(self.path, check_sidecar=False, deep=self.options.verify == "deep")
            if self.options.verify != "none" and sidecar_path(self.path).exists():
                verify_sidecar(self.path)
            elif self.options.verify != "none":
                verify_card(self.path)
            with NdivDataset(self.path) as ds:
                self.rows = ds.split(self.options.split) if self.options.split else np.arange(self.info.num_samples)
                self.action = _load_checked(ds, "action")
                if self.options.normalize_actions:
                    self.action = ds.normalize_action(self.action)
                self.next_state = _load_checked(ds, "next_state")
                self.state_index = _load_checked(ds, "state_index")
                self.states = _load_checked(ds, "states/state")
                self.state_images = _load_checked(ds, "states/image")
                wants_images = "next_image" in self.options.fields
                self._images = _load_checked(ds, "next_image") if self.options.in_memory and wants_images else None
        except (OSError, KeyError, RuntimeError) as exc:
            raise DatasetError(f"{self.path} is corrupt ({_first_line(exc)})") from None
        self._handle = self._dset = self._read_image = self._pid = None

    def __len__(self) -> int:
        return len(self.rows)

    def __getstate__(self):
        state = dict(self.__dict__)
        # Never carry an open HDF5 handle into another process.
        state.update(_handle=None, _pid=None, _dset=None, _read_image=None)
        return state

    def _image_dataset(self) -> h5py.Dataset:
        if self._pid != os.getpid():
            # A handle inherited through fork is abandoned, never closed: closing it would touch
            # HDF5 state shared with the parent.
            try:
                self._handle = h5py.File(self.path, "r", rdcc_nbytes=self.options.cache_bytes, rdcc_nslots=10007)
            except OSError as exc:
                raise DatasetError(f"{self.path} cannot be reopened ({_first_line(exc)})") from None
            self._pid = os.getpid()
            self._dset = self._handle["next_image"]
            # With a chunk cache asked for, read through h5py so that the cache serves the reads.
            direct = direct_reader(self._dset) if self.options.cache_bytes == 0 and self.decode_direct else None
            self._read_image = direct or self._dset.__getitem__
        return self._dset

    def close(self) -> None:
        """Close this process's handle (HDF5 shares one open dataset, and its chunk cache, between
        all handles of a file in a process, so a reader that is done should let go)."""
        if self._handle is not None and self._pid == os.getpid():
            self._handle.close()
        self._handle = self._dset = self._read_image = self._pid = None

    def _read_images(self, rows: np.ndarray) -> np.ndarray:
        if self._images is not None:
            return self._images[rows]
        dset = self._image_dataset()
        out = np.empty((len(rows), *dset.shape[1:]), dset.dtype)
        try:
            for k, row in enumerate(rows):
                out[k] = self._read_image(int(row))
        except (OSError, RuntimeError, ValueError, zlib.error) as exc:
            raise DatasetError(f"{self.path} is corrupt: reading next_image failed ({_first_line(exc)})") from None
        return out

    def _image(self, images: np.ndarray) -> np.ndarray:
        if self.options.image_layout == "CHW":
            images = np.moveaxis(images, -1, -3)
        if self.options.image_dtype == "float32":
            return images.astype(np.float32, order="C") * np.float32(1.0 / 255.0)
        return np.ascontiguousarray(images)

    def batch(self, positions) -> dict:
        """Samples at `positions` (indices into this reader, 0..len-1) stacked into arrays."""
        positions = np.asarray(positions, dtype=np.int64)
        if positions.size and (positions.min() < -len(self) or positions.max() >= len(self)):
            raise IndexError(f"index out of range for a reader of {len(self)} rows")
        rows = self.rows[positions]
        sidx = self.state_index[rows]
        out = {}
        for name in self.options.fields:
            if name == "state":
                out[name] = self.states[sidx]
            elif name == "state_image":
                out[name] = self._image(self.state_images[sidx])
            elif name == "next_image":
                out[name] = self._image(self._read_images(rows))
            elif name == "state_index":
                out[name] = sidx.astype(np.int64)
            elif name == "row":
                out[name] = rows.astype(np.int64)
            else:
                out[name] = getattr(self, name)[rows]
        return out

    def sample(self, position: int) -> dict:
        return {k: v[0, ...] for k, v in self.batch([position]).items()}

    def signature(self) -> dict:
        """name -> (per-sample shape, numpy dtype) of every field."""
        first = self.sample(0) if len(self) else None
        if first is None:
            raise DatasetError(f"{self.path} has no rows in split {self.options.split!r}")
        return {k: (v.shape, v.dtype) for k, v in first.items()}

    def iter_batches(self, batch_size: int, shuffle: bool = True, seed: int = 0, epoch: int = 0, drop_last: bool = False):
        """Batches over every row once; shuffled by (seed, epoch), so each epoch has its own order."""
        if batch_size <= 0:
            raise DatasetError(f"batch_size must be positive, got {batch_size}")
        order = np.random.default_rng([seed, epoch]).permutation(len(self)) if shuffle else np.arange(len(self))
        stop = len(order) - (len(order) % batch_size if drop_last else 0)
        for start in range(0, stop, batch_size):
            yield self.batch(order[start:start + batch_size])
