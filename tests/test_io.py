"""Dataset files: round trip, header checks, corruption, the atomic writer under interruption."""
from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

import ndiv_data
from ndiv_data.errors import DatasetError
from ndiv_data.io import writer
from ndiv_data.io.checksums import file_sha256
from ndiv_data.io.validate import validate


def copy_dataset(src_dir, dst_dir, kind="sparse"):
    dst_dir.mkdir(exist_ok=True)
    for suffix in (".h5", ".json"):
        shutil.copy(src_dir / f"{kind}{suffix}", dst_dir / f"{kind}{suffix}")
    return dst_dir / f"{kind}.h5"


def test_round_trip_and_typed_info(ball_dir):
    info = validate(ball_dir / "sparse.h5")
    assert (info.task, info.kind, info.seed, info.num_samples, info.num_states) == ("ball", "sparse", 3, 300, 1)
    assert info.action_names == ("impulse_x", "impulse_y") and info.action_units == ("N s", "N s")
    assert info.state_layout["dim"] == 2 and info.image_size == 32
    assert {"ndiv", "warp", "numpy", "h5py"} <= set(info.generator)
    with ndiv_data.open(ball_dir / "sparse.h5") as ds:
        action = ds.array("action")
        norm = ds.normalize_action(action)
        assert norm.min() >= -1 and norm.max() <= 1
        np.testing.assert_allclose(ds.denormalize_action(norm), action, atol=1e-7)
        assert ds["next_image"].chunks == (1, 32, 32, 3) and ds["next_image"].fletcher32
        assert ds["action"].compression == "gzip" and ds["action"].shuffle


def test_sidecar_describes_the_file(ball_dir):
    side = json.loads((ball_dir / "dense.json").read_text())
    assert side["sha256"] == file_sha256(ball_dir / "dense.h5")
    assert side["features"]["next_image"] == {"shape": [1000, 32, 32, 3], "dtype": "uint8", "units": "RGB pixels 0-255"}
    assert side["kind"] == "dense" and side["num_samples"] == 1000


def test_not_hdf5_and_foreign_hdf5(tmp_path):
    (tmp_path / "text.h5").write_text("hello")
    with pytest.raises(DatasetError, match="not an ndiv dataset \\(not an HDF5 file\\)"):
        validate(tmp_path / "text.h5")
    with h5py.File(tmp_path / "foreign.h5", "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(DatasetError, match="not an ndiv dataset"):
        ndiv_data.open(tmp_path / "foreign.h5")
    with pytest.raises(DatasetError, match="no such file"):
        ndiv_data.open(tmp_path / "missing.h5")


@pytest.mark.parametrize("version, message", [("2.0.0", "newer ndiv"), ("1.9.0", "newer ndiv"),
                                              ("0.9.0", "needs migration"), ("one", "unreadable")])
def test_version_checks(ball_dir, tmp_path, version, message):
    path = copy_dataset(ball_dir, tmp_path)
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = version
    with pytest.raises(DatasetError, match=message):
        ndiv_data.open(path)


def chunk_offset(path, name):
    with h5py.File(path, "r") as f:
        return f[name].id.get_chunk_info(0).byte_offset


@pytest.mark.parametrize("target", ["next_image", "action"])
def test_flipped_byte_in_array_data_is_corruption(ball_dir, tmp_path, target):
    path = copy_dataset(ball_dir, tmp_path)
    offset = chunk_offset(path, target) + 10
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x40
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="corrupt"):
        validate(path)


def test_flipped_byte_anywhere_is_reported_in_one_line(ball_dir, tmp_path):
    path = copy_dataset(ball_dir, tmp_path)
    original = path.read_bytes()
    rng = np.random.default_rng(0)
    for offset in rng.integers(0, len(original), size=12):
        data = bytearray(original)
        data[offset] ^= 0xFF
        path.write_bytes(bytes(data))
        with pytest.raises(DatasetError) as err:
            validate(path)
        assert "\n" not in str(err.value)


def test_truncated_file_is_corruption(ball_dir, tmp_path):
    path = copy_dataset(ball_dir, tmp_path, "dense")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="corrupt or truncated"):
        validate(path)


