"""A readable, line-by-line summary of a dataset file (`ndiv-data info`)."""
from __future__ import annotations

import os

import h5py
import numpy as np

from ndiv_data.io.reader import NdivDataset
from ndiv_data.io.verify import verify


def summary_lines(path) -> list[str]:
    """The summary of a file that `validate` accepts (a corrupt file is one DatasetError line)."""
    verify(path)
    with NdivDataset(path) as ds:
        info = ds.info
        lines = [
            f"file        {info.path} ({os.path.getsize(info.path) / 1e6:.1f} MB)",
            f"schema      ndiv.dataset {info.schema_version}",
            f"task        {info.task}    kind {info.kind}    seed {info.seed}",
            f"rows        {info.num_samples} samples over {info.acting_states} states"
            + (f" (+ {info.image_states} image-only)" if info.image_states else "") + f"    images {info.image_size}x{info.image_size} RGB",
            "actions     " + ", ".join(
                f"{n} [{lo:g}, {hi:g}] {u}" for n, u, lo, hi in
                zip(info.action_names, info.action_units, info.action_low, info.action_high)),
            "state       " + ", ".join(
                f"{f['name']} [{f['start']}:{f['stop']}] {f['units']}" for f in info.state_layout["fields"]),
        ]
        if info.kind == "sparse":
            lines.append(f"splits      train {len(ds['splits/train'])}, val {len(ds['splits/val'])}")
        if info.has_constraint:
            group = ds.file["constraint"]
            counts = np.asarray(group.attrs["num_components"])
            lines.append(f"constraint  present: family {group.attrs['family']}, components per state "
                         f"{counts.min()}-{counts.max()}")
        else:
            lines.append("constraint  absent (sparse files never carry the hidden constraint)")
        lines.append("arrays")
        ds.file.visititems(lambda name, obj: lines.append(
            f"  {name:28s} {str(obj.shape):22s} {obj.dtype}") if isinstance(obj, h5py.Dataset) else None)
        lines.append("generator   " + ", ".join(f"{k} {v}" for k, v in sorted(info.generator.items())))
    return lines
