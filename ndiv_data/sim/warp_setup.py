"""Quiet, once-only Warp start-up.

Warp prints banners and, on a machine without a GPU, a CUDA-driver warning from its native
library during init; neither belongs in user-facing output, so init runs with fd 2 silenced.
"""
from __future__ import annotations

import logging
import os

import warp as wp

from ndiv_data.errors import NdivError

_ready = False


def init_warp() -> None:
    global _ready
    if _ready:
        return
    wp.config.log_level = logging.ERROR
    wp.config.quiet = True
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    _ready = True


def warp_device(name: str) -> str:
    """Check that `name` ('cpu', 'cuda', 'cuda:0') exists and return it."""
    init_warp()
    try:
        return str(wp.get_device(name))
    except (RuntimeError, ValueError):
        raise NdivError(f"device {name!r} is not available here (Warp sees: {', '.join(str(d) for d in wp.get_devices())})") from None
