"""Rope simulation speed: Warp (one thread per rope, or per particle) vs the NumPy reference of the same
substep, env-substeps/s at equal particles and substeps; then the time to build a dense ground truth of
10,000 valid actions for one state, with next-state images, as `ndiv-data generate` does.

    .venv/bin/python benchmarks/bench_rope.py [--sizes 256 2048] [--substeps 200] [--dense-n 10000]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from timing import best_time  # benchmarks/timing.py, beside this script

from ndiv_data.sim import xpbd_rod
from ndiv_data.tasks import get_task


def sim_rows(sizes, substeps: int, repeats: int) -> list[dict]:
    task = get_task("rope")
    params = task.params
    rng = np.random.default_rng(0)
    states = np.stack([task.state_for(0, i) for i in range(16)])
    fixed = dict(max_steps=substeps, rest_speed=-1.0)  # no rest test: every rope runs every substep
    for layout in ("env", "particle"):  # compile outside the timing
        xpbd_rod.simulate_warp(states[:2], task.sample_box(rng, 2), params, layout=layout, **fixed)
    rows = []
    print(f"rope, {params.num_particles} particles, {substeps} substeps of {params.dt * 1e3:g} ms, fixed work")
    print(f"{'ropes':>6} {'warp env/s':>12} {'warp particle/s':>16} {'numpy/s':>10} {'env/numpy':>10} "
          f"{'env/particle':>13}")
    for n in sizes:
        start = states[rng.integers(0, len(states), n)]
        actions = task.sample_box(rng, n).astype(np.float32)
        t_env = best_time(lambda: xpbd_rod.simulate_warp(start, actions, params, layout="env", **fixed), repeats)
        t_par = best_time(lambda: xpbd_rod.simulate_warp(start, actions, params, layout="particle", **fixed), repeats)
        t_np = best_time(lambda: xpbd_rod.simulate_numpy(start, actions, params, **fixed), 1)
        work = n * substeps
        row = {"ropes": n, "substeps": substeps, "particles": params.num_particles,
               "warp_env_substeps_per_s": work / t_env, "warp_particle_substeps_per_s": work / t_par,
               "numpy_substeps_per_s": work / t_np, "env_over_numpy": t_np / t_env, "env_over_particle": t_par / t_env}
        rows.append(row)
        print(f"{n:6d} {row['warp_env_substeps_per_s']:12.3g} {row['warp_particle_substeps_per_s']:16.3g} "
              f"{row['numpy_substeps_per_s']:10.3g} {row['env_over_numpy']:10.1f} {row['env_over_particle']:13.1f}")
    return rows


def dense_row(dense_n: int, workers: int) -> dict:
    """Build and write dense.h5 for one held-out rope state; count the candidates simulated (workers=1)."""
    from ndiv_data.generate import GenerateRequest, build_kind
    from ndiv_data.io.writer import write_dataset
    from ndiv_data.tasks.rope import RopeTask

    simulated = [0]
    original = RopeTask.simulate

    def counting(self, states, actions, device="cpu"):
        simulated[0] += len(actions)
        return original(self, states, actions, device)

    RopeTask.simulate = counting
    try:
        with tempfile.TemporaryDirectory() as tmp:
            req = GenerateRequest("rope", Path(tmp), dense_n=dense_n, test_states=1, workers=workers)
            t0 = time.perf_counter()
            attrs, arrays, groups = build_kind(req, "dense")
            t_build = time.perf_counter() - t0
            write_dataset(Path(tmp) / "dense.h5", attrs, arrays, groups)
            t_total = time.perf_counter() - t0
    finally:
        RopeTask.simulate = original
    return {"valid_actions": dense_n, "workers": workers, "sample_simulate_render_s": t_build,
            "with_write_s": t_total, "candidates_simulated": simulated[0] if workers == 1 else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[256, 2048])
    parser.add_argument("--substeps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--dense-n", type=int, default=10_000)
    args = parser.parse_args()
    rows = sim_rows(args.sizes, args.substeps, args.repeats)
    print(f"\ndense ground truth, one rope state, {args.dense_n} valid actions with 64x64 next-state images")
    print(f"{'workers':>7} {'sample+sim+render s':>20} {'+ write s':>10} {'candidates simulated':>21}")
    dense = []
    for workers in (1, 2):
        d = dense_row(args.dense_n, workers)
        dense.append(d)
        print(f"{workers:7d} {d['sample_simulate_render_s']:20.1f} {d['with_write_s']:10.1f} "
              f"{d['candidates_simulated'] if d['candidates_simulated'] is not None else '':>21}")
    print(json.dumps({"benchmark": "rope_sim", "device": "cpu", "rows": rows, "dense": dense}))


if __name__ == "__main__":
    main()
