"""HDF5 files go to disk through io/h5disk.py's driver: the bytes HDF5 writes itself, and a failed write at any
point is one error line that leaves nothing behind (HDF5 never sees it fail)."""
from __future__ import annotations

import subprocess
import sys

import h5py
import numpy as np
import pytest

from ndiv_data.generate import GenerateRequest, build_kind
from ndiv_data.io import h5disk, h5write, schema
from ndiv_data.io.checksums import file_sha256
from ndiv_data.io.writer import write_dataset
from tests.faults import env, file_size_limit, leftovers


def fill(f: h5py.File) -> None:
    """Every kind of object ndiv writes: string and JSON attributes, chunked, contiguous and empty arrays, groups."""
    rng = np.random.default_rng(0)
    f.attrs["schema"] = "ndiv.dataset"
    f.attrs["sim_params"] = '{"cells": [1, 2, 3]}' * 40
    f.attrs["seed"] = 3
    images = (rng.random((700, 16, 16, 3)) * 40).astype(np.uint8)
    for name, value in (("action", rng.random((3000, 3), np.float32)), ("next_image", images),
                        ("state_index", rng.integers(0, 5, 3000).astype(np.int32)), ("empty", np.zeros((0, 2)))):
        dset = f.create_dataset(name, data=value, **schema.storage_options(name, value.shape))
        dset.attrs[schema.CHECKSUM_ATTR] = "0" * 64
    f["states/id"] = np.arange(5)
    f.require_group("constraint").attrs["family"] = "box"
    f["constraint/params/low"] = rng.random((5, 2))


def test_the_driver_writes_the_bytes_hdf5_writes(tmp_path):
    assert h5disk.available(), h5disk._driver.get("error")
    h5write.write_h5(tmp_path / "driver.h5", fill)
    with h5py.File(tmp_path / "sec2.h5", "w") as f:  # HDF5's own POSIX driver
        fill(f)
    assert (tmp_path / "driver.h5").read_bytes() == (tmp_path / "sec2.h5").read_bytes() == h5write.h5_image(fill)
    assert leftovers(tmp_path) == []


def test_without_the_driver_the_file_is_built_in_memory_with_the_same_bytes(tmp_path, monkeypatch):
    req = GenerateRequest("ball", tmp_path / "x", n=60, dense_n=100, image_size=16)
    parts = build_kind(req, "dense")
    write_dataset(tmp_path / "driver" / "dense.h5", *parts)
    monkeypatch.setattr(h5disk, "available", lambda: False)
    write_dataset(tmp_path / "memory" / "dense.h5", *parts)
    assert file_sha256(tmp_path / "driver" / "dense.h5") == file_sha256(tmp_path / "memory" / "dense.h5")


FULL = """
import sys
from pathlib import Path
from ndiv_data.errors import NdivError
from ndiv_data.io.h5write import write_h5
from tests.test_h5write import fill
try:
    write_h5(Path(sys.argv[1]), fill)
except NdivError as exc:
    print(exc)
    sys.exit(1)
"""


@pytest.fixture(scope="module")
def full_size(tmp_path_factory):
    path = tmp_path_factory.mktemp("size") / "whole.h5"
    h5write.write_h5(path, fill)
    return path.stat().st_size


@pytest.mark.parametrize("at", [0.0, 0.01, 0.5, 0.99, "last"])  # the superblock, the rows, the metadata flushed at close
def test_a_write_that_fails_anywhere_is_one_line_and_leaves_the_old_file(tmp_path, full_size, at):
    limit = full_size - 1 if at == "last" else max(1, int(full_size * at))
    (tmp_path / "s.h5").write_bytes(b"before")
    done = subprocess.run([sys.executable, "-c", FULL, str(tmp_path / "s.h5")], capture_output=True, text=True,
                          env=env(), timeout=120, preexec_fn=file_size_limit(limit))
    assert done.returncode == 1, done.stderr
    assert done.stdout.strip().endswith("File too large (free some space; files from before are unchanged)"), done.stdout
    assert done.stderr == ""  # no 'Exception ignored', no HDF5 error stack, no crash
    assert (tmp_path / "s.h5").read_bytes() == b"before" and leftovers(tmp_path) == []