def test_sidecar_mismatch_and_absence(ball_dir, tmp_path):
    path = copy_dataset(ball_dir, tmp_path)
    with h5py.File(path, "r+") as f:
        f.attrs["seed"] = 4  # a valid file, but not the one the sidecar describes
    with pytest.raises(DatasetError, match="sha256 differs"):
        validate(path)
    (tmp_path / "sparse.json").unlink()
    with pytest.raises(DatasetError, match="sidecar sparse.json is missing"):
        validate(path)


def test_constraint_never_in_a_sparse_file(ball_dir, tmp_path):
    path = copy_dataset(ball_dir, tmp_path)
    with h5py.File(path, "r+") as f:
        f.create_group("constraint")
    with pytest.raises(DatasetError, match="must not carry the hidden constraint"):
        validate(path, check_sidecar=False)


@pytest.mark.parametrize("kind, value, ok", [("dense", "seen", True), ("dense", "somewhere", False),
                                             ("sparse", "held_out", False)])
def test_state_set_is_checked(ball_dir, tmp_path, kind, value, ok):
    path = copy_dataset(ball_dir, tmp_path, kind)
    with h5py.File(path, "r+") as f:
        f.attrs["state_set"] = value
    if ok:
        validate(path, check_sidecar=False)
    else:
        with pytest.raises(DatasetError, match="state_set"):
            validate(path, check_sidecar=False)


def small_arrays(ball_dir):
    with ndiv_data.open(ball_dir / "sparse.h5") as ds:
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in ds.file.attrs.items()}
        arrays = {}
        ds.file.visititems(lambda n, o: arrays.__setitem__(n, o[()]) if isinstance(o, h5py.Dataset) else None)
    return attrs, arrays


def test_interrupted_write_leaves_old_file_and_no_temporary(ball_dir, tmp_path, monkeypatch):
    attrs, arrays = small_arrays(ball_dir)
    target = tmp_path / "sparse.h5"
    writer.write_dataset(target, attrs, arrays)
    before = file_sha256(target)

    def interrupted(f, *args):
        f["action"] = np.zeros(3)
        raise KeyboardInterrupt

    monkeypatch.setattr(writer, "_fill_h5", interrupted)
    with pytest.raises(KeyboardInterrupt):
        writer.write_dataset(target, attrs, arrays)
    assert file_sha256(target) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sparse.h5", "sparse.json"]


def test_invalid_content_is_never_renamed_into_place(ball_dir, tmp_path):
    attrs, arrays = small_arrays(ball_dir)
    arrays["state_index"] = arrays["state_index"] + 5  # points outside the states table
    with pytest.raises(DatasetError, match="state_index"):
        writer.write_dataset(tmp_path / "sparse.h5", attrs, arrays)
    assert list(tmp_path.iterdir()) == []


KILLED_WRITER = """
import sys, numpy as np
from ndiv_data.io import writer
import tests.test_io as t
attrs, arrays = t.small_arrays(__import__('pathlib').Path(sys.argv[1]))
arrays['next_image'] = np.repeat(arrays['next_image'], 200, axis=0)  # long enough to be killed mid-write
n = len(arrays['next_image'])
for name in ('action', 'next_state', 'state_index'):
    arrays[name] = np.resize(arrays[name], (n,) + arrays[name].shape[1:])
arrays['splits/train'] = np.arange(n - 10); arrays['splits/val'] = np.arange(n - 10, n)
attrs['num_samples'] = n
writer.write_dataset(sys.argv[2], attrs, arrays)
"""


def test_killed_writer_leaves_nothing_at_the_final_path_and_can_rerun(ball_dir, tmp_path):
    target = tmp_path / "out" / "sparse.h5"
    proc = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(ball_dir), str(target)], cwd=str(_root()))
    deadline = time.time() + 60
    while time.time() < deadline and not list((tmp_path / "out").glob(".sparse.h5.tmp-*")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not target.exists()
    attrs, arrays = small_arrays(ball_dir)
    writer.write_dataset(target, attrs, arrays)  # the rerun removes the stale temporary
    validate(target)
    assert sorted(p.name for p in target.parent.iterdir()) == ["sparse.h5", "sparse.json"]


def _root():
    from pathlib import Path

    return Path(__file__).resolve().parents[1]
