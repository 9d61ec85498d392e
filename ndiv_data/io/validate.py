"""Deep validation of a dataset file: structure, shapes, dtypes, per-array and whole-file checksums.

Every failure is one DatasetError line; corruption (a flipped byte, a truncated file) is reported
as such, whether HDF5's fletcher32 filter, a per-array sha256 or the sidecar's sha256 catches it.
"""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from ndiv_data.errors import DatasetError
from ndiv_data.io import schema
from ndiv_data.io.checksums import file_sha256, sidecar_path
from ndiv_data.io.reader import DatasetInfo, check_signature, corrupt, open_h5, read_info
from ndiv_data.io.stream import dataset_sha256


def _check_array(f: h5py.File, path: Path, name: str, dtype: str, rank: int) -> h5py.Dataset:
    if name not in f:
        raise DatasetError(f"{path} lacks the required array {name!r}")
    dset = f[name]
    if not isinstance(dset, h5py.Dataset):
        raise DatasetError(f"{path}: {name!r} is a group, expected an array")
    if str(dset.dtype) != dtype or dset.ndim != rank:
        raise DatasetError(f"{path}: {name!r} is {dset.dtype} rank {dset.ndim}, expected {dtype} rank {rank}")
    return dset


def _check_structure(f: h5py.File, path: Path, info: DatasetInfo) -> dict:
    arrays = dict(schema.ROW_ARRAYS) | dict(schema.STATE_ARRAYS)
    arrays |= schema.SPLIT_ARRAYS if info.kind == "sparse" else schema.DENSE_ARRAYS
    dsets = {name: _check_array(f, path, name, *spec) for name, spec in arrays.items()}
    n, m = info.num_samples, info.num_states
    size = info.image_size
    expected = {
        "action": (n, info.action_dim),
        "state_index": (n,),
        "next_state": (n, info.state_dim),
        "next_image": (n, size, size, 3),
        "states/id": (m,),
        "states/state": (m, info.state_dim),
        "states/image": (m, size, size, 3),
    }
    if info.kind == "dense":
        expected["constraint/component"] = (n,)
    for name, shape in expected.items():
        if dsets[name].shape != shape:
            raise DatasetError(f"{path}: {name!r} has shape {dsets[name].shape}, expected {shape}")
    if len(info.action_units) != info.action_dim or info.action_low.shape != (info.action_dim,):
        raise DatasetError(f"{path}: action_names, action_units and action_low/high disagree in length")
    if not np.all(info.action_high > info.action_low):
        raise DatasetError(f"{path}: action_high must exceed action_low in every dimension")
    if info.kind == "sparse" and schema.CONSTRAINT_GROUP in f:
        raise DatasetError(f"{path}: a sparse file must not carry the hidden constraint")
    if info.kind == "dense" and "splits" in f:
        raise DatasetError(f"{path}: a dense file carries no training splits")
    if info.image_states and (info.kind != "sparse" or not 0 < info.image_states < m):
        raise DatasetError(f"{path}: image_states {info.image_states} needs a sparse file with more states ({m})")
    chosen = schema.state_set(f.attrs)
    if chosen is not None and (info.kind != "dense" or chosen not in schema.STATE_SETS):
        raise DatasetError(f"{path}: state_set {chosen!r} is not allowed on a {info.kind} file "
                           f"(dense files only: {', '.join(schema.STATE_SETS)})")
    return dsets


def _check_values(f: h5py.File, path: Path, info: DatasetInfo, dsets: dict) -> None:
    """Every array's sha256 (a slab at a time, so memory does not grow with the file), then the values:
    state_index in range, finite actions and next states inside the action box, splits that partition."""
    span = info.action_high - info.action_low
    low, high = info.action_low - 1e-6 * span, info.action_high + 1e-6 * span
    problems: dict[str, str] = {}  # the first failure of each kind, reported once every sha256 matched

    def note(kind: str, failed: bool, message: str) -> None:
        if failed:
            problems.setdefault(kind, f"{path}: {message}")

    def index(s):
        note("index", s.size and (s.min() < 0 or s.max() >= info.acting_states),
             f"state_index points outside the {info.acting_states} states that have rows")

    def finite(s):
        note("finite", not np.all(np.isfinite(s)), "action or next_state holds NaN or inf")

    def action(s):
        finite(s)
        note("box", s.size and (np.any(s < low) or np.any(s > high)), "some actions lie outside [action_low, action_high]")

    checks = {"state_index": index, "action": action, "next_state": finite}
    splits = {}
    for dset in _all_datasets(f):
        name = dset.name.lstrip("/")
        stored = dset.attrs.get(schema.CHECKSUM_ATTR)
        if stored is None:
            raise DatasetError(f"{path}: array {name!r} has no sha256 attribute")
        check = checks.get(name) if name in dsets else None
        if name in schema.SPLIT_ARRAYS:
            check = splits.setdefault(name, []).append
        try:
            digest = dataset_sha256(dset, check)
        except OSError as exc:
            raise DatasetError(f"{path} is corrupt: {dset.name} fails its HDF5 checksum ({str(exc).splitlines()[0]})") from None
        if digest != (stored.decode() if isinstance(stored, bytes) else stored):
            raise DatasetError(f"{path} is corrupt: array {name!r} does not match its sha256")
    for kind in ("index", "finite", "box"):
        if kind in problems:
            raise DatasetError(problems[kind])
    if info.kind == "dense":  # two small per-row arrays (6 bytes a row), read whole once the sha256s matched
        _check_constraint(f, path, info, dsets["state_index"][()], dsets["constraint/component"][()])
    if info.kind == "sparse":
        rows = np.concatenate([np.concatenate(splits.get(name, [np.zeros(0, np.int64)])) for name in schema.SPLIT_ARRAYS])
        if rows.size != info.num_samples or not np.array_equal(np.sort(rows), np.arange(info.num_samples)):
            raise DatasetError(f"{path}: splits/train and splits/val must partition the rows")


