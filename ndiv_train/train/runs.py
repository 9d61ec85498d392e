"""Where a run's data comes from and where it goes: default folders, new runs, resumed runs.

A run folder holds config.json (the full TrainConfig), run.json (data file, task, versions),
metrics.csv and checkpoints/. A new run never overwrites an existing one; --resume continues it.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from ndiv_data.errors import NdivError
from ndiv_data.io.reader import DatasetInfo
from ndiv_data.io.atomic import write_text_atomic
from ndiv_train.train.checkpoint import latest_checkpoint
from ndiv_train.train.config import TrainConfig, apply_overrides, config_from_dict, load_config_file, save_config
from ndiv_train.train.data import find_default_data, open_training_file
from ndiv_train.train.presets import NONE, PRESETS_DIR, choose_preset, preset_path

DEFAULT_RUNS_ROOT = Path("runs")
# what may change when a run is resumed: its length and where/how often it reports, nothing it learns from
RESUMABLE = {"steps", "device", "cpu_threads", "checkpoint_every", "log_every", "keep_checkpoints"}


@dataclass(frozen=True)
class RunPlan:
    """What `fit` needs, checked once: the config, the validated training file and its info, the folder."""

    cfg: TrainConfig
    data_path: Path
    run_dir: Path
    resume: bool
    info: DatasetInfo  # the training file's header, from its one validation in plan_run


def default_run_dir(task: str, method: str, seed: int, root: Path = DEFAULT_RUNS_ROOT) -> Path:
    """runs/TASK-METHOD-sSEED, with -2, -3, ... appended when that name is taken."""
    base = root / f"{task}-{method}-s{seed}"
    candidate, k = base, 2
    while candidate.exists():
        candidate, k = base.with_name(f"{base.name}-{k}"), k + 1
    return candidate


def read_run_json(run_dir: Path) -> dict:
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise NdivError(f"{run_dir} is not a training run (it has no run.json)")
    return json.loads(path.read_text())


def plan_run(data: Path | None, out: Path | None, resume: bool, values: dict, source: str = "options",
             preset: str | None = None) -> RunPlan:
    """The config, data file and run folder of `ndiv-train fit`; one-line NdivErrors for bad input.

    A new run starts from a preset (train/presets.py): `preset` None takes the training file's task and
    the row `values` ask for, "none" the defaults; `values` (config file, options, --set) override it.
    """
    if resume:
        if preset is not None:
            raise NdivError("--preset does not combine with --resume: a resumed run keeps the config it started with")
        if out is None:
            raise NdivError("--resume needs --out RUN_DIR, the run to continue")
        if not (Path(out) / "config.json").is_file():
            raise NdivError(f"{out} holds no run to resume (no config.json): drop --resume to start one")
        saved = config_from_dict(json.loads((Path(out) / "config.json").read_text()), f"{out}/config.json")
        changed = sorted(k for k, v in apply_overrides(saved, values, source).to_dict().items()
                         if v != getattr(saved, k))
        frozen = [k for k in changed if k not in RESUMABLE]
        if frozen:
            raise NdivError(f"a resumed run keeps its config: {', '.join(frozen)} cannot change (start a new run instead)")
        if "steps" in changed and saved.lr_decay != "none":  # the schedule spans the steps: a new length bends it
            raise NdivError(f"a resumed run with lr_decay={saved.lr_decay} keeps its steps ({saved.steps}): "
                            "its learning-rate schedule spans them (start a new run instead)")
        cfg = apply_overrides(saved, values, source).check()
        data_path = Path(data) if data else Path(read_run_json(out)["data"])
        return RunPlan(cfg, data_path, Path(out), True, open_training_file(data_path))
    data_path = Path(data) if data else find_default_data()
    info = open_training_file(data_path)
    row = apply_overrides(TrainConfig(), values, source).label  # the row asked for, before any preset
    name, path = choose_preset(info.task, row, preset)
    base = load_config_file(path) if path else {}
    cfg = apply_overrides(apply_overrides(TrainConfig(), base, str(path)), values | {"preset": name}, source).check()
    run_dir = Path(out) if out else default_run_dir(info.task, cfg.method, cfg.seed)
    if (run_dir / "config.json").exists() or latest_checkpoint(run_dir):
        raise NdivError(f"{run_dir} already holds a run: pass --resume to continue it, or choose another --out")
    return RunPlan(cfg, data_path, run_dir, False, info)


def preset_line(plan: RunPlan) -> str:
    """What a new run starts from, for the command line to print."""
    if plan.cfg.preset == NONE:
        task, row = plan.info.task, plan.cfg.label
        why = "no preset for" if preset_path(task, row) is None else "--preset none for"
        return f"{why} {task}/{row}: the trainer's defaults"
    return f"preset {plan.cfg.preset} ({preset_path(*plan.cfg.preset.split('/', 1)).relative_to(PRESETS_DIR.parents[1])})"


def write_run_files(plan: RunPlan) -> None:
    """config.json and run.json of a new run (a resumed run keeps them, with the new config saved)."""
    try:
        plan.run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NdivError(f"cannot create run folder {plan.run_dir}: {exc.strerror}") from None
    save_config(plan.cfg, plan.run_dir / "config.json")
    if plan.resume:
        return
    body = {
        "data": str(Path(plan.data_path).resolve()),
        "task": plan.info.task,
        "method": plan.cfg.method,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "torch": torch.__version__,
    }
    write_text_atomic(plan.run_dir / "run.json", json.dumps(body, indent=2) + "\n")
