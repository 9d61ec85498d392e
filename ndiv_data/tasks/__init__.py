"""The task registry: name -> task. A new task is one file here and one line below."""
from __future__ import annotations

from ndiv_data.errors import NdivError
from ndiv_data.tasks.ball import BallTask
from ndiv_data.tasks.roller import RollerTask
from ndiv_data.tasks.rope import RopeTask

REGISTRY = {
    "ball": BallTask,
    "rope": RopeTask,
    "roller": RollerTask,
}


def get_task(name: str, **overrides):
    if name not in REGISTRY:
        raise NdivError(f"unknown task {name!r}; known tasks: {', '.join(sorted(REGISTRY))}")
    return REGISTRY[name](**overrides)


def task_names() -> list[str]:
    return sorted(REGISTRY)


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
