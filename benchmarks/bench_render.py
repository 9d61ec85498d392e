"""Renderer speed: images/s of each task's `render` on one core, at 64x64 and 128x128.

States are the tasks' own (rope and roller: resting states from the seed; ball: positions on the table).

    .venv/bin/python benchmarks/bench_render.py [--images 20000] [--sizes 64 128]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from ndiv_data.tasks import get_task


def task_states(name: str, count: int) -> np.ndarray:
    task = get_task(name)
    if task.fixed_state:
        rng = np.random.default_rng(0)
        return rng.uniform(-0.4, 0.4, size=(count, task.state_dim)).astype(np.float32)
    base = np.stack([task.state_for(0, i) for i in range(32)])
    return base[np.arange(count) % len(base)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=20_000)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--tasks", nargs="+", default=["rope", "roller", "ball"])
    args = parser.parse_args()
    rows = []
    print(f"{'task':>7} {'size':>5} {'images/s':>10}")
    for name in args.tasks:
        task, states = get_task(name), task_states(name, args.images)
        for size in args.sizes:
            task.render(states[:16], size)  # warm the table cache
            best = min(_timed(task, states, size) for _ in range(3))
            rows.append({"task": name, "size": size, "images_per_s": args.images / best})
            print(f"{name:>7} {size:5d} {rows[-1]['images_per_s']:10.0f}")
    print(json.dumps({"benchmark": "render", "cores": 1, "images": args.images, "rows": rows}))


def _timed(task, states, size) -> float:
    t0 = time.perf_counter()
    task.render(states, size)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
