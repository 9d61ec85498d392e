"""Which files belong together: the request id of a file, and the check of a sparse/dense pair.

Every file that `generate` (or `merge`) writes carries the root attribute `request`: the sha256 of the
canonical JSON of the options that fix its content (GenerateRequest.content_key without `dense`,
which says whether a dense file is written, not what any file holds). Two files with one id come from
one request. A pair with different ids, or a different task, seed, image size, schema version (one
generate run writes one), action box, state layout or task parameters, is refused with what differs;
for files older than the attribute these are the whole check.
"""
from __future__ import annotations

import hashlib
import json

import numpy as np

from ndiv_data.errors import DatasetError
from ndiv_data.io.reader import DatasetInfo


def request_id(content: dict) -> str:
    """The id of a request: sha256 of the canonical JSON of `content` (the options that fix the files)."""
    body = {k: v for k, v in content.items() if k != "dense"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def differences(a: DatasetInfo, b: DatasetInfo) -> list[str]:
    """What differs between the generation of two files (empty when they come from one request)."""
    found = []
    for name in ("task", "seed", "image_size", "schema_version"):
        if getattr(a, name) != getattr(b, name):
            found.append(f"{name} {getattr(a, name)} vs {getattr(b, name)}")
    if a.action_low.shape != b.action_low.shape or not (
            np.array_equal(a.action_low, b.action_low) and np.array_equal(a.action_high, b.action_high)):
        found.append("the action box")
    keys = sorted(set(a.sim_params) | set(b.sim_params))
    changed = [k for k in keys if a.sim_params.get(k) != b.sim_params.get(k)]
    if changed:
        shown = ", ".join(f"{k} {a.sim_params.get(k)!r} vs {b.sim_params.get(k)!r}" for k in changed[:3])
        found.append(f"task parameters ({shown}{', ...' if len(changed) > 3 else ''})")
    if a.state_layout != b.state_layout:
        found.append("the state layout")
    if a.request is not None and b.request is not None and a.request != b.request:
        found.append(f"request {a.request[:12]} vs {b.request[:12]}")
    return found


def check_pair(train: DatasetInfo, other: DatasetInfo, what: str = "the training file") -> None:
    """Refuse `other` (a dense file) unless it was generated with `train` (one DatasetError line)."""
    found = differences(train, other)
    if found:
        raise DatasetError(f"{other.path} was not generated with {what} {train.path}: {'; '.join(found)} "
                           "(generate both in one run)")
