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
