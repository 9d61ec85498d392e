"""Shards: files holding the rows of a contiguous range of work units, and joining them into datasets.

`ndiv-data generate TASK --shard K/N` samples only shard K's units (the unit list is fixed by the
request, and every unit draws from its own random stream, so the shards of a request partition the
rows of the unsharded run) and writes KIND.shard-K-of-N.h5. `merge_shards` checks that the shards of
each kind come from one request and cover every unit exactly once, concatenates their rows in unit
order and assembles the file exactly as a single-machine run does (states, splits, constraint) with
the same writer: the merged sparse.h5 / dense.h5 are byte-identical to an unsharded run's.

A shard file is HDF5 with root attributes `ndiv_shard` (format version), `kind`, `request` (JSON:
every option that fixes the content), `shard_index`, `shard_count`, `unit_start`, `unit_stop`,
`num_units`, `generator` (JSON), and the row arrays `action`, `state_index`, `next_state`,
`next_image`, `component`, each with its `sha256` attribute.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from ndiv_data.errors import NdivError
from ndiv_data.io import schema
from ndiv_data.io.writer import array_sha256, write_dataset

SHARD_FORMAT = "1"
ROW_NAMES = ("action", "state_index", "next_state", "next_image", "component")
# the options that fix a file's content; workers and the output folder do not
REQUEST_FIELDS = ("task", "n", "dense_n", "dense", "states", "test_states", "seed", "image_size", "device",
                  "task_overrides")


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """'K/N' -> (K, N); None stays None. Range checks are GenerateRequest.check's."""
    if text is None:
        return None
    parts = text.split("/")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise NdivError(f"--shard takes K/N (shard K of N, 0-based, e.g. 0/8), got {text!r}")
    return int(parts[0]), int(parts[1])


def shard_path(out, kind: str, index: int, count: int) -> Path:
    return Path(out) / f"{kind}.shard-{index}-of-{count}.h5"


def request_key(req) -> dict:
    return {name: getattr(req, name) for name in REQUEST_FIELDS}


