"""How long `ndiv-train propose` takes: the model load, then proposals for M candidates (G, F, D, the
ranking) and their verification in the simulator, each the best of --repeats, measured side by side.

    .venv/bin/python benchmarks/bench_propose.py --run runs/ball-ndiv-s0 --data data/ball/dense.h5 [--m 1000]

The goal is the next state of the first dense row of the state (any goal costs the same). The first
verification compiles Warp's kernels (cached afterwards) and is timed apart from the others. The target:
proposals in under 2 s for M = 1,000 on the CPU, the first model load excluded. The last
line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import best_time  # noqa: E402  (benchmarks/timing.py, beside this script)

from ndiv_data import outcomes  # noqa: E402
from ndiv_data.io.reader import NdivDataset  # noqa: E402
from ndiv_train.plan import Goal, propose  # noqa: E402
from ndiv_train.sample import load_run  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True, help="an ndiv file holding the state (a dense file)")
    parser.add_argument("--state", type=int, default=0)
    parser.add_argument("--m", type=int, nargs="+", default=[100, 1000, 10000])
    parser.add_argument("--k", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    t0 = time.perf_counter()
    run = load_run(args.run)
    load_s = time.perf_counter() - t0
    inp = outcomes.state_from_file(args.data, args.state)
    with NdivDataset(args.data) as ds:
        row = int(np.flatnonzero(ds.array("state_index") == args.state)[0])
        goal = Goal(ds.array("next_state")[row])
    t0 = time.perf_counter()
    first = propose(run, inp.state, inp.image, goal, m=args.m[0], k=args.k)
    outcomes.verify(inp, first.actions)
    first_verify_s = time.perf_counter() - t0
    rows = []
    print(f"{run.info.task} {run.method}: model load {load_s:.2f} s; first proposal + verification (Warp's compile) "
          f"{first_verify_s:.2f} s")
    print(f"{'M':>7} {'propose s':>10} {'verify s':>9}")
    for m in args.m:
        props = propose(run, inp.state, inp.image, goal, m=m, k=args.k)
        p_s = best_time(lambda: propose(run, inp.state, inp.image, goal, m=m, k=args.k), args.repeats)
        v_s = best_time(lambda: outcomes.verify(inp, props.actions), args.repeats)
        rows.append({"m": m, "propose_s": p_s, "verify_s": v_s})
        print(f"{m:>7} {p_s:>10.3f} {v_s:>9.3f}")
    print(json.dumps({"task": run.info.task, "method": run.method, "load_s": load_s, "first_s": first_verify_s,
                      "k": args.k, "rows": rows}))


if __name__ == "__main__":
    main()
