"""Croissant 1.1 cards (JSON-LD): a dataset folder's metadata and one FileObject per file with sha256.

The card is `croissant.json` beside the files and their sidecar JSONs. It describes every ndiv
dataset file of the folder (each validated first, so a card never vouches for a bad file) and lists
the arrays with their shapes and units under `variableMeasured` (specs/dataset.md has the layout).
Croissant RecordSets can only extract fields from CSV, JSON, Parquet, images and the like, not from
arrays inside an HDF5 file: `build_card(..., describe=...)` takes the RecordSets (and the files they
read) from a describer, ndiv_data/export/croissant.py's for the folder's Parquet export, which
`ndiv-data card` brings up to date first. Without one the card has no RecordSet.
"""
from __future__ import annotations

import datetime as dt
import json
import os
from pathlib import Path

from ndiv_data import __version__
from ndiv_data.errors import DatasetError
from ndiv_data.io import schema
from ndiv_data.io.atomic import write_text_atomic
from ndiv_data.io.checksums import file_sha256, sidecar_path
from ndiv_data.io.validate import validate

CARD_NAME = "croissant.json"
CROISSANT = "http://mlcommons.org/croissant/1.1"
HDF5_MIME = "application/x-hdf5"
# Appendix 1 of the Croissant 1.1 specification, with schema.org as https: the appendix writes
# http, but mlcroissant (the reference implementation) only recognises https://schema.org/Dataset.
CONTEXT = {
    "@language": "en",
    "@vocab": "https://schema.org/",
    "sc": "https://schema.org/",
    "cr": "http://mlcommons.org/croissant/",
    "rai": "http://mlcommons.org/croissant/RAI/",
    "dct": "http://purl.org/dc/terms/",
    "annotation": "cr:annotation",
    "arrayShape": "cr:arrayShape",
    "citeAs": "cr:citeAs",
    "column": "cr:column",
    "conformsTo": "dct:conformsTo",
    "containedIn": "cr:containedIn",
    "data": {"@id": "cr:data", "@type": "@json"},
    "dataType": {"@id": "cr:dataType", "@type": "@vocab"},
    "equivalentProperty": "cr:equivalentProperty",
    "examples": {"@id": "cr:examples", "@type": "@json"},
    "excludes": "cr:excludes",
    "extract": "cr:extract",
    "field": "cr:field",
    "fileProperty": "cr:fileProperty",
    "fileObject": "cr:fileObject",
    "fileSet": "cr:fileSet",
    "format": "cr:format",
    "includes": "cr:includes",
    "isArray": "cr:isArray",
    "isLiveDataset": "cr:isLiveDataset",
    "jsonPath": "cr:jsonPath",
    "key": "cr:key",
    "md5": "cr:md5",
    "parentField": "cr:parentField",
    "recordSet": "cr:recordSet",
    "references": "cr:references",
    "regex": "cr:regex",
    "readLines": "cr:readLines",
    "sdVersion": "cr:sdVersion",
    "separator": "cr:separator",
    "source": "cr:source",
    "subField": "cr:subField",
    "transform": "cr:transform",
    "unArchive": "cr:unArchive",
    "value": "cr:value",
    # Terms that mlcroissant's own context also defines; without them it warns of a non-standard context.
    "path": "cr:path",
    "repeated": "cr:repeated",
    "replace": "cr:replace",
    "samplingRate": "cr:samplingRate",
}
NO_RECORDSET = (
    "Croissant 1.1 RecordSets cannot extract arrays from HDF5 files, so this card has none; the arrays "
    "are listed in variableMeasured and read with h5py or the ndiv loaders (docs/loading.md)."
)
WITH_RECORDSETS = (
    "The HDF5 arrays are listed in variableMeasured; the RecordSets (one per file) read the same rows from "
    "the folder's Parquet export (parquet/, images as PNG), which Croissant readers can load."
)


def card_path(path) -> Path:
    """The card of a dataset folder, or of the folder holding a dataset file."""
    path = Path(path)
    return (path if path.is_dir() else path.parent) / CARD_NAME


def file_object(path: Path, encoding: str, description: str) -> dict:
    return {
        "@type": "cr:FileObject",
        "@id": path.name,
        "name": path.name,
        "description": description,
        "contentUrl": path.name,
        "contentSize": f"{os.path.getsize(path)} B",
        "encodingFormat": encoding,
        "sha256": file_sha256(path),
    }


def _variables(path: Path) -> list[dict]:
    body = json.loads(sidecar_path(path).read_text())
    return [
        {
            "@type": "sc:PropertyValue",
            "name": f"{path.name}:{name}",
            "description": f"array {name!r}, shape {spec['shape']}, {spec['dtype']}",
            "unitText": ", ".join(spec["units"]) if isinstance(spec["units"], list) else (spec["units"] or ""),
        }
        for name, spec in sorted(body.get("features", {}).items())
    ]


