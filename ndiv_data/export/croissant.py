"""The Croissant RecordSets of a folder's Parquet export, for the card of the folder (io/card.py builds it).

Croissant readers cannot extract arrays from HDF5 files, but they read Parquet. When the dataset
folder holds an up-to-date Parquet export (FOLDER/parquet, from `ndiv-data export FOLDER --to parquet`),
its shards become one FileSet per source file and one RecordSet per source file (named after it:
`sparse`, `dense`, `dense_seen`) whose fields are the export's columns, plus `split` (from the shard's
file name). `mlcroissant.Dataset(jsonld=CARD).records("sparse")` then yields the rows of sparse.h5.
"""
from __future__ import annotations

import json
from pathlib import Path

from ndiv_data.errors import DatasetError
from ndiv_data.export.columns import COLUMNS
from ndiv_data.io.card import build_card, card_path, file_object, is_dataset_file
from ndiv_data.io.atomic import write_text_atomic

PARQUET_DIR = "parquet"
PARQUET_MIME = "application/x-parquet"
MANIFEST = "ndiv_export.json"
SPLIT_FROM_NAME = r"^(?:.*/)?([a-z_]+)-\d+-of-\d+\.parquet$"
INTEGERS = ("row", "state_index", "state_id", "component")
VECTORS = ("state", "action", "next_state")
IMAGES = ("state_image", "next_image")


def read_manifest(folder: Path) -> dict | None:
    """The Parquet export's manifest in `folder`, or None when the folder has no export."""
    path = Path(folder) / PARQUET_DIR / MANIFEST
    if not path.exists():
        return None
    try:
        body = json.loads(path.read_text())
        return body if body.get("format") == "parquet" else None
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
        raise DatasetError(f"{path} is not a readable export manifest: rerun `ndiv-data export {folder} --to parquet`") from None


def stale_sources(folder: Path, digests: dict[str, str]) -> list[str]:
    """The files (name -> sha256 now) that the folder's export lacks or holds in another version."""
    body = read_manifest(folder)
    recorded = {s["file"]: s["sha256"] for s in (body or {}).get("sources", [])}
    return sorted(name for name, digest in digests.items() if recorded.get(name) != digest)


def _field(config: str, name: str, source: dict, info: dict, description: str) -> dict:
    field = {"@type": "cr:Field", "@id": f"{config}/{name}", "name": name, "description": description}
    if name in VECTORS:
        size = info["state_dim"] if name != "action" else info["action_dim"]
        field |= {"dataType": "sc:Float", "isArray": True, "arrayShape": str(size)}
    elif name in IMAGES:
        field |= {"dataType": "sc:ImageObject"}
        source = source | {"transform": {"jsonPath": "bytes"}}  # datasets.Image: a struct of PNG bytes and a path
    else:
        field |= {"dataType": "sc:Integer" if name in INTEGERS else "sc:Text"}
    return field | {"source": source}


def parquet_parts(folder: Path, infos: dict, digests: dict) -> tuple[list[dict], list[dict]]:
    """(distribution entries, RecordSets) of the folder's Parquet export, for io/card.py's build_card;
    ([], []) when the folder has none.

    `infos`, `digests`: file name -> DatasetInfo and -> sha256 of the folder's dataset files (validated
    by the card). An export that does not hold exactly their current versions is an error: a card
    never describes stale rows.
    """
    folder = Path(folder)
    body = read_manifest(folder)
    if body is None:
        return [], []
    stale = stale_sources(folder, digests)
    if stale:
        raise DatasetError(f"{folder}/{PARQUET_DIR} does not hold the current {', '.join(stale)}: "
                           f"rerun `ndiv-data export {folder} --to parquet`, or `ndiv-data card {folder}`")
    manifest = file_object(folder / PARQUET_DIR / MANIFEST, "application/json",
                           "the Parquet export's manifest: each source file's sha256 and ndiv's version")
    name = f"{PARQUET_DIR}/{MANIFEST}"
    file_sets, record_sets = [manifest | {"@id": name, "name": name, "contentUrl": name}], []
    for src in body["sources"]:
        config, info = Path(src["file"]).stem, infos.get(src["file"])
        if info is None:
            raise DatasetError(f"{folder}/{PARQUET_DIR} exports {src['file']}, which the folder no longer holds: "
                               f"rerun `ndiv-data export {folder} --to parquet`")
        set_id = f"{PARQUET_DIR}/{config}"
        file_sets.append({"@type": "cr:FileSet", "@id": set_id, "name": set_id,
                          "description": f"Parquet shards of {src['file']} (sha256 {src['sha256']}): "
                                         f"{', '.join(f'{k} {v} rows' for k, v in src['splits'].items())}",
                          "encodingFormat": PARQUET_MIME, "includes": f"{PARQUET_DIR}/{config}/*.parquet"})
        dims = {"state_dim": info.state_dim, "action_dim": info.action_dim}
        columns = [c for c in COLUMNS if c != "component" or info.kind == "dense"]
        fields = [_field(config, name, {"fileSet": {"@id": set_id}, "extract": {"column": name}}, dims, COLUMNS[name])
                  for name in columns]
        fields.append(_field(config, "split", {"fileSet": {"@id": set_id}, "extract": {"fileProperty": "fullpath"},
                                               "transform": {"regex": SPLIT_FROM_NAME}}, dims,
                             "the split: train or validation (sparse files), test (dense files)"))
        record_sets.append({"@type": "cr:RecordSet", "@id": config, "name": config,
                            "description": f"the rows of {src['file']} ({info.kind}, task {info.task})",
                            "field": fields})
    return file_sets, record_sets


def refresh_parquet(path) -> Path | None:
    """Bring the Parquet export of a dataset folder (FOLDER/parquet) up to date: write it when it is
    absent or does not hold the current version of every dataset file; return it when written."""
    from ndiv_data.export import export
    from ndiv_data.io.checksums import file_sha256

    path = Path(path)
    folder = path.parent if path.is_file() else path
    digests = {f.name: file_sha256(f) for f in sorted(folder.glob("*.h5")) if is_dataset_file(f)}
    if digests and not stale_sources(folder, digests):
        return None
    return export(folder, "parquet", folder / PARQUET_DIR)


def write_card(path, export: bool = True) -> Path:
    """`ndiv-data card`: the folder's card with RecordSets over its Parquet export, which `export` first
    brings up to date (written when absent or stale); without `export`, an export present is described
    if current. Returns the card's path."""
    if export:
        refresh_parquet(path)
    card = build_card(path, describe=parquet_parts)
    return write_text_atomic(card_path(path), json.dumps(card, indent=2) + "\n")
