"""Join shard files into the datasets a single-machine run writes.

`ndiv-data generate TASK --shard K/N` samples only shard K's work units (the unit list is fixed by
the request, and every unit draws from its own random stream, so the shards of a request partition
the rows of the unsharded run). `merge_shards` checks that the shards of each kind come from one
request and cover every unit exactly once, concatenates their rows in unit order and assembles the
file exactly as a single-machine run does (states, splits, constraint) with the same writer, copying
the rows from the shard files a slab at a time (memory does not grow with the file): the
merged sparse.h5 / dense.h5 are byte-identical to an unsharded run's. The shard format is
ndiv_data/io/shards.py.
"""
from __future__ import annotations

import json
from pathlib import Path

from ndiv_data.errors import NdivError
from ndiv_data.generate import GenerateRequest, assemble_kind, plan_kind
from ndiv_data.io.atomic import check_writable_folder
from ndiv_data.io.card import refresh_card
from ndiv_data.io.commit import dataset_transaction
from ndiv_data.io.shards import ROW_NAMES, check_complete, find_shards, read_shard
from ndiv_data.io.stream import Rows
from ndiv_data.io.writer import write_dataset


def merge_shards(inputs, out) -> list[Path]:
    """Join complete sets of shards (per kind) into OUT/KIND.h5 with sidecars; return the paths written."""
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
    try:
        req = GenerateRequest(out=Path(out), **request)
    except TypeError:
        raise NdivError(f"the shards' request is not one this ndiv can read ({sorted(request)})") from None
    check_writable_folder(Path(out))
    with dataset_transaction(out) as stage:  # the merged files replace the folder's together
        for kind in expected:
            shards = check_complete(kind, by_kind[kind])
            rows = {name: Rows.concat([s["rows"][name] for s in shards]) for name in ROW_NAMES}  # read when written
            plan = plan_kind(req, kind)
            if len(plan.units) != shards[0]["num_units"]:
                raise NdivError(f"{kind}: this ndiv plans {len(plan.units)} work units, "
                                f"the shards {shards[0]['num_units']}: merge with the ndiv that made them")
            attrs, arrays, group_attrs = assemble_kind(req, plan, rows, generator=shards[0]["generator"])
            write_dataset(stage / f"{kind}.h5", attrs, arrays, group_attrs)
    refresh_card(out)  # a card lists every file's sha256: it follows the new files
    return [Path(out) / f"{kind}.h5" for kind in expected]
