"""Croissant cards: content, sha256 per file, the validate check, and the reference validator."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from ndiv_data.errors import DatasetError
from ndiv_data.io.card import CARD_NAME, HDF5_MIME, build_card, verify_card, write_card
from ndiv_data.io.checksums import file_sha256


@pytest.fixture()
def folder(ball_dir, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(ball_dir, out)
    (out / CARD_NAME).unlink(missing_ok=True)
    return out


def test_card_lists_every_file_with_its_sha256(folder):
    card_file = write_card(folder)
    assert card_file == folder / CARD_NAME
    card = json.loads(card_file.read_text())
    assert card["conformsTo"] == "http://mlcommons.org/croissant/1.1" and card["@type"] == "sc:Dataset"
    objects = {o["contentUrl"]: o for o in card["distribution"]}
    assert set(objects) == {"sparse.h5", "sparse.json", "dense.h5", "dense.json"}
    for name, obj in objects.items():
        assert obj["@type"] == "cr:FileObject"
        assert obj["sha256"] == file_sha256(folder / name)
        assert obj["encodingFormat"] == (HDF5_MIME if name.endswith(".h5") else "application/json")
    assert card["recordSet"] == [] and "no" in card["description"] and "HDF5" in card["description"]
    names = {v["name"] for v in card["variableMeasured"]}
    assert {"sparse.h5:next_image", "dense.h5:constraint/component"} <= names
    assert write_card(folder / "sparse.h5") == card_file  # a file names its folder's card


def test_card_ignores_a_file_still_being_written_and_shards(folder):
    """The writer's temporary file (hidden, renamed into place when verified) is never described, nor a
    shard left beside the files merged from it (`merge DIR --out DIR`): the card and the exports see the same files."""
    from ndiv_data.export.rows import sources

    (folder / ".sparse.h5.tmp-123").write_bytes((folder / "sparse.h5").read_bytes()[:1000])
    (folder / "sparse.shard-0-of-2.h5").write_bytes((folder / "sparse.h5").read_bytes())  # shards have no sidecar
    card = build_card(folder)
    assert {o["contentUrl"] for o in card["distribution"]} == {"sparse.h5", "sparse.json", "dense.h5", "dense.json"}
    assert [s.path.name for s in sources(folder)] == ["dense.h5", "sparse.h5"]


def test_validate_checks_the_card(folder):
    assert verify_card(folder / "sparse.h5") is False  # no card yet: nothing to check
    write_card(folder)
    assert verify_card(folder / "sparse.h5") is True
    card = json.loads((folder / CARD_NAME).read_text())
    card["distribution"][0]["sha256"] = "0" * 64
    (folder / CARD_NAME).write_text(json.dumps(card))
    changed = card["distribution"][0]["contentUrl"]
    with pytest.raises(DatasetError, match="sha256 differs from croissant.json"):
        verify_card(folder / changed)
    card["distribution"] = [o for o in card["distribution"] if o["contentUrl"] != "dense.h5"]
    (folder / CARD_NAME).write_text(json.dumps(card))
    with pytest.raises(DatasetError, match="does not list dense.h5"):
        verify_card(folder / "dense.h5")
    (folder / CARD_NAME).write_text("[1, 2")
    with pytest.raises(DatasetError, match="not a valid Croissant card"):
        verify_card(folder / "dense.h5")


def test_card_refuses_a_bad_file(folder):
    with open(folder / "dense.h5", "r+b") as handle:
        handle.truncate(folder.joinpath("dense.h5").stat().st_size // 2)
    with pytest.raises(DatasetError):
        build_card(folder)
    (folder / "empty").mkdir()
    with pytest.raises(DatasetError, match="no .h5"):
        build_card(folder / "empty")


def test_cli_card_and_validate(folder):
    run = lambda *args: subprocess.run([sys.executable, "-m", "ndiv_cli.data", *args], capture_output=True, text=True)
    done = run("card", str(folder))
    assert done.returncode == 0, done.stderr
    assert "croissant.json" in done.stdout + done.stderr  # the CLI's console writes to stderr
    done = run("validate", str(folder / "sparse.h5"))
    assert done.returncode == 0 and "and the card" in done.stdout, done.stdout + done.stderr
    shutil.copy(folder / "dense.h5", folder / "sparse.h5")
    shutil.copy(folder / "dense.json", folder / "sparse.json")  # sidecar agrees, the card does not
    done = run("validate", str(folder / "sparse.h5"))
    assert done.returncode == 1 and "croissant.json" in done.stderr and "Traceback" not in done.stderr
    done = run("card", str(folder / "missing"))
    assert done.returncode != 0 and "Traceback" not in done.stderr


def test_reference_validator_accepts_the_card(folder):
    mlc = pytest.importorskip("mlcroissant", reason="the `loaders` test extra installs mlcroissant")
    write_card(folder)
    metadata = mlc.Dataset(str(folder / CARD_NAME)).metadata
    assert sorted(d.name for d in metadata.distribution) == ["dense.h5", "dense.json", "sparse.h5", "sparse.json"]
    assert not metadata.ctx.issues.errors


def card_with_records(folder):
    """`ndiv-data card FOLDER`: the Parquet export brought up to date, then the card with RecordSets over it."""
    pytest.importorskip("pyarrow", reason="the `loaders` test extra installs pyarrow")
    from ndiv_data.export.croissant import write_card as write

    return write(folder)


def records(card_file, name: str) -> dict:
    """Every record of a RecordSet, as mlcroissant yields them, gathered into columns (images as arrays)."""
    import numpy as np

    mlc = pytest.importorskip("mlcroissant", reason="the `loaders` test extra installs mlcroissant")
    columns: dict[str, list] = {}
    for record in mlc.Dataset(jsonld=str(card_file)).records(record_set=name):
        for key, value in record.items():
            field = key.split("/", 1)[1]
            columns.setdefault(field, []).append(np.asarray(value) if hasattr(value, "getpixel") else value)
    return columns


def test_the_card_loads_the_rows_with_mlcroissant(folder):
    """RecordSets over the Parquet export: mlcroissant's records are the HDF5 rows, value for value."""
    import numpy as np

    from tests.h5_rows import assert_rows_equal, h5_rows

    pytest.importorskip("pyarrow", reason="the `loaders` test extra installs pyarrow")
    card_file = card_with_records(folder)
    card = json.loads(card_file.read_text())
    assert [r["name"] for r in card["recordSet"]] == ["dense", "sparse"]
    objects = {o["contentUrl"]: o for o in card["distribution"] if o["@type"] == "cr:FileObject"}
    for name in ("sparse.h5", "dense.h5", "parquet/ndiv_export.json"):
        assert objects[name]["sha256"] == file_sha256(folder / name)
    assert {o["includes"] for o in card["distribution"] if o["@type"] == "cr:FileSet"} == {
        "parquet/sparse/*.parquet", "parquet/dense/*.parquet"}
    for name in ("sparse", "dense"):
        want = h5_rows(folder / f"{name}.h5")
        got = records(card_file, name)
        split = [s.decode() if isinstance(s, bytes) else s for s in got.pop("split")]
        order = np.argsort(got["row"], kind="stable")
        got = {k: [v[i] for i in order] for k, v in got.items()}
        split = np.asarray(split)[order]
        assert_rows_equal(got, want, np.arange(len(order)), f"{name}: ")
        if name == "sparse":
            assert sorted(np.flatnonzero(split == "validation")) == sorted(want["_splits"]["val"])
            assert set(split) == {"train", "validation"}
        else:
            assert set(split) == {"test"} and "component" in got


