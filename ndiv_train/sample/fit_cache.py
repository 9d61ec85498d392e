"""The chains fitted to images (`f_current = "fitted"`), kept on disk so that other processes reuse them.

A rope fitted to its image takes ~11 s a state (sample/chain_fit.py, then chain_refine.py). The fit
is a function of the image, of F's read-out of it (where the fit starts), of the training file's
calibration and of the fitting code, and nothing else. So the evaluations of the three runs that share
one F (`f_from`: the reproduction's rope cVAE and cGAN take their seed's ndiv F) and an evaluation run
twice fit each image once. An entry is named by the SHA-1 of that key and of the source of chain_fit.py
and chain_refine.py, so a change to the fitting code starts afresh. Entries are small .npy files under
`$NDIV_CACHE/chain_fits` (default `~/.cache/ndiv`); `NDIV_CACHE=none` turns the cache off. A cache that
cannot be read or written is skipped: it never stops an evaluation.
"""
from __future__ import annotations

import functools
import hashlib
import io
import os
from pathlib import Path

import numpy as np

from ndiv_data.errors import NdivError
from ndiv_data.io.atomic import write_bytes_atomic


def folder() -> Path | None:
    """Where the fits are kept, or None when the cache is off."""
    value = os.environ.get("NDIV_CACHE", "")
    if value.lower() == "none":
        return None
    return (Path(value) if value else Path.home() / ".cache" / "ndiv") / "chain_fits"


@functools.cache
def _code() -> str:
    from ndiv_train.sample import chain_fit, chain_refine

    return hashlib.sha1(b"".join(Path(m.__file__).read_bytes() for m in (chain_fit, chain_refine))).hexdigest()


def _path(key: tuple) -> Path | None:
    where = folder()
    return None if where is None else where / f"{hashlib.sha1((repr(key) + _code()).encode()).hexdigest()}.npy"


def load(key: tuple) -> np.ndarray | None:
    path = _path(key)
    if path is None or not path.is_file():
        return None
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError):  # a damaged entry is fitted again (and rewritten)
        return None


def save(key: tuple, chain: np.ndarray) -> None:
    path = _path(key)
    if path is None:
        return
    buffer = io.BytesIO()
    np.save(buffer, np.asarray(chain), allow_pickle=False)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(path, buffer.getvalue())  # a reader never sees half an entry
    except (OSError, NdivError):  # a read-only or full cache: the fit is simply not kept
        pass
