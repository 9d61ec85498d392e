"""Atomic dataset writer: written to a temporary file a slab at a time, verified, then os.replace'd.

A killed or interrupted run leaves nothing at the final path (at worst a hidden `.NAME.tmp-PID`
file, removed by the next write into the folder), so a reader never sees a half-written dataset
(io/atomic.py, io/h5write.py). `generate` and `merge` write into a staging folder and commit the
files of a request together (io/commit.py).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from ndiv_data.io import schema
from ndiv_data.io.atomic import check_writable_folder, write_text_atomic
from ndiv_data.io.checksums import file_sha256, sidecar_path
from ndiv_data.io.h5write import write_h5
from ndiv_data.io.stream import stored_size, write_array
from ndiv_data.io.validate import validate


def _attr_value(name: str, value):
    if name in schema.JSON_ATTRS and not isinstance(value, str):
        return json.dumps(value, sort_keys=True)
    if isinstance(value, (list, tuple)) and value and isinstance(value[0], str):
        return json.dumps(list(value))
    return value


def _fill_h5(f: h5py.File, attrs: dict, arrays: dict, group_attrs: dict) -> None:
    for key, value in attrs.items():
        f.attrs[key] = _attr_value(key, value)
    for name in sorted(arrays):  # ndarrays, or io.stream.Rows copied a slab at a time
        dset, digest = write_array(f, name, arrays[name])  # the previous dataset closes here
        dset.attrs[schema.CHECKSUM_ATTR] = digest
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
        name: {"shape": list(np.shape(a)), "dtype": str(a.dtype if hasattr(a, "dtype") else np.asarray(a).dtype),
               "units": units.get(name)}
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
        **({"request": str(attrs["request"])} if "request" in attrs else {}),
        **({"image_states": int(attrs["image_states"])} if "image_states" in attrs else {}),
        "features": features(arrays, attrs),
    }
    return write_text_atomic(side, json.dumps(body, indent=2, sort_keys=True) + "\n")


def write_dataset(path, attrs: dict, arrays: dict, group_attrs: dict | None = None) -> Path:
    """Write `arrays` (name -> ndarray, '/' for groups) with root `attrs` to `path`, atomically.

    The file is verified by the validator before it replaces anything at `path`; the sidecar JSON
    (`path` with a .json suffix) follows.
    """
    path = Path(path)
    check_writable_folder(path.parent)
    write_h5(path, lambda f: _fill_h5(f, attrs, arrays, group_attrs or {}),
             verify=lambda tmp: validate(tmp, check_sidecar=False), size=stored_size(arrays))
    write_sidecar(path, attrs, arrays)
    return path
