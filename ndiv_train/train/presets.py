"""Presets: the measured settings of each task's rows, as config files that ship with the package.

`ndiv_train/presets/TASK/ROW.toml` is a complete `--config` file for one row of Table 1 (ROW is a
method, or an extra row such as `ndiv+codes`); each lists every field that shapes what is learned and
says why its tuned values are what they are, with the figure. A row without a file trains with the
TrainConfig defaults. The fields of how a run is carried out (RUN_FIELDS) are never in a preset.
"""
from __future__ import annotations

from pathlib import Path

PRESETS_DIR = Path(__file__).resolve().parent.parent / "presets"
# where and how a run goes, not what it learns: these come from the command line
RUN_FIELDS = ("seed", "device", "cpu_threads", "checkpoint_every", "keep_checkpoints", "log_every")


def preset_path(task: str, row: str) -> Path | None:
    """The preset file of a task's row, or None when that row trains with the defaults."""
    path = PRESETS_DIR / task / f"{row}.toml"
    return path if path.is_file() else None


def preset_names() -> list[str]:
    """Every shipped preset as TASK/ROW."""
    return sorted(f"{p.parent.name}/{p.stem}" for p in PRESETS_DIR.glob("*/*.toml"))
