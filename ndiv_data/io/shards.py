"""Shard files: the rows of a contiguous range of work units of one file, for `ndiv-data merge`.

A shard file is HDF5 with root attributes `ndiv_shard` (format version), `kind`, `request` (JSON:
every option that fixes the content), `generator` (JSON: the software versions that sampled the
rows), `shard_index`, `shard_count`, `unit_start`, `unit_stop`, `num_units`, and the row arrays
`action`, `state_index`, `next_state`, `next_image`, `component`, each with its `sha256` attribute.

This module is the format alone (write, read, find, check that a set is complete); which units a
shard samples and how the merged file is assembled belong to the pipeline (ndiv_data/generate.py,
ndiv_data/merge.py).
"""
from __future__ import annotations

import json
from pathlib import Path

import h5py

from ndiv_data.errors import NdivError
from ndiv_data.io import schema
from ndiv_data.io.h5write import write_h5
from ndiv_data.io.stream import Rows, Segment, dataset_sha256, stored_size, write_array

SHARD_FORMAT = "1"
ROW_NAMES = ("action", "state_index", "next_state", "next_image", "component")
HEADER = ("ndiv_shard", "kind", "request", "generator", "shard_index", "shard_count", "unit_start", "unit_stop",
          "num_units")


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


def write_shard(path, kind: str, request: dict, generator: dict, shard: tuple[int, int],
                units: tuple[int, int, int], rows: dict) -> Path:
    """Write one shard file atomically; return its path.

    `request`: the options that fix the content; `generator`: the software versions that sampled
    `rows`; `shard`: (index, count); `units`: (start, stop, total) of the work units it holds.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    index, count = shard
    start, stop, total = units

    def fill(f: h5py.File) -> None:
        f.attrs["ndiv_shard"] = SHARD_FORMAT
        f.attrs["kind"] = kind
        f.attrs["request"] = json.dumps(request, sort_keys=True)
        f.attrs["generator"] = json.dumps(generator, sort_keys=True)
        for name, value in (("shard_index", index), ("shard_count", count),
                            ("unit_start", start), ("unit_stop", stop), ("num_units", total)):
            f.attrs[name] = int(value)
        for name in ROW_NAMES:  # ndarrays, or io.stream.Rows (spooled) copied a slab at a time
            dset, digest = write_array(f, name, rows[name])
            dset.attrs[schema.CHECKSUM_ATTR] = digest

    write_h5(path, fill, size=stored_size(rows))
    return path


def read_shard(path) -> dict:
    """A shard's header and its rows as io.stream.Rows (read when copied), every checksum verified by a
    pass over the file a slab at a time; one-line NdivError for anything else."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("ndiv_shard") is None:
                raise NdivError(f"{path} is not an ndiv shard file (made by `ndiv-data generate --shard`)")
            head = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
            missing = [k for k in HEADER if k not in head]
            if missing:
                raise NdivError(f"{path} is not a complete shard file: it lacks {', '.join(missing)}")
            rows = {}
            for name in ROW_NAMES:
                dset = f[name]
                if dataset_sha256(dset) != dset.attrs[schema.CHECKSUM_ATTR]:
                    raise NdivError(f"{path} is corrupt: {name!r} does not match its sha256")
                rows[name] = Rows([Segment(path, name, 0, dset.shape[0])], dset.shape[1:], dset.dtype)
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise NdivError(f"{path} is not a readable shard file ({str(exc).splitlines()[0]})") from None
    if str(head["ndiv_shard"]) != SHARD_FORMAT:
        raise NdivError(f"{path} has shard format {head['ndiv_shard']}, this ndiv reads {SHARD_FORMAT}: "
                        "merge with the ndiv that made it")
    try:
        head["request"] = json.loads(head["request"])
        head["generator"] = json.loads(head["generator"])
        for name in ("shard_index", "shard_count", "unit_start", "unit_stop", "num_units"):
            head[name] = int(head[name])
    except (ValueError, TypeError):
        raise NdivError(f"{path} has a malformed shard header (request, generator or unit counts)") from None
    if not isinstance(head["request"], dict):
        raise NdivError(f"{path} has a malformed shard header (its request is not a JSON object)")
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


def check_complete(kind: str, shards: list[dict]) -> list[dict]:
    """The shards (read_shard's dicts) of one kind in unit order, once checked to come from one request
    and one set of software versions and to cover every work unit exactly once."""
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
