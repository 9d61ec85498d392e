"""Generation in worker processes: wall time of the same rope (or roller) dense file with 1 and 2 workers.

Warp's CPU kernels run on one thread, so `--workers N` runs the work units in N processes; the rows do
not depend on N (checked here too). The load average is printed: other processes on the machine take
cores away from the workers and the wall-time ratio with them; the CPU-time ratio (the workers' start-up
and the transfer of rows to the main process) does not depend on them.

    .venv/bin/python benchmarks/bench_workers.py [--task rope] [--dense-n 10000] [--test-states 4] [--workers 1 2]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from ndiv_data.generate import GenerateRequest, build_kind


def cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="rope")
    parser.add_argument("--dense-n", type=int, default=10_000)
    parser.add_argument("--test-states", type=int, default=4)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    rows, reference = [], None
    print(f"{args.task} dense.h5: {args.test_states} states x {args.dense_n} valid actions, 64x64 images; "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start")
    print(f"{'workers':>7} {'wall s':>8} {'cpu s':>8} {'rows/s':>8} {'speed-up':>9} {'cpu / 1-worker cpu':>19} "
          f"{'same rows':>10}")
    with tempfile.TemporaryDirectory() as tmp:
        for workers in args.workers:
            req = GenerateRequest(args.task, Path(tmp), dense_n=args.dense_n, test_states=args.test_states,
                                  workers=workers)
            cpu0, t0 = cpu_seconds(), time.perf_counter()
            _, arrays, _ = build_kind(req, "dense")
            wall, cpu = time.perf_counter() - t0, cpu_seconds() - cpu0
            reference = reference or arrays
            same = all(np.array_equal(arrays[k], reference[k]) for k in reference)
            rows.append({"workers": workers, "wall_s": wall, "cpu_s": cpu, "rows_per_s": len(arrays["action"]) / wall,
                         "speedup": rows[0]["wall_s"] / wall if rows else 1.0,
                         "cpu_ratio": cpu / rows[0]["cpu_s"] if rows else 1.0, "identical_rows": same,
                         "load_average": os.getloadavg()[0]})
            r = rows[-1]
            print(f"{workers:7d} {wall:8.1f} {cpu:8.1f} {r['rows_per_s']:8.0f} {r['speedup']:9.2f} "
                  f"{r['cpu_ratio']:19.2f} {str(same):>10}")
    print(json.dumps({"benchmark": "generate_workers", "task": args.task, "device": "cpu", "cores": os.cpu_count(),
                      "rows": rows}))


if __name__ == "__main__":
    main()
