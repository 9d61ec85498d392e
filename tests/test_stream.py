"""Streamed writes: slab copies give the bytes of whole-array writes, spools leave nothing behind, chunks stay small."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from ndiv_data.generate import GenerateRequest, build_kind, generate
from ndiv_data.io import schema
from ndiv_data.io.checksums import array_sha256, file_sha256
from ndiv_data.io.stream import Rows, Segment, Spool, dataset_sha256, write_array
from ndiv_data.io.writer import write_dataset
from ndiv_data.rejection import MAX_UNITS_PER_CHUNK, chunk_units, plan_units


def arrays(n: int) -> dict:
    rng = np.random.default_rng(0)
    return {"action": rng.random((n, 3)).astype(np.float32), "next_image": (rng.random((n, 8, 8, 3)) * 5).astype(np.uint8),
            "state_index": rng.integers(0, 4, n).astype(np.int32), "states/id": np.arange(4)}


def segmented(tmp_path, values: dict, cuts=(0, 700, 701, 2500, 3000)) -> dict:
    """Each row array as Rows over several files (as merge reads shards): pieces [cuts[k], cuts[k+1])."""
    bounds = list(zip(cuts[:-1], cuts[1:]))
    for k, (a, b) in enumerate(bounds):
        with h5py.File(tmp_path / f"part{k}.h5", "w") as f:
            for name in ("action", "next_image", "state_index"):
                f[name] = values[name][a:b]
    return {name: Rows([Segment(tmp_path / f"part{k}.h5", name, 0, b - a) for k, (a, b) in enumerate(bounds)],
                       values[name].shape[1:], values[name].dtype)
            for name in ("action", "next_image", "state_index")}


def write(path, values: dict) -> None:
    with h5py.File(path, "w") as f:
        for name in sorted(values):
            dset, digest = write_array(f, name, values[name])
            dset.attrs[schema.CHECKSUM_ATTR] = digest


def test_slab_copies_write_the_bytes_of_whole_arrays(tmp_path):
    values = arrays(3000)
    rows = segmented(tmp_path, values)
    assert [len(s) for s in rows["action"].slabs(1024)] == [1024, 1024, 952]
    np.testing.assert_array_equal(rows["next_image"].read(), values["next_image"])
    write(tmp_path / "whole.h5", values)
    write(tmp_path / "slabs.h5", values | rows)
    assert file_sha256(tmp_path / "whole.h5") == file_sha256(tmp_path / "slabs.h5")
    with h5py.File(tmp_path / "slabs.h5") as f:
        for name, value in values.items():
            assert f[name].attrs[schema.CHECKSUM_ATTR] == array_sha256(value) == dataset_sha256(f[name])


def test_generate_streams_the_bytes_an_in_memory_write_gives(tmp_path):
    req = GenerateRequest("rope", tmp_path / "gen", n=900, dense_n=300, states=3, test_states=2, seed=4, image_size=16)
    written = generate(req)
    for path in written:
        reference = write_dataset(tmp_path / "mem" / path.name, *build_kind(req, path.stem))  # every row in RAM
        assert file_sha256(path) == file_sha256(reference), path.name
    assert sorted(p.name for p in (tmp_path / "gen").iterdir()) == ["dense.h5", "dense.json", "sparse.h5", "sparse.json"]


def test_a_spool_left_by_a_killed_run_is_removed(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    (out / ".sparse.h5.rows-99999").write_bytes(b"left over")
    generate(GenerateRequest("ball", out, n=100, dense=False, image_size=16))
    assert sorted(p.name for p in out.iterdir()) == ["sparse.h5", "sparse.json"]


def test_a_spool_fills_in_order_and_refuses_a_short_read(tmp_path):
    spool = Spool(tmp_path / ".x.rows-1", 10, {"a": ((2,), np.float32)})
    spool.append({"a": np.ones((4, 2), np.float32)})
    with pytest.raises(RuntimeError, match="4 of 10"):
        spool.rows()
    spool.append({"a": np.zeros((6, 2), np.float32)})
    np.testing.assert_array_equal(spool.rows()["a"].read()[:, 0], [1] * 4 + [0] * 6)
    spool.close()
    assert not (tmp_path / ".x.rows-1").exists()


def test_chunks_of_work_stay_small_whatever_the_file_size():
    units = plan_units([40_000] * 10, list(range(10)))
    for workers in (1, 2, 16):
        chunks = chunk_units(units, workers)
        assert max(len(c) for c in chunks) <= MAX_UNITS_PER_CHUNK and sum(map(len, chunks)) == len(units)
        assert [u for c in chunks for u in c] == units
