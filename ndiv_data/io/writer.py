"""Atomic dataset writer: a temporary file in the target folder, verified, then os.replace'd.

A killed or interrupted run leaves nothing at the final path (at worst a hidden `.NAME.tmp-PID`
file, removed on the next run), so a reader never sees a half-written dataset.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import h5py
import numpy as np

from ndiv_data.errors import NdivError
from ndiv_data.io import schema


def array_sha256(array: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sidecar_path(path: Path) -> Path:
    return Path(path).with_suffix(".json")


def _attr_value(name: str, value):
    if name in schema.JSON_ATTRS and not isinstance(value, str):
        return json.dumps(value, sort_keys=True)
    if isinstance(value, (list, tuple)) and value and isinstance(value[0], str):
        return json.dumps(list(value))
    return value


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_h5(path: Path, attrs: dict, arrays: dict, group_attrs: dict) -> None:
    with h5py.File(path, "w") as f:
        for key, value in attrs.items():
            f.attrs[key] = _attr_value(key, value)
        for name in sorted(arrays):
            array = np.asarray(arrays[name])
            dset = f.create_dataset(name, data=array, **schema.storage_options(name, array.shape))
            dset.attrs[schema.CHECKSUM_ATTR] = array_sha256(array)
        for group, values in group_attrs.items():
            grp = f.require_group(group)
            for key, value in values.items():
                grp.attrs[key] = _attr_value(key, value)


def features(arrays: dict, attrs: dict) -> dict:
    """Shape, dtype and units of every array, for the sidecar JSON."""
    units = {
        "action": attrs.get("action_units"),
        "next_state": "see state_layout",
        "states/state": "see state_layout",
        "next_image": "RGB pixels 0-255",
        "states/image": "RGB pixels 0-255",
        "state_index": "row of states/*",
    }
    return {
        name: {"shape": list(np.shape(a)), "dtype": str(np.asarray(a).dtype), "units": units.get(name)}
        for name, a in sorted(arrays.items())
    }


def write_sidecar(path: Path, attrs: dict, arrays: dict) -> Path:
    side = sidecar_path(path)
    body = {
        "schema": schema.SCHEMA_NAME,
        "schema_version": schema.SCHEMA_VERSION,
        "file": Path(path).name,
        "sha256": file_sha256(path),
        "size_bytes": os.path.getsize(path),
        "task": attrs["task"],
        "kind": attrs["kind"],
        "seed": int(attrs["seed"]),
        "num_states": int(attrs["num_states"]),
        "num_samples": int(attrs["num_samples"]),
        "features": features(arrays, attrs),
    }
    tmp = side.with_name(f".{side.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(body, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, side)
    return side


def write_dataset(path, attrs: dict, arrays: dict, group_attrs: dict | None = None) -> Path:
    """Write `arrays` (name -> ndarray, '/' for groups) with root `attrs` to `path`, atomically.

    The file is verified by the validator before it replaces anything at `path`; the sidecar JSON
    (`path` with a .json suffix) follows.
    """
    from ndiv_data.io.validate import validate  # local: validate imports the reader, not the writer

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NdivError(f"cannot create folder {path.parent}: {exc.strerror}") from None
    if not os.access(path.parent, os.W_OK):
        raise NdivError(f"folder is not writable: {path.parent}")
    for stale in path.parent.glob(f".{path.name}.tmp-*"):
        stale.unlink(missing_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        _write_h5(tmp, attrs, arrays, group_attrs or {})
        validate(tmp, check_sidecar=False)
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    write_sidecar(path, attrs, arrays)
    return path
