"""`ndiv-data export DIR --to parquet`: a Hugging Face-ready folder of Parquet shards and a dataset card.

    OUT/README.md                                 dataset card: YAML (configs, features, split sizes) + prose
    OUT/ndiv_export.json                          the format, ndiv's version, each source file and its sha256
    OUT/sparse/train-00000-of-00001.parquet       one config per source file, its splits as file prefixes:
    OUT/sparse/validation-00000-of-00001.parquet  sparse.h5 -> train, validation (its splits/train, splits/val)
    OUT/dense/test-00000-of-00001.parquet         dense.h5, dense_seen.h5 -> test

`datasets.load_dataset(OUT)` reads the card's configs (sparse is the default;
`load_dataset(OUT, "dense")`), and `load_dataset("parquet", data_files={"train": "OUT/sparse/train-*.parquet"})`
reads any shard set directly. Images are `datasets.Image` (PNG), vectors fixed-length lists, actions in
physical units. Only the rows are exported: a dense file's hidden cells (`constraint/params`) stay in
the HDF5 file, and an export of a sparse file holds nothing of any dense file.
"""
from __future__ import annotations

import json
from pathlib import Path

from ndiv_data.export import arrow
from ndiv_data.export.folder import atomic_folder
from ndiv_data.export.columns import COLUMNS
from ndiv_data.export.rows import Source, manifest, sources
from ndiv_data.io.atomic import write_text_atomic

ROWS_PER_FILE = 20_000  # ~150 MB of 64 x 64 PNG pairs: under the Hub's advice for a Parquet file
MANIFEST = "ndiv_export.json"


def features(src: Source):
    """The datasets.Features of one source file's rows."""
    from datasets import Features, Value

    info = src.info
    cols = {
        "row": Value("int64"),
        "state_index": Value("int32"),
        "state_id": Value("int64"),
        "state": arrow.vector("float32", info.state_dim),
        "state_image": arrow.image(),
        "action": arrow.vector("float32", info.action_dim),
        "next_state": arrow.vector("float32", info.state_dim),
        "next_image": arrow.image(),
        "component": Value("int16"),
    }
    return Features({name: cols[name] for name in src.columns()})


def shard_paths(folder: Path, src: Source, split: str, rows_per_file: int) -> list[Path]:
    count = arrow.num_files(len(src.splits[split]), rows_per_file)
    return [folder / src.name / f"{split}-{k:05d}-of-{count:05d}.parquet" for k in range(count)]


def relative_files(src: Source, rows_per_file: int) -> dict[str, list[str]]:
    """split -> its Parquet files, relative to the export folder (non-empty splits only)."""
    return {split: [str(p) for p in shard_paths(Path(""), src, split, rows_per_file)]
            for split, rows in src.splits.items() if len(rows)}


def write_source(folder: Path, src: Source, rows_per_file: int) -> dict[str, int]:
    """Write one source file's splits; return split -> its size in Arrow bytes (for the card)."""
    arrow_schema = arrow.schema(features(src), src.record() | {"attrs": src.attrs()})
    sizes = {}
    for split, rows in src.splits.items():
        if not len(rows):
            continue
        sizes[split] = 0
        with arrow.ParquetFiles(shard_paths(folder, src, split, rows_per_file), arrow_schema, rows_per_file) as out:
            for batch in src.batches(rows):
                sizes[split] += out.write({name: batch[name] for name in src.columns()})
    return sizes


def card_text(srcs: list[Source], rows_per_file: int, sizes: dict[str, dict[str, int]]) -> str:
    """README.md: the YAML header `datasets` reads (configs, features, splits) and what the columns are."""
    import yaml
    from datasets import DatasetInfo, SplitDict, SplitInfo
    from datasets.info import DatasetInfosDict
    from huggingface_hub import DatasetCardData

    data = DatasetCardData(license="mit", task_categories=["robotics"],
                           tags=["ndiv", "simulation", "manipulation", srcs[0].info.task])
    infos = DatasetInfosDict({
        s.name: DatasetInfo(features=features(s), config_name=s.name, splits=SplitDict(
            {split: SplitInfo(split, num_bytes=sizes[s.name][split], num_examples=len(rows))
             for split, rows in s.splits.items() if len(rows)}))
        for s in srcs})
    infos.to_dataset_card_data(data)
    default = "sparse" if any(s.name == "sparse" for s in srcs) else srcs[0].name
    data["configs"] = [{"config_name": s.name, **({"default": True} if s.name == default else {}),
                        "data_files": [{"split": split, "path": f"{s.name}/{split}-*.parquet"}
                                       for split in relative_files(s, rows_per_file)]} for s in srcs]
    first = srcs[0].info
    lines = ["---", yaml.safe_dump(data.to_dict(), sort_keys=False).strip(), "---", "",
             f"# ndiv {first.task}: simulated manipulation samples", "",
             "Exported by `ndiv-data export --to parquet` from ndiv HDF5 dataset files "
             "(format: specs/dataset.md of ndiv). Each row is one sample: a state, an action that is valid in it, "
             "and the simulated outcome.", "",
             "| config | source file | sha256 | splits |", "| --- | --- | --- | --- |"]
    for s in srcs:
        sizes = ", ".join(f"{k} {len(v)}" for k, v in s.splits.items())
        lines.append(f"| `{s.name}` | `{s.path.name}` ({s.info.kind}) | `{s.sha256}` | {sizes} |")
    lines += ["", "| column | meaning |", "| --- | --- |"]
    columns = [c for c in COLUMNS if any(c in s.columns() for s in srcs)]  # a sparse export names no dense column
    lines += [f"| `{name}` | {COLUMNS[name]} |" for name in columns]
    lines += ["", f"Actions: {', '.join(f'{n} ({u})' for n, u in zip(first.action_names, first.action_units))}, "
              f"in the box [{', '.join(map(str, first.action_low))}] to [{', '.join(map(str, first.action_high))}].",
              f"State layout: `{json.dumps(first.state_layout)}`.", "",
              "```python", "import datasets", "", "ds = datasets.load_dataset(\"PATH\")  # the sparse config: train, validation",
              "```", ""]
    return "\n".join(lines)


def export_parquet(path, out, rows_per_file: int = ROWS_PER_FILE) -> Path:
    """Export the dataset file `path` (or every file of the folder `path`) to the folder `out`; return it."""
    arrow.require()
    srcs = sources(path)
    with atomic_folder(out) as tmp:
        sizes = {src.name: write_source(tmp, src, rows_per_file) for src in srcs}
        write_text_atomic(tmp / "README.md", card_text(srcs, rows_per_file, sizes))
        files = {s.name: relative_files(s, rows_per_file) for s in srcs}
        write_text_atomic(tmp / MANIFEST, manifest("parquet", srcs, {"files": files}))
    return Path(out)
