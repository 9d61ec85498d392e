"""The task registry: name -> task class, built in or registered by another package.

A built-in task is one file here and one line in BUILTIN. A task of another package registers itself
through the entry point group `ndiv.tasks` (docs/tasks-from-packages.md): in that package's
pyproject.toml,

    [project.entry-points."ndiv.tasks"]
    slide = "ndiv_slide.task:SlideTask"

Once that package is installed, `slide` works wherever a built-in does (generation, workers, files,
previews, training, evaluation, re-simulation), because every one of them asks `get_task`. Entry
points are loaded when their task is first asked for, so a broken package fails only for its task.
"""
from __future__ import annotations

from functools import lru_cache
from importlib.metadata import entry_points

from ndiv_data.errors import NdivError
from ndiv_data.tasks.ball import BallTask
from ndiv_data.tasks.base import Task
from ndiv_data.tasks.roller import RollerTask
from ndiv_data.tasks.rope import RopeTask

ENTRY_POINT_GROUP = "ndiv.tasks"
BUILTIN = {
    "ball": BallTask,
    "rope": RopeTask,
    "roller": RollerTask,
}
REGISTRY = BUILTIN  # the built-in tasks; task_class and task_names also see the installed packages'


def _entry_points() -> dict:
    """name -> entry point of every installed package's task (built-in names cannot be taken)."""
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name not in BUILTIN}


@lru_cache(maxsize=None)
def _load(name: str) -> type:
    ep = _entry_points()[name]
    where = f"task {name!r} (entry point {ep.value!r} of group {ENTRY_POINT_GROUP})"
    try:
        cls = ep.load()
    except Exception as exc:  # any failure of the other package's import is one line, naming it
        raise NdivError(f"{where} failed to load: {type(exc).__name__}: {exc}") from None
    if not (isinstance(cls, type) and issubclass(cls, Task)):
        raise NdivError(f"{where} is not a subclass of ndiv_data.tasks.base.Task")
    if getattr(cls, "name", None) != name:
        raise NdivError(f"{where} names itself {getattr(cls, 'name', None)!r}: the entry point and the class "
                        "attribute `name` must agree (files record the class's name)")
    return cls


def task_class(name: str) -> type:
    """The class of a task, built in or from an installed package; one NdivError line if unknown."""
    if name in BUILTIN:
        return BUILTIN[name]
    if name in _entry_points():
        return _load(name)
    raise NdivError(f"unknown task {name!r}; known tasks: {', '.join(task_names())}")


def get_task(name: str, **overrides):
    return task_class(name)(**overrides)


def task_names() -> list[str]:
    """Every task that can be asked for: the built-in ones and those of installed packages."""
    return sorted(set(BUILTIN) | set(_entry_points()))


def task_overrides(name: str, cells: str | None = None) -> dict:
    """The task parameters a user chose on the command line, checked against the task (one NdivError line)."""
    task = get_task(name)
    if cells is None:
        return {}
    if not hasattr(task.params, "cells"):
        with_cells = ", ".join(n for n in task_names() if hasattr(get_task(n).params, "cells"))
        raise NdivError(f"--cells is for the tasks with hidden cells ({with_cells}), not {name}")
    get_task(name, cells=cells)  # checks the mode
    return {"cells": cells}
