"""Where a run's data comes from and where it goes: default folders, new runs, resumed runs.

A run folder holds config.json (the full TrainConfig), run.json (data file, task, versions),
metrics.csv and checkpoints/. A new run never overwrites a run with a checkpoint; --resume continues
it. A folder without any checkpoint (a run that failed or was stopped before its first) is reused.
"""
from __future__ import annotations

import json
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import torch

from ndiv_data.errors import NdivError
from ndiv_data.io.reader import DatasetInfo
from ndiv_data.io.atomic import write_text_atomic
from ndiv_data.io.locks import hold_lock
from ndiv_train.train.checkpoint import checkpoint_dir, latest_checkpoint
from ndiv_train.train.config import TrainConfig, apply_overrides, config_from_dict, load_config_file, save_config
from ndiv_train.train.data import find_default_data, open_training_file
from ndiv_train.train.presets import NONE, PRESETS_DIR, choose_preset, preset_path

DEFAULT_RUNS_ROOT = Path("runs")
# what may change when a run is resumed: its length and where/how often it reports, nothing it learns from
RESUMABLE = {"steps", "device", "cpu_threads", "f_thread", "checkpoint_every", "log_every", "keep_checkpoints"}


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


def read_json_object(path: Path, what: str, required=()) -> dict:
    """A JSON object from a run folder's file; one NdivError line when it is unreadable or incomplete."""
    try:
        body = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise NdivError(f"{path} is not a readable {what} ({str(exc).splitlines()[0]})") from None
    missing = [k for k in required if not isinstance(body, dict) or k not in body]
    if not isinstance(body, dict) or missing:
        raise NdivError(f"{path} is not a valid {what} (" + (f"no {', '.join(missing)}" if isinstance(body, dict)
                                                             else "not a JSON object") + ")")
    return body


def read_run_json(run_dir: Path) -> dict:
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise NdivError(f"{run_dir} is not a training run (it has no run.json)")
    body = read_json_object(path, "run.json", ("data", "task", "method"))
    if not isinstance(body["data"], str):
        raise NdivError(f"{path} is not a valid run.json (its data is not a path)")
    return body


def new_config(task: str, values: dict, source: str = "options", preset: str | None = None) -> TrainConfig:
    """The checked config a new run of `task` starts from: the preset (`preset` None: the task's file for
    the row `values` ask for, "none": the defaults) with `values` (config file, options, --set) over it."""
    row = apply_overrides(TrainConfig(), values, source).label  # the row asked for, before any preset
    name, path = choose_preset(task, row, preset)
    base = load_config_file(path) if path else {}
    return apply_overrides(apply_overrides(TrainConfig(), base, str(path)), values | {"preset": name}, source).check()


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
        saved = config_from_dict(read_json_object(Path(out) / "config.json", "config.json"), f"{out}/config.json")
        changed = sorted(k for k, v in apply_overrides(saved, values, source).to_dict().items()
                         if v != getattr(saved, k))
        frozen = [k for k in changed if k not in RESUMABLE]
        if frozen:
            raise NdivError(f"a resumed run keeps its config: {', '.join(frozen)} cannot change (start a new run instead)")
        stretch = saved.samples_start > 0 and 0 < saved.samples_start_until < 1  # its switch is a fraction of the steps
        schedule = (f"lr_decay={saved.lr_decay}" if saved.lr_decay != "none"
                    else f"samples_start={saved.samples_start}" if stretch else None)
        if "steps" in changed and schedule:  # a schedule over a fraction of the steps: a new length bends it
            raise NdivError(f"a resumed run with {schedule} keeps its steps ({saved.steps}): "
                            "its schedule spans them (start a new run instead)")
        cfg = apply_overrides(saved, values, source).check()
        data_path = Path(data) if data else Path(read_run_json(out)["data"])
        return RunPlan(cfg, data_path, Path(out), True, open_training_file(data_path))
    data_path = Path(data) if data else find_default_data()
    info = open_training_file(data_path)
    cfg = new_config(info.task, values, source, preset)
    run_dir = Path(out) if out else default_run_dir(info.task, cfg.method, cfg.seed)
    if latest_checkpoint(run_dir):  # a folder without one holds a run that failed before it: reused
        raise NdivError(f"{run_dir} already holds a run: pass --resume to continue it, or choose another --out")
    return RunPlan(cfg, data_path, run_dir, False, info)


def preset_line(plan: RunPlan) -> str:
    """What a new run starts from, for the command line to print."""
    if plan.cfg.preset == NONE:
        task, row = plan.info.task, plan.cfg.label
        why = "no preset for" if preset_path(task, row) is None else "--preset none for"
        return f"{why} {task}/{row}: the trainer's defaults"
    return f"preset {plan.cfg.preset} ({preset_path(*plan.cfg.preset.split('/', 1)).relative_to(PRESETS_DIR.parents[1])})"


def image_states_note(plan: RunPlan) -> str | None:
    """A line for a run whose F has its own encoder on a file without image-only states: that encoder
    then learns to read the few training images only (docs/results.md, "Image-only states for the encoders")."""
    if plan.cfg.f_encoder != "state" or plan.info.image_states:
        return None
    n = plan.info.num_states
    return (f"note: F's own encoder learns from this file's {n} state image{'s' if n != 1 else ''} only; the documented "
            f"rows used 20,000 more (`ndiv-data generate {plan.info.task} --image-states 20000`)")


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


NEW_RUN_FILES = ("config.json", "run.json", "metrics.csv")


@contextmanager
def run_folder(plan: RunPlan, writers: list[int] | None = None) -> Iterator[None]:
    """Hold the run folder's lock for the whole fit (a second fit or --resume of it is refused in one
    line); a new run that ends before its first checkpoint removes what it wrote, so the same --out
    starts afresh. `writers`: the pids of the processes that train for this one (DDP ranks: rank 0
    writes the TensorBoard log), filled in while the fit runs."""
    created = not plan.run_dir.exists()
    try:
        plan.run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NdivError(f"cannot create run folder {plan.run_dir}: {exc.strerror}") from None
    wrote = False
    try:
        with hold_lock(plan.run_dir, f"run folder {plan.run_dir}"):
            if not plan.resume and latest_checkpoint(plan.run_dir):  # written since plan_run looked
                raise NdivError(f"{plan.run_dir} already holds a run: pass --resume to continue it")
            wrote = True
            write_run_files(plan)
            yield
    except BaseException:
        if wrote and not plan.resume and latest_checkpoint(plan.run_dir) is None:
            _remove_new_run(plan.run_dir, created, [os.getpid(), *(writers or [])])
        raise


def _remove_new_run(run_dir: Path, created: bool, writers: list[int]) -> None:
    for name in NEW_RUN_FILES:
        (run_dir / name).unlink(missing_ok=True)
    for pid in writers:  # the TensorBoard log of this process or of a rank it spawned
        for events in run_dir.glob(f"events.out.tfevents.*.{pid}"):
            events.unlink(missing_ok=True)
    for folder in ([checkpoint_dir(run_dir)] + ([run_dir] if created else [])):
        try:
            folder.rmdir()  # only when empty: anything else in it was not ours
        except OSError:
            pass
