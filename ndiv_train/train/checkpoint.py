"""Checkpoints: runs/NAME/checkpoints/step_NNNNNNN.pt, written atomically, the last few kept.

A checkpoint holds everything an exact resume needs: the step, every network's and optimiser's
state, every rank's random generator state, the config and the data normalisation. It is loaded
with torch.load(weights_only=True): plain tensors, numbers, strings, lists and dicts only.
"""
from __future__ import annotations

import io
import re
from pathlib import Path

import torch

from ndiv_data.errors import NdivError
from ndiv_data.io.atomic import write_bytes_atomic

PATTERN = re.compile(r"step_(\d+)\.pt$")


def checkpoint_dir(run_dir: Path) -> Path:
    return Path(run_dir) / "checkpoints"


def list_checkpoints(run_dir: Path) -> list[Path]:
    """Checkpoint files of a run, oldest step first."""
    folder = checkpoint_dir(run_dir)
    found = [p for p in folder.glob("step_*.pt") if PATTERN.search(p.name)] if folder.is_dir() else []
    return sorted(found, key=lambda p: int(PATTERN.search(p.name).group(1)))


def latest_checkpoint(run_dir: Path) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


def save_checkpoint(run_dir: Path, step: int, payload: dict, keep: int) -> Path:
    folder = checkpoint_dir(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"step_{step:07d}.pt"
    buffer = io.BytesIO()  # serialised first: a full disk is then one error line, not a torch traceback
    torch.save(payload | {"step": step}, buffer)
    write_bytes_atomic(path, buffer.getvalue())  # a reader (or a crash) never sees half a checkpoint
    for old in list_checkpoints(run_dir)[:-keep]:
        old.unlink(missing_ok=True)
    return path


def load_checkpoint(path: Path, device: str = "cpu") -> dict:
    try:
        return torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # any unpickling/zip failure means the same thing to a user
        raise NdivError(f"cannot read checkpoint {path} ({type(exc).__name__}: {str(exc).splitlines()[0][:120]})") from None


def state_of(nets, opts) -> dict:
    return {"models": {k: v.state_dict() for k, v in nets.items()},
            "optimizers": {k: v.state_dict() for k, v in opts.items()}}


def restore(payload: dict, nets, opts=None) -> None:
    for name, net in nets.items():
        net.load_state_dict(payload["models"][name])
    for name, opt in (opts or {}).items():
        opt.load_state_dict(payload["optimizers"][name])