def _check_constraint(f: h5py.File, path: Path, info: DatasetInfo, index: np.ndarray, component: np.ndarray) -> None:
    """The hidden constraint: a known family, its parameters per state, and every row's component in range."""
    from ndiv_data.constraints import FAMILIES, region_from_group

    group = f[schema.CONSTRAINT_GROUP]
    family = group.attrs.get("family")
    family = family.decode() if isinstance(family, bytes) else family
    if family not in FAMILIES:
        raise DatasetError(f"{path}: unknown constraint family {family!r} (known: {', '.join(FAMILIES)})")
    counts = np.asarray(group.attrs.get("num_components", []))
    if counts.shape != (info.num_states,) or not np.issubdtype(counts.dtype, np.integer) or np.any(counts < 1):
        raise DatasetError(f"{path}: constraint num_components must hold one positive count per state")
    params = group.get("params")
    fields = sorted(k for k in FAMILIES[family].__dataclass_fields__ if k != "family")
    if not isinstance(params, h5py.Group) or sorted(params) != fields:
        found = sorted(params) if isinstance(params, h5py.Group) else "none"
        raise DatasetError(f"{path}: constraint/params must hold {', '.join(fields)} for family {family} (found {found})")
    for name in fields:
        if not isinstance(params[name], h5py.Dataset) or params[name].shape[:1] != (info.num_states,):
            raise DatasetError(f"{path}: constraint/params/{name} must have one entry per state ({info.num_states})")
    for row in range(info.num_states):
        try:
            region = region_from_group(group, row)
        except (ValueError, TypeError, KeyError) as exc:
            raise DatasetError(f"{path}: the constraint of state row {row} is malformed ({exc})") from None
        if region.num_components != counts[row]:
            raise DatasetError(f"{path}: state row {row} has {region.num_components} constraint cells, "
                               f"num_components says {counts[row]}")
    if component.size and (component.min() < 0 or np.any(component >= counts[index])):
        raise DatasetError(f"{path}: constraint/component holds a component outside 0..num_components-1 of its state")


def _all_datasets(f: h5py.File) -> list:
    found = []
    f.visititems(lambda _, obj: found.append(obj) if isinstance(obj, h5py.Dataset) else None)
    return found


def verify_sidecar(path: Path) -> None:
    side = sidecar_path(path)
    if not side.exists():
        raise DatasetError(f"{path}: its sidecar {side.name} is missing")
    try:
        body = json.loads(side.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise DatasetError(f"{path}: its sidecar {side.name} is not valid JSON") from None
    if not isinstance(body, dict):
        raise DatasetError(f"{path}: its sidecar {side.name} is not a JSON object")
    size = path.stat().st_size
    if body.get("size_bytes") not in (None, size):
        raise DatasetError(f"{path} is corrupt or truncated, or {side.name} describes another file: "
                           f"{size} bytes, {side.name} says {body.get('size_bytes')}")
    if body.get("sha256") != file_sha256(path):
        raise DatasetError(f"{path} is corrupt or was changed: its sha256 differs from {side.name}")


def validate(path, check_sidecar: bool = True, deep: bool = True) -> DatasetInfo:
    """Validate the file at `path`; return its DatasetInfo, or raise one-line DatasetError.

    With `check_sidecar`, the whole-file sha256 is compared first, before HDF5 parses a byte: a
    corrupted file can crash the HDF5 library (a segfault on damaged metadata), a checksum cannot.
    """
    path = Path(path)
    check_signature(path)
    if check_sidecar:
        verify_sidecar(path)
    with open_h5(path) as f:
        try:
            info = read_info(f, path)
            dsets = _check_structure(f, path, info)
            if deep:
                _check_values(f, path, info, dsets)
        except (OSError, KeyError, RuntimeError, ValueError, TypeError) as exc:
            raise corrupt(path, exc) from None
    return info
