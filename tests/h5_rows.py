"""The rows of a dataset file as plain h5py reads them: what every export test compares against."""
from __future__ import annotations

import h5py
import numpy as np


def h5_rows(path) -> dict:
    """column -> array over every row of the file, each sample's state joined from the states table."""
    with h5py.File(path, "r") as f:
        sidx = f["state_index"][()]
        rows = {
            "row": np.arange(len(sidx)),
            "state_index": sidx,
            "state_id": f["states/id"][()][sidx],
            "state": f["states/state"][()][sidx],
            "state_image": f["states/image"][()][sidx],
            "action": f["action"][()],
            "next_state": f["next_state"][()],
            "next_image": f["next_image"][()],
        }
        if "constraint" in f:
            rows["component"] = f["constraint/component"][()]
        splits = {name: f[f"splits/{name}"][()] for name in ("train", "val")} if "splits" in f else None
    return rows | {"_splits": splits}


def assert_rows_equal(got: dict, want: dict, rows, err: str = "") -> None:
    """`got` (column -> values, one per exported row) equals the file's rows `rows`, exactly, column by column."""
    rows = np.asarray(rows)
    columns = set(want) - {"_splits"}
    assert set(got) == columns, f"{err}columns {sorted(got)} != {sorted(columns)}"  # none missing, none extra
    for name, value in got.items():
        expected = want[name][rows]
        value = np.stack([np.asarray(v) for v in value]) if len(value) else np.asarray(value)
        assert value.shape == expected.shape, f"{err}{name}: shape {value.shape} != {expected.shape}"
        np.testing.assert_array_equal(value.astype(expected.dtype), expected, err_msg=f"{err}{name}")
        if np.issubdtype(expected.dtype, np.floating):  # no value changed in a round trip through float64
            np.testing.assert_array_equal(value, expected.astype(value.dtype), err_msg=f"{err}{name}")