def is_dataset_file(path) -> bool:
    """A folder's .h5 file that is one of its datasets: not a file still being written (hidden:
    .NAME.tmp-PID) nor a shard (KIND.shard-K-of-N.h5, the input of `merge`, without a sidecar)."""
    name = Path(path).name
    return name.endswith(".h5") and not name.startswith(".") and ".shard-" not in name


def dataset_files(path) -> list[Path]:
    """The dataset file `path`, or the dataset files of the folder `path` sorted by name: what the card,
    the exports and their RecordSets describe. One DatasetError line when there are none."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise DatasetError(f"no such file or folder: {path}")
    files = sorted(p for p in path.glob("*.h5") if is_dataset_file(p))
    if not files:
        raise DatasetError(f"{path} holds no .h5 dataset files")
    return files


def build_card(path, license_url: str = "https://opensource.org/licenses/MIT", describe=None) -> dict:
    """The card of the folder `path` (or of the folder of the dataset file `path`), as a dict.

    `describe(folder, infos, digests)` -> (distribution entries, RecordSets), given file name ->
    DatasetInfo and file name -> sha256 of the folder's dataset files: the card's RecordSets and the
    files they read (none without it).
    """
    path = Path(path)
    files = dataset_files(path.parent if path.is_file() else path)
    infos = [validate(f) for f in files]  # deep, with the sidecar: one DatasetError line if any is bad
    tasks = sorted({i.task for i in infos})
    distribution, variables = [], []
    for f, info in zip(files, infos):
        what = f"ndiv {info.kind} file of task {info.task!r}: {info.num_samples} rows over {info.num_states} states"
        distribution.append(file_object(f, HDF5_MIME, f"{what} (schema {schema.SCHEMA_NAME} {info.schema_version})"))
        distribution.append(file_object(sidecar_path(f), "application/json", f"sidecar metadata of {f.name}"))
        variables += _variables(f)
    digests = {o["contentUrl"]: o["sha256"] for o in distribution if o["encodingFormat"] == HDF5_MIME}
    extra, record_sets = describe(files[0].parent, {f.name: i for f, i in zip(files, infos)}, digests) if describe else ([], [])
    distribution += extra
    first = infos[0]
    return {
        "@context": CONTEXT,
        "@type": "sc:Dataset",
        "conformsTo": CROISSANT,
        "name": f"ndiv-{'-'.join(tasks)}-seed{first.seed}",
        "description": (
            f"Simulated physical manipulations ({', '.join(tasks)}) for learning a hidden action space "
            "from few observations: per row a state, an action and the simulated outcome (state and image); "
            "dense files add the hidden valid set. " + (WITH_RECORDSETS if record_sets else NO_RECORDSET)
        ),
        "license": license_url,
        "version": schema.SCHEMA_VERSION,
        "datePublished": dt.datetime.fromtimestamp(max(f.stat().st_mtime for f in files), dt.timezone.utc).date().isoformat(),
        "keywords": ["simulation", "manipulation", "action space", "normalized diversification", "HDF5"],
        "isLiveDataset": False,
        "sdVersion": __version__,
        "distribution": distribution,
        "variableMeasured": variables,
        "recordSet": record_sets,
    }


def write_card(path, **kwargs) -> Path:
    """Write the card beside the files, atomically; return its path (keyword arguments: build_card's)."""
    card = build_card(path, **kwargs)
    return write_text_atomic(card_path(path), json.dumps(card, indent=2) + "\n")


def verify_card(path) -> bool:
    """If a card lies beside the dataset file `path`, check the file's sha256 against it.

    Returns False when there is no card, True when it matches; raises one-line DatasetError when
    the card is unreadable, does not list the file, or records another sha256.
    """
    path = Path(path)
    card = card_path(path)
    if not card.exists():
        return False
    try:
        body = json.loads(card.read_text())
        objects = {o.get("contentUrl"): o for o in body.get("distribution", []) if isinstance(o, dict)}
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
        raise DatasetError(f"{card} is not a valid Croissant card (not a JSON object)") from None
    entry = objects.get(path.name)
    if entry is None:
        raise DatasetError(f"{card} does not list {path.name}: rerun `ndiv-data card {path.parent}`")
    if entry.get("sha256") != file_sha256(path):
        raise DatasetError(f"{path} is corrupt or was changed: its sha256 differs from {card.name}")
    return True


def refresh_card(folder) -> Path | None:
    """Rewrite the folder's card when it has one (its files just changed); None when it has none."""
    return write_card(folder) if card_path(folder).exists() else None
