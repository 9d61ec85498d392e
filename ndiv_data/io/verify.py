"""The check every command that reads a dataset runs first: `ndiv-data validate`'s, in full.

Structure, every array's sha256, the constraint, the whole file's sha256 against its sidecar and, when
the folder has one, its Croissant card. The whole-file sha256 reads the file once more; next to any
use of the data it is cheap (docs/durability.md gives the measured cost).
"""
from __future__ import annotations

from pathlib import Path

from ndiv_data.io.card import verify_card
from ndiv_data.io.reader import DatasetInfo
from ndiv_data.io.validate import validate


def verify(path) -> tuple[DatasetInfo, bool]:
    """(info, whether a card vouches for it) of a valid file; one-line DatasetError otherwise."""
    info = validate(Path(path))
    return info, verify_card(path)


def verified_info(path) -> DatasetInfo:
    return verify(path)[0]
