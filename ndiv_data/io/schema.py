"""The dataset contract of specs/dataset.md as constants: names, versions, required arrays, storage.

specs/dataset.schema.json states the same facts for readers without this library; a test keeps the
two in agreement.
"""
from __future__ import annotations

SCHEMA_NAME = "ndiv.dataset"
SCHEMA_VERSION = "1.2.0"
KINDS = ("sparse", "dense")

# Root attributes every file carries. JSON-encoded ones hold lists/objects as UTF-8 JSON text,
# so any HDF5 reader in any language gets plain strings.
REQUIRED_ATTRS = (
    "schema", "schema_version", "task", "kind", "seed", "num_states", "num_samples",
    "action_names", "action_units", "action_low", "action_high", "state_layout",
    "image_size", "sim_params", "generator",
)
JSON_ATTRS = ("action_names", "action_units", "state_layout", "sim_params", "generator")
# Root attributes a file may carry; files written before them still validate.
# `state_set` (dense files): which states the file holds, one of STATE_SETS.
# `request` (1.1.0): the id of the generate request the file belongs to (io/pairing.py); the files of
# one folder that share it were generated together.
# `image_states` (1.2.0, sparse files): K, the states table's last K states are image-only (ids 2^32 + k,
# no row points at them): renders for the encoders.
OPTIONAL_ATTRS = ("state_set", "request", "image_states")
STATE_SETS = ("held_out", "seen", "fixed")  # ids M..M+T-1 / sparse ids 0..K-1 / a fixed-state task's one state
SEEN_FILE = "dense_seen"  # OUT/dense_seen.h5: the dense file of the first K training states

# name -> (dtype, rank); shapes are checked against each other by the validator.
ROW_ARRAYS = {
    "action": ("float32", 2),
    "state_index": ("int32", 1),
    "next_state": ("float32", 2),
    "next_image": ("uint8", 4),
}
STATE_ARRAYS = {
    "states/id": ("int64", 1),
    "states/state": ("float32", 2),
    "states/image": ("uint8", 4),
}
SPLIT_ARRAYS = {"splits/train": ("int64", 1), "splits/val": ("int64", 1)}
DENSE_ARRAYS = {"constraint/component": ("int16", 1)}  # per row of a dense file
CONSTRAINT_GROUP = "constraint"

ROWS_PER_CHUNK = 1024
CHECKSUM_ATTR = "sha256"  # per-dataset attribute: sha256 of the array's C-order bytes
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def state_set(attrs) -> str | None:
    """A dense file's state set from its root attributes (None for sparse files and older dense files)."""
    value = attrs.get("state_set")
    return value.decode() if isinstance(value, bytes) else (None if value is None else str(value))


def parse_version(text: str) -> tuple[int, int, int]:
    parts = str(text).split(".")
    if len(parts) != 3 or not all(p.isdigit() for p in parts):
        raise ValueError(f"not a semantic version: {text!r}")
    return int(parts[0]), int(parts[1]), int(parts[2])


def storage_options(name: str, shape: tuple[int, ...]) -> dict:
    """HDF5 chunking and filters for one array: one image per chunk, ~1k rows for low-dim arrays."""
    opts = {"shuffle": True, "fletcher32": True, "compression": "gzip", "compression_opts": 4}
    if len(shape) == 0 or shape[0] == 0:
        return {}
    if len(shape) == 4:
        opts["chunks"] = (1, *shape[1:])
    else:
        opts["chunks"] = (min(shape[0], ROWS_PER_CHUNK), *shape[1:])
    return opts