def test_the_card_with_recordsets_passes_the_reference_validator(folder):
    mlc = pytest.importorskip("mlcroissant", reason="the `loaders` test extra installs mlcroissant")
    pytest.importorskip("pyarrow", reason="the `loaders` test extra installs pyarrow")
    card_with_records(folder)
    done = subprocess.run([sys.executable, "-m", "mlcroissant.scripts.validate", "--jsonld", str(folder / CARD_NAME)],
                          capture_output=True, text=True)
    assert done.returncode == 0 and "error" not in done.stdout.lower(), done.stdout + done.stderr
    assert not mlc.Dataset(str(folder / CARD_NAME)).metadata.ctx.issues.errors


def test_a_stale_export_is_refused_then_refreshed(folder):
    pytest.importorskip("pyarrow", reason="the `loaders` test extra installs pyarrow")
    from ndiv_data.export import export

    export(folder / "sparse.h5", "parquet", folder / "parquet")  # only the sparse file: dense.h5 is missing from it
    from ndiv_data.export.croissant import parquet_parts

    with pytest.raises(DatasetError, match="does not hold the current dense.h5"):
        build_card(folder, describe=parquet_parts)
    assert build_card(folder)["recordSet"] == []  # the HDF5 card alone knows nothing of the export
    card = json.loads(card_with_records(folder).read_text())
    assert [r["name"] for r in card["recordSet"]] == ["dense", "sparse"]
