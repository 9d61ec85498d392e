"""Shards and workers: sharded + merged files are byte-identical to one run; merge refuses incomplete sets."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from ndiv_data.errors import NdivError
from ndiv_data.generate import GenerateRequest, build_kind, generate, shard_bounds
from ndiv_data.io.checksums import file_sha256
from ndiv_data.io.shards import parse_shard, read_shard
from ndiv_data.merge import merge_shards

SMALL = dict(n=300, dense_n=600, states=3, test_states=2, seed=11, image_size=32)


def request(task, out, **extra):
    return GenerateRequest(task, out, **(SMALL | extra))


@pytest.fixture(scope="module")
def rope_runs(tmp_path_factory):
    """The rope request run once whole and once as 4 shards (the sparse file has 3 units: one shard is empty)."""
    root = tmp_path_factory.mktemp("rope_shards")
    whole = generate(request("rope", root / "whole"))
    for k in range(4):
        generate(request("rope", root / f"shard{k}", shard=(k, 4)))
    return root, whole


def test_merged_shards_are_byte_identical_to_one_run(rope_runs):
    root, whole = rope_runs
    merged = merge_shards([root / f"shard{k}" for k in (2, 0, 3, 1)], root / "merged")  # any order
    assert [p.name for p in merged] == ["sparse.h5", "dense.h5"]
    assert [file_sha256(p) for p in merged] == [file_sha256(p) for p in whole]
    for p, q in zip(merged, whole):
        assert p.with_suffix(".json").read_text() == q.with_suffix(".json").read_text()


def test_shards_partition_the_units(rope_runs):
    root, _ = rope_runs
    heads = [read_shard(root / f"shard{k}" / f"dense.shard-{k}-of-4.h5") for k in range(4)]
    assert [(h["unit_start"], h["unit_stop"]) for h in heads] == [shard_bounds(heads[0]["num_units"], k, 4)
                                                                  for k in range(4)]
    assert sum(len(h["rows"]["action"]) for h in heads) == 2 * 600
    sparse = [read_shard(root / f"shard{k}" / f"sparse.shard-{k}-of-4.h5") for k in range(4)]
    assert sorted(len(h["rows"]["action"]) for h in sparse) == [0, 100, 100, 100]  # 3 units over 4 shards


def test_merge_refuses_incomplete_or_mixed_sets(rope_runs, tmp_path):
    root, _ = rope_runs
    with pytest.raises(NdivError, match="missing shards 3"):
        merge_shards([root / f"shard{k}" for k in range(3)], tmp_path / "a")
    with pytest.raises(NdivError, match="given twice"):
        merge_shards([root / f"shard{k}" for k in (0, 1, 2, 3, 1)], tmp_path / "b")
    other = tmp_path / "other"
    generate(request("rope", other, shard=(3, 4), seed=12))
    with pytest.raises(NdivError, match="another request|more than one request"):
        merge_shards([root / "shard0", root / "shard1", root / "shard2", other], tmp_path / "c")
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(root / "shard0" / "sparse.shard-0-of-4.h5", lone)
    with pytest.raises(NdivError, match="no dense"):
        merge_shards([lone], tmp_path / "d")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(NdivError, match="no shard files"):
        merge_shards([empty], tmp_path / "e")
    assert not (tmp_path / "a" / "sparse.h5").exists()  # nothing written on failure


def test_corrupt_shard_is_reported(rope_runs, tmp_path):
    root, _ = rope_runs
    bad = tmp_path / "bad"
    shutil.copytree(root / "shard1", bad)
    target = bad / "dense.shard-1-of-4.h5"
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0xFF
    target.write_bytes(bytes(data))
    with pytest.raises(NdivError):
        merge_shards([root / "shard0", bad, root / "shard2", root / "shard3"], tmp_path / "m")


def test_parse_shard_and_its_checks(tmp_path):
    assert parse_shard("3/8") == (3, 8) and parse_shard(None) is None
    for text in ("3", "a/2", "1/2/3", "-1/2"):
        with pytest.raises(NdivError):
            parse_shard(text)
    for shard in ((2, 2), (0, 0)):
        with pytest.raises(NdivError):
            request("rope", tmp_path, shard=shard).check()


@pytest.mark.parametrize("task", ["rope", "roller"])
def test_worker_count_does_not_change_the_rows(task, tmp_path):
    one = build_kind(request(task, tmp_path, n=600), "sparse")[1]
    two = build_kind(request(task, tmp_path, n=600, workers=2), "sparse")[1]
    for name in one:
        np.testing.assert_array_equal(one[name], two[name], err_msg=name)


def test_cli_generate_shard_and_merge(tmp_path):
    from ndiv_cli.data import app
    from ndiv_cli.common import run

    args = ["generate", "roller", "--n", "100", "--dense-n", "300", "--states", "2", "--test-states", "1",
            "--image-size", "16", "--seed", "3"]
    for k in range(2):
        assert run(app, "ndiv-data", args + ["--out", str(tmp_path / f"s{k}"), "--shard", f"{k}/2"]) == 0
    merge = ["merge", str(tmp_path / "s0"), str(tmp_path / "s1"), "--out", str(tmp_path / "m")]
    assert run(app, "ndiv-data", merge) == 0
    assert run(app, "ndiv-data", args + ["--out", str(tmp_path / "one")]) == 0
    for kind in ("sparse", "dense"):
        assert file_sha256(tmp_path / "m" / f"{kind}.h5") == file_sha256(tmp_path / "one" / f"{kind}.h5")
    assert run(app, "ndiv-data", args + ["--out", str(tmp_path / "x"), "--shard", "2/2"]) == 1
