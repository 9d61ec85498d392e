"""Ball simulation: Warp (one CPU thread, one launch per step for the whole batch) vs the NumPy
reference of the same step, samples/s measured side by side in one run.

    .venv/bin/python benchmarks/bench_ball.py [--sizes 1000 10000 50000] [--repeats 3]
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from timing import best_time  # benchmarks/timing.py, beside this script

from ndiv_data.sim.planar_ball import BallParams, simulate_numpy, simulate_warp
from ndiv_data.tasks import get_task


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 50000])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    params, task = BallParams(), get_task("ball")
    rng = np.random.default_rng(0)
    simulate_warp(np.zeros((8, 2), np.float32), task.sample_box(rng, 8), params)  # compile outside the timing
    rows = []
    print(f"{'samples':>8} {'warp s':>8} {'numpy s':>8} {'warp/s':>10} {'numpy/s':>10} {'ratio':>6}")
    for n in args.sizes:
        impulse = task.sample_box(rng, n)
        start = np.zeros((n, 2), np.float32)
        t_warp = best_time(lambda: simulate_warp(start, impulse, params), args.repeats)
        t_np = best_time(lambda: simulate_numpy(start, impulse, params), args.repeats)
        rows.append({"samples": n, "warp_s": t_warp, "numpy_s": t_np, "warp_per_s": n / t_warp,
                     "numpy_per_s": n / t_np, "ratio": t_np / t_warp})
        r = rows[-1]
        print(f"{n:8d} {t_warp:8.3f} {t_np:8.3f} {r['warp_per_s']:10.0f} {r['numpy_per_s']:10.0f} {r['ratio']:6.1f}")
    print(json.dumps({"benchmark": "ball_sim", "device": "cpu", "rows": rows}))


if __name__ == "__main__":
    main()
