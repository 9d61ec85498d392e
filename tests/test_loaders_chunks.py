"""Direct chunk decoding: equal to h5py's reads for the layouts it accepts, h5py for all others."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from ndiv_data.loaders.chunks import direct_reader

IMAGES = np.random.default_rng(0).integers(0, 256, (6, 8, 8, 3), dtype=np.uint8)
IMAGES[:, :4] = 7  # compressible, like rendered scenes


@pytest.mark.parametrize("opts, direct", [
    ({"chunks": (1, 8, 8, 3), "compression": "gzip", "shuffle": True, "fletcher32": True}, True),
    ({"chunks": (1, 8, 8, 3), "compression": "gzip", "compression_opts": 9}, True),
    ({"chunks": (1, 8, 8, 3), "compression": "gzip", "fletcher32": True}, True),
    ({"chunks": (2, 8, 8, 3), "compression": "gzip"}, False),  # two images per chunk
    ({"chunks": (1, 8, 8, 3), "compression": "lzf"}, False),
    ({"chunks": (1, 8, 8, 3)}, False),  # no compression
    ({"chunks": (1, 8, 8, 3), "compression": "gzip", "scaleoffset": 0}, False),
])
def test_direct_reads_equal_h5py_or_decline(tmp_path, opts, direct):
    with h5py.File(tmp_path / "x.h5", "w") as f:
        f.create_dataset("img", data=IMAGES, **opts)
    with h5py.File(tmp_path / "x.h5", "r") as f:
        read = direct_reader(f["img"])
        assert (read is not None) == direct
        if read is not None:
            for row in range(len(IMAGES)):
                np.testing.assert_array_equal(read(row), IMAGES[row])


def test_float_images_decline(tmp_path):
    with h5py.File(tmp_path / "x.h5", "w") as f:
        f.create_dataset("img", data=IMAGES.astype(np.float32), chunks=(1, 8, 8, 3), compression="gzip")
        assert direct_reader(f["img"]) is None


def test_our_files_take_the_direct_path_and_read_the_same(ball_dir):
    with h5py.File(ball_dir / "dense.h5", "r") as f:
        dset = f["next_image"]
        read = direct_reader(dset)
        assert read is not None
        rows = np.random.default_rng(1).choice(len(dset), 50, replace=False)
        for row in rows:
            np.testing.assert_array_equal(read(int(row)), dset[int(row)])
