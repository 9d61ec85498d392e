"""Open an ndiv dataset: header checks, typed attributes, lazy arrays, action normalisation."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ndiv_data.errors import DatasetError
from ndiv_data.io import schema
from ndiv_data.io.commit import settle


@dataclass(frozen=True)
class DatasetInfo:
    """The root attributes of a file, decoded (specs/dataset.md, "Root attributes")."""

    path: Path
    schema_version: str
    task: str
    kind: str
    seed: int
    num_states: int
    num_samples: int
    action_names: tuple[str, ...]
    action_units: tuple[str, ...]
    action_low: np.ndarray
    action_high: np.ndarray
    state_layout: dict
    image_size: int
    sim_params: dict
    generator: dict
    has_constraint: bool
    request: str | None = None  # the generate request's id (schema 1.1.0; None in older files)
    image_states: int = 0  # sparse, since 1.2.0: the states table's last K states are image-only (no rows)

    @property
    def acting_states(self) -> int:
        """The states rows may point at: the states table less its image-only states."""
        return self.num_states - self.image_states

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    @property
    def state_dim(self) -> int:
        return int(self.state_layout["dim"])


def _decode(value):
    return value.decode() if isinstance(value, bytes) else value


def open_h5(path) -> h5py.File:
    """h5py.File for reading, with the header checks of the spec; one-line DatasetError otherwise."""
    path = Path(path)
    check_signature(path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"{path} is corrupt or truncated (HDF5 cannot open it: {str(exc).splitlines()[0]})") from None
    try:
        check_header(f, path)
    except (OSError, KeyError, RuntimeError, ValueError) as exc:
        f.close()
        raise corrupt(path, exc) from None
    except BaseException:
        f.close()
        raise
    return f


def check_signature(path: Path) -> None:
    """The file exists and starts as HDF5 does (a commit a killed writer left half done is completed first)."""
    settle(path.parent)
    if not path.exists():
        raise DatasetError(f"no such file: {path}")
    if path.is_dir():
        raise DatasetError(f"{path} is a folder, not a dataset file")
    with open(path, "rb") as handle:
        head = handle.read(8)
    if head != schema.HDF5_SIGNATURE:
        raise DatasetError(f"{path} is not an ndiv dataset (not an HDF5 file)")


def corrupt(path, exc: BaseException) -> DatasetError:
    first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return DatasetError(f"{path} is corrupt ({first})")


def check_header(f: h5py.File, path: Path) -> None:
    name = _decode(f.attrs.get("schema"))
    if name != schema.SCHEMA_NAME:
        raise DatasetError(f"{path} is not an ndiv dataset (HDF5 without the '{schema.SCHEMA_NAME}' schema attribute)")
    text = _decode(f.attrs.get("schema_version", ""))
    try:
        major, minor, _ = schema.parse_version(text)
    except ValueError:
        raise DatasetError(f"{path} has an unreadable schema_version {text!r}") from None
    ours, our_minor, _ = schema.parse_version(schema.SCHEMA_VERSION)
    if major > ours or (major == ours and minor > our_minor):
        raise DatasetError(
            f"{path} was written by a newer ndiv (schema {text}; this reader knows {schema.SCHEMA_VERSION}): upgrade ndiv"
        )
    if major < ours:
        raise DatasetError(
            f"{path} uses the older schema {text} and needs migration to {schema.SCHEMA_VERSION} before this reader can use it"
        )
    kind = _decode(f.attrs.get("kind"))
    if kind not in schema.KINDS:
        raise DatasetError(f"{path} has an unknown kind {kind!r} (expected one of {', '.join(schema.KINDS)})")
    missing = [a for a in schema.REQUIRED_ATTRS if a not in f.attrs]
    if missing:
        raise DatasetError(f"{path} lacks required attributes: {', '.join(missing)}")


def read_info(f: h5py.File, path) -> DatasetInfo:
    a = {k: _decode(v) for k, v in f.attrs.items()}
    try:
        decoded = {k: json.loads(a[k]) for k in schema.JSON_ATTRS}
    except (json.JSONDecodeError, TypeError) as exc:
        raise DatasetError(f"{path} has a malformed JSON attribute ({exc})") from None
    return DatasetInfo(
        path=Path(path),
        schema_version=a["schema_version"],
        task=a["task"],
        kind=a["kind"],
        seed=int(a["seed"]),
        num_states=int(a["num_states"]),
        num_samples=int(a["num_samples"]),
        action_names=tuple(decoded["action_names"]),
        action_units=tuple(decoded["action_units"]),
        action_low=np.asarray(a["action_low"], dtype=np.float64),
        action_high=np.asarray(a["action_high"], dtype=np.float64),
        state_layout=decoded["state_layout"],
        image_size=int(a["image_size"]),
        sim_params=decoded["sim_params"],
        generator=decoded["generator"],
        has_constraint=schema.CONSTRAINT_GROUP in f,
        request=None if a.get("request") is None else str(a["request"]),
        image_states=int(a.get("image_states", 0)),
    )


class NdivDataset:
    """An open dataset file. Arrays are read lazily: `ds["action"]` is an h5py.Dataset."""

    def __init__(self, path):
        self.path = Path(path)
        self.file = open_h5(self.path)
        try:
            self.info = read_info(self.file, self.path)
        except (OSError, KeyError, RuntimeError, ValueError) as exc:
            self.file.close()
            raise corrupt(self.path, exc) from None

    def __getitem__(self, name: str) -> h5py.Dataset:
        if name not in self.file:
            raise DatasetError(f"{self.path} has no array {name!r}")
        return self.file[name]

    def __contains__(self, name: str) -> bool:
        return name in self.file

    def array(self, name: str) -> np.ndarray:
        try:
            return self[name][()]
        except OSError as exc:
            raise DatasetError(f"{self.path} is corrupt: reading {name!r} failed ({str(exc).splitlines()[0]})") from None

    def split(self, name: str) -> np.ndarray:
        """Row indices of a split ('train' or 'val'); sparse files only."""
        key = f"splits/{name}"
        if key not in self.file:
            raise DatasetError(f"{self.path} has no split {name!r} (dense files carry none)")
        return self.array(key)

    def normalize_action(self, action: np.ndarray) -> np.ndarray:
        """Physical units -> the [-1, 1] box given by action_low/action_high."""
        low, high = self.info.action_low, self.info.action_high
        return (2.0 * (np.asarray(action, dtype=np.float64) - low) / (high - low) - 1.0).astype(np.float32)

    def denormalize_action(self, action: np.ndarray) -> np.ndarray:
        low, high = self.info.action_low, self.info.action_high
        return ((np.asarray(action, dtype=np.float64) + 1.0) * 0.5 * (high - low) + low).astype(np.float32)

    def constraint(self, state_row: int):
        """The hidden valid set of one state (dense files only), as a constraints.Region."""
        from ndiv_data.constraints import region_from_group

        if not self.info.has_constraint:
            raise DatasetError(f"{self.path} carries no hidden constraint (only dense files do)")
        return region_from_group(self.file[schema.CONSTRAINT_GROUP], state_row)

    def close(self) -> None:
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_dataset(path) -> NdivDataset:
    return NdivDataset(path)
