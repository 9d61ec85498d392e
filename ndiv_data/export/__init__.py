"""Exports of ndiv dataset files to the formats the field trains from (docs/exporting.md).

`parquet`: a Hugging Face-ready folder (hf_parquet.py); `lerobot`: the LeRobotDataset v3 layout
(lerobot.py). Both read the rows through rows.py in bounded batches and write Parquet through
arrow.py, into a folder that is renamed into place only when complete (folder.py). croissant.py
describes the Parquet export to the folder's Croissant card (`ndiv-data card`).
"""
from __future__ import annotations

from pathlib import Path

from ndiv_data.errors import NdivError

FORMATS = ("parquet", "lerobot")


def default_out(path, fmt: str) -> Path:
    """Where an export goes unless told: FOLDER/FORMAT beside the dataset files."""
    path = Path(path)
    return (path.parent if path.is_file() else path) / fmt


def export(path, fmt: str, out=None, **options) -> Path:
    """Export the dataset file `path` (or every file of the folder `path`) as `fmt`; return the folder written."""
    if fmt not in FORMATS:
        raise NdivError(f"unknown export format {fmt!r} (choose one of {', '.join(FORMATS)})")
    out = Path(out) if out is not None else default_out(path, fmt)
    if fmt == "parquet":
        from ndiv_data.export.hf_parquet import export_parquet

        return export_parquet(path, out, **options)
    from ndiv_data.export.lerobot import export_lerobot

    return export_lerobot(path, out, **options)