def write_shard(path, req, kind: str, units: tuple[int, int, int], rows: dict) -> Path:
    """Write one shard file atomically (temporary file, then os.replace)."""
    from ndiv_data.generate import versions

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    start, stop, total = units
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["ndiv_shard"] = SHARD_FORMAT
            f.attrs["kind"] = kind
            f.attrs["request"] = json.dumps(request_key(req), sort_keys=True)
            f.attrs["generator"] = json.dumps(versions(), sort_keys=True)
            for name, value in (("shard_index", req.shard[0]), ("shard_count", req.shard[1]),
                                ("unit_start", start), ("unit_stop", stop), ("num_units", total)):
                f.attrs[name] = int(value)
            for name in ROW_NAMES:
                array = np.asarray(rows[name])
                dset = f.create_dataset(name, data=array, **schema.storage_options(name, array.shape))
                dset.attrs[schema.CHECKSUM_ATTR] = array_sha256(array)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_shard(path) -> dict:
    """A shard's header and rows, checksums verified; one-line NdivError for anything else."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("ndiv_shard") is None:
                raise NdivError(f"{path} is not an ndiv shard file (made by `ndiv-data generate --shard`)")
            head = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
            rows = {}
            for name in ROW_NAMES:
                data = f[name][()]
                if array_sha256(data) != f[name].attrs[schema.CHECKSUM_ATTR]:
                    raise NdivError(f"{path} is corrupt: {name!r} does not match its sha256")
                rows[name] = data
    except (OSError, KeyError) as exc:
        raise NdivError(f"{path} is not a readable shard file ({str(exc).splitlines()[0]})") from None
    if str(head["ndiv_shard"]) != SHARD_FORMAT:
        raise NdivError(f"{path} has shard format {head['ndiv_shard']}, this ndiv reads {SHARD_FORMAT}: "
                        "merge with the ndiv that made it")
    head["request"] = json.loads(head["request"])
    head["generator"] = json.loads(head["generator"])
    for name in ("shard_index", "shard_count", "unit_start", "unit_stop", "num_units"):
        head[name] = int(head[name])
    return {"path": path, **head, "rows": rows}


def find_shards(inputs) -> list[Path]:
    """Shard files among `inputs`: files as given, folders searched for *.shard-*-of-*.h5 (not recursively)."""
    found = []
    for item in map(Path, inputs):
        if item.is_dir():
            found += sorted(item.glob("*.shard-*-of-*.h5"))
        elif item.exists():
            found.append(item)
        else:
            raise NdivError(f"no such shard file or folder: {item}")
    if not found:
        raise NdivError("no shard files found (expected KIND.shard-K-of-N.h5, from `ndiv-data generate --shard K/N`)")
    return found


def _check_complete(kind: str, shards: list[dict]) -> list[dict]:
    first = shards[0]
    for s in shards[1:]:
        if s["request"] != first["request"]:
            raise NdivError(f"{s['path']} comes from another request than {first['path']} (task, sizes or seed differ)")
        if s["shard_count"] != first["shard_count"] or s["num_units"] != first["num_units"]:
            raise NdivError(f"{s['path']} is one of {s['shard_count']} shards, "
                            f"{first['path']} one of {first['shard_count']}")
        if s["generator"] != first["generator"]:
            raise NdivError(f"{s['path']} was made by other software versions than {first['path']}: "
                            f"{s['generator']} vs {first['generator']}")
    shards = sorted(shards, key=lambda s: s["shard_index"])
    indices = [s["shard_index"] for s in shards]
    count = first["shard_count"]
    if len(set(indices)) != len(indices):
        raise NdivError(f"{kind}: shard {next(i for i in indices if indices.count(i) > 1)} of {count} is given twice")
    missing = sorted(set(range(count)) - set(indices))
    if missing:
        raise NdivError(f"{kind}: missing shards {', '.join(map(str, missing))} (of {count})")
    edge = 0
    for s in shards:
        if s["unit_start"] != edge:
            raise NdivError(f"{s['path']} starts at unit {s['unit_start']}, expected {edge}")
        edge = s["unit_stop"]
    if edge != first["num_units"]:
        raise NdivError(f"{kind}: the shards cover {edge} of {first['num_units']} work units")
    return shards


def merge_shards(inputs, out) -> list[Path]:
    """Join complete sets of shards (per kind) into OUT/KIND.h5 with sidecars; return the paths written."""
    from ndiv_data.build import GenerateRequest, assemble_kind, plan_kind

    by_kind: dict[str, list[dict]] = {}
    for path in find_shards(inputs):
        shard = read_shard(path)
        by_kind.setdefault(shard["kind"], []).append(shard)
    requests = {json.dumps(s[0]["request"], sort_keys=True) for s in by_kind.values()}
    if len(requests) > 1:
        raise NdivError("the shards come from more than one request (task, sizes or seed differ)")
    request = next(iter(by_kind.values()))[0]["request"]
    expected = ["sparse", "dense"] if request["dense"] else ["sparse"]
    absent = [k for k in expected if k not in by_kind]
    if absent:
        raise NdivError(f"no {' or '.join(absent)} shards among the inputs "
                        f"(the request writes {' and '.join(expected)})")
    req = GenerateRequest(out=Path(out), **request)
    written = []
    for kind in expected:
        shards = _check_complete(kind, by_kind[kind])
        rows = {name: np.concatenate([s["rows"][name] for s in shards]) for name in ROW_NAMES}
        plan = plan_kind(req, kind)
        if len(plan.units) != shards[0]["num_units"]:
            raise NdivError(f"{kind}: this ndiv plans {len(plan.units)} work units, "
                            f"the shards {shards[0]['num_units']}: merge with the ndiv that made them")
        attrs, arrays, group_attrs = assemble_kind(req, plan, rows, generator=shards[0]["generator"])
        written.append(write_dataset(Path(out) / f"{kind}.h5", attrs, arrays, group_attrs))
    return written
