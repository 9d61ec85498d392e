"""Presets: the measured settings of each task's rows, as config files that ship with the package.

`ndiv_train/presets/TASK/ROW.toml` is a complete `--config` file for one row of Table 1 (ROW is a
method, or an extra row such as `ndiv+codes`); each lists every field that shapes what is learned and
says why its tuned values are what they are, with the figure. A row without a file trains with the
TrainConfig defaults. The fields of how a run is carried out (RUN_FIELDS) are never in a preset.
"""
from __future__ import annotations

from pathlib import Path

from ndiv_data.errors import NdivError

PRESETS_DIR = Path(__file__).resolve().parent.parent / "presets"
# where and how a run goes, not what it learns: these come from the command line (and `preset` records the file)
RUN_FIELDS = ("seed", "device", "cpu_threads", "f_thread", "checkpoint_every", "keep_checkpoints", "log_every", "preset",
              "f_from")
NONE = "none"  # --preset none: the TrainConfig defaults


def preset_path(task: str, row: str) -> Path | None:
    """The preset file of a task's row, or None when that row trains with the defaults."""
    path = PRESETS_DIR / task / f"{row}.toml"
    return path if path.is_file() else None


def preset_names() -> list[str]:
    """Every shipped preset as TASK/ROW."""
    return sorted(f"{p.parent.name}/{p.stem}" for p in PRESETS_DIR.glob("*/*.toml"))


def choose_preset(task: str, row: str, choice: str | None) -> tuple[str, Path | None]:
    """(name, file) of the preset a new run of `row` on `task` starts from: `choice` None picks the
    task's file for the row (none when there is none), "none" the defaults, "ROW" or "TASK/ROW" a file."""
    if choice is None:
        path = preset_path(task, row)
        return (f"{task}/{row}", path) if path else (NONE, None)
    if choice == NONE:
        return NONE, None
    name = choice if "/" in choice else f"{task}/{choice}"
    path = preset_path(*name.split("/", 1)) if name.count("/") == 1 else None
    if path is None:
        raise NdivError(f"no preset {name!r} (shipped: {', '.join(preset_names())}; or --preset none)")
    return name, path
