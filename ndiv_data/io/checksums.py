"""Checksums of arrays and files, and where a file's sidecar JSON lies.

A leaf module: the writer stores these digests, the validator, the loaders, the shard files and the
card check them, and none of those needs the others to do so.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np


def array_sha256(array: np.ndarray) -> str:
    """sha256 of an array's bytes in C order (the `sha256` attribute of every stored array)."""
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()


def file_sha256(path: Path) -> str:
    """sha256 of a whole file, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sidecar_path(path: Path) -> Path:
    """The sidecar JSON of a dataset file: the same name with a .json suffix."""
    return Path(path).with_suffix(".json")
