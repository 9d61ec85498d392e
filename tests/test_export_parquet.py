"""`export --to parquet`: read back with Hugging Face datasets and pyarrow, every value against the HDF5 rows."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from ndiv_data import __version__
from ndiv_data.errors import DatasetError, NdivError
from ndiv_data.export import export
from ndiv_data.io.checksums import file_sha256
from tests.h5_rows import assert_rows_equal, h5_rows

datasets = pytest.importorskip("datasets", reason="the `loaders` test extra installs datasets")
pq = pytest.importorskip("pyarrow.parquet", reason="the `loaders` test extra installs pyarrow")


def numpy_columns(ds) -> dict:
    """Every column of a datasets.Dataset, images decoded by datasets itself (PIL) into arrays."""
    out = {}
    for name, feature in ds.features.items():
        values = ds[name]
        out[name] = [np.asarray(v) for v in values] if isinstance(feature, datasets.Image) else values
    return out


def test_load_dataset_reads_every_split_and_value(roller, tmp_path):
    out = export(roller, "parquet", tmp_path / "hf", rows_per_file=60)  # several shards per split
    sparse, dense = h5_rows(roller / "sparse.h5"), h5_rows(roller / "dense.h5")
    default = datasets.load_dataset(str(out), cache_dir=str(tmp_path / "cache"))  # the card's default config
    assert set(default) == {"train", "validation"}
    assert isinstance(default["train"].features["next_image"], datasets.Image)
    for split, rows in (("train", sparse["_splits"]["train"]), ("validation", sparse["_splits"]["val"])):
        assert len(default[split]) == len(rows)
        assert_rows_equal(numpy_columns(default[split]), sparse, rows, f"sparse {split}: ")
    test = datasets.load_dataset(str(out), "dense", split="test", cache_dir=str(tmp_path / "cache"))
    assert len(test) == 400 and "component" in test.features
    assert_rows_equal(numpy_columns(test), dense, np.arange(400), "dense: ")
    files = sorted(str(p) for p in (out / "sparse").glob("train-*.parquet"))
    assert [p.rsplit("/", 1)[1] for p in files] == [f"train-{k:05d}-of-00003.parquet" for k in range(3)]
    direct = datasets.load_dataset("parquet", data_files={"train": files}, split="train", cache_dir=str(tmp_path / "c2"))
    assert direct.features == default["train"].features and direct["row"] == default["train"]["row"]


def test_the_export_records_its_sources(roller, tmp_path):
    out = export(roller, "parquet", tmp_path / "hf")
    manifest = json.loads((out / "ndiv_export.json").read_text())
    assert manifest["format"] == "parquet" and manifest["ndiv_version"] == __version__
    assert {s["file"]: s["sha256"] for s in manifest["sources"]} == {
        "dense.h5": file_sha256(roller / "dense.h5"), "sparse.h5": file_sha256(roller / "sparse.h5")}
    meta = json.loads(pq.read_schema(out / "dense" / "test-00000-of-00001.parquet").metadata[b"ndiv"])
    assert meta["sha256"] == file_sha256(roller / "dense.h5") and meta["ndiv_version"] == __version__
    with h5py.File(roller / "dense.h5") as f:
        assert meta["attrs"]["action_names"] == json.loads(f.attrs["action_names"])
        assert meta["attrs"]["action_low"] == f.attrs["action_low"].tolist()
    card = (out / "README.md").read_text()
    assert file_sha256(roller / "sparse.h5") in card and "config_name: sparse" in card and "dtype: image" in card


def test_a_sparse_export_holds_nothing_of_the_dense_file(roller, tmp_path):
    out = export(roller / "sparse.h5", "parquet", tmp_path / "hf")
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "ndiv_export.json", "sparse"]
    for path in out.rglob("*"):
        if path.suffix == ".parquet":
            text = json.dumps(pq.read_schema(path).metadata[b"ndiv"].decode()) + str(pq.read_schema(path))
            assert "component" not in pq.read_schema(path).names
        elif path.is_file():
            text = path.read_text()
        else:
            continue
        assert "component" not in text and "constraint" not in text and "dense" not in text.replace("dense_", ""), path
    loaded = datasets.load_dataset(str(out), split="train", cache_dir=str(tmp_path / "cache"))
    assert "component" not in loaded.features


def test_a_failed_export_leaves_nothing_and_keeps_the_old_one(roller, tmp_path, monkeypatch):
    from ndiv_data.export import rows

    out = export(roller, "parquet", tmp_path / "hf")
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    calls = []

    def failing(image):
        calls.append(1)
        if len(calls) > 300:
            raise KeyboardInterrupt
        return real(image)

    real = rows.png
    monkeypatch.setattr(rows, "png", failing)
    with pytest.raises(KeyboardInterrupt):
        export(roller, "parquet", out)
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hf"]  # no temporary folder left beside it


def test_a_corrupt_file_is_refused_before_anything_is_written(roller, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(roller, bad)
    data = bytearray((bad / "dense.h5").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (bad / "dense.h5").write_bytes(bytes(data))
    with pytest.raises(DatasetError):
        export(bad, "parquet", tmp_path / "out")
    assert not (tmp_path / "out").exists()
    with pytest.raises(NdivError, match="unknown export format 'csv'"):
        export(roller, "csv")


def test_cli_export(roller, tmp_path):
    run = lambda *args: subprocess.run([sys.executable, "-m", "ndiv_cli.data", *args], capture_output=True, text=True)
    folder = tmp_path / "ds"
    shutil.copytree(roller, folder)
    done = run("export", str(folder), "--to", "parquet")
    assert done.returncode == 0 and (folder / "parquet" / "README.md").exists(), done.stderr
    for args, message in ((["--to", "csv"], "unknown export format 'csv'"), (["--to", "parquet", "--out", str(folder / "sparse.h5")],
                                                                            "exists and is not a folder")):
        done = run("export", str(folder), *args)
        assert done.returncode == 1 and message in done.stderr and "Traceback" not in done.stderr
        assert done.stderr.startswith("ndiv-data: error: ") and len(done.stderr.strip().splitlines()) == 1
    done = run("export", str(tmp_path / "missing"), "--to", "parquet")
    assert done.returncode == 1 and "no such file or folder" in done.stderr and "Traceback" not in done.stderr
