"""Batches of rows as Arrow tables with Hugging Face features, streamed into a sequence of Parquet files.

Both exports write Parquet this way: `datasets.Features` fix the Arrow schema (images as
`datasets.Image`, a struct of PNG bytes and a null path; vectors as fixed-size lists) and its
`huggingface` schema metadata, so `datasets` reads the columns back with those features. `ParquetFiles`
fills files one after the other, each through io/atomic.py's atomic_write, a batch (one row group) at
a time: memory holds one batch, whatever the number of rows.
"""
from __future__ import annotations

import json
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from ndiv_data.errors import NdivError
from ndiv_data.io.atomic import atomic_write


def require():
    """pyarrow and datasets, or one NdivError line saying how to install them."""
    try:
        import datasets  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError as exc:
        raise NdivError(f"export needs pyarrow and Hugging Face datasets ({exc.name} is missing): "
                        "pip install 'ndiv[loaders]'") from None


def vector(dtype: str, length: int):
    from datasets import List, Value

    return List(Value(dtype), length=length)


def image():
    from datasets import Image

    return Image()


def schema(features, metadata: dict):
    """The Arrow schema of `features` (datasets.Features), with `metadata` (JSON) under the key `ndiv`."""
    arrow = features.arrow_schema
    return arrow.with_metadata({**(arrow.metadata or {}), b"ndiv": json.dumps(metadata, sort_keys=True).encode()})


def column(values, arrow_type):
    """One Arrow column of a batch: NumPy rows of a vector, a list of PNG bytes for an image, or scalars."""
    import pyarrow as pa

    if pa.types.is_struct(arrow_type):  # datasets.Image: {bytes, path}
        return pa.StructArray.from_arrays([pa.array(values, pa.binary()), pa.nulls(len(values), pa.string())],
                                          fields=list(arrow_type))
    if pa.types.is_list(arrow_type):  # variable length: a list of Python lists
        return pa.array(list(values), arrow_type)
    if pa.types.is_fixed_size_list(arrow_type):
        flat = np.ascontiguousarray(values).reshape(-1)
        return pa.FixedSizeListArray.from_arrays(pa.array(flat, arrow_type.value_type), arrow_type.list_size)
    return pa.array(np.asarray(values), arrow_type)


def table(batch: dict, arrow_schema):
    """A pyarrow.Table of `batch` (column name -> values) in the order and types of `arrow_schema`."""
    import pyarrow as pa

    return pa.Table.from_arrays([column(batch[f.name], f.type) for f in arrow_schema], schema=arrow_schema)


class ParquetFiles:
    """Rows streamed into `paths` in order, `rows_per_file` to each (the last takes the rest)."""

    def __init__(self, paths: list[Path], arrow_schema, rows_per_file: int):
        self.paths, self.schema, self.rows_per_file = [Path(p) for p in paths], arrow_schema, rows_per_file
        self.index, self.in_file, self.writer = -1, 0, None
        self.stack = ExitStack()

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is None:
            self._close_file()
            if self.index != len(self.paths) - 1:
                raise NdivError(f"wrote {self.index + 1} of {len(self.paths)} Parquet files: the row count changed")
        elif self.writer is not None:
            self.writer.close()
        self.stack.__exit__(kind, exc, tb)  # on an exception the temporary files go, nothing is renamed

    def _close_file(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
            self.file_stack.close()  # fsync and rename into place

    def _next_file(self) -> None:
        import pyarrow.parquet as pq

        self._close_file()
        self.index += 1
        if self.index >= len(self.paths):
            raise NdivError(f"more rows than the {len(self.paths)} Parquet files planned for them")
        self.paths[self.index].parent.mkdir(parents=True, exist_ok=True)
        self.file_stack = self.stack.enter_context(ExitStack())
        tmp = self.file_stack.enter_context(atomic_write(self.paths[self.index]))
        self.writer = pq.ParquetWriter(tmp, self.schema, compression="zstd")
        self.in_file = 0

    def write(self, batch: dict) -> int:
        """Append a batch; return its size in Arrow bytes. `self.pieces` gets (file index, rows) of each
        piece it went into, in order."""
        whole = table(batch, self.schema)
        self.pieces = pieces = []
        start = 0
        while start < whole.num_rows:
            if self.writer is None or self.in_file == self.rows_per_file:
                self._next_file()
            take = min(self.rows_per_file - self.in_file, whole.num_rows - start)
            self.writer.write_table(whole.slice(start, take))
            pieces.append((self.index, take))
            self.in_file += take
            start += take
        return whole.nbytes


def num_files(rows: int, rows_per_file: int) -> int:
    return max(1, -(-rows // rows_per_file))
