"""What `f_from` saves: one baseline fitted twice side by side, with its own F and with the F of its seed's
ndiv run (`ndiv-train fit --f-from`), each in a process of its own (one core each); prints both wall
times, their ratio, and whether the two runs' generative models are the same tensor for tensor.

    .venv/bin/python benchmarks/bench_f_from.py --data DATA/sparse.h5 --ndiv-run RUNS/rope-ndiv-s0 \\
        [--method vae] [--seed 0] [--out runs/bench-f-from]

The ndiv run must be a finished fit of the task's preset on the same file and seed (the reproduction's
ndiv run). The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ndiv_train.train.checkpoint import latest_checkpoint, load_checkpoint  # noqa: E402
from ndiv_train.train.f_from import F_NETS  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--ndiv-run", type=Path, required=True)
    parser.add_argument("--method", default="vae")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/bench-f-from"))
    args = parser.parse_args()
    if args.out.exists():
        sys.exit(f"bench_f_from: error: {args.out} exists (choose another --out)")
    tool = str(Path(sys.executable).parent / "ndiv-train")
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    base = [tool, "fit", "--data", str(args.data), "--method", args.method, "--seed", str(args.seed), "--quiet"]
    runs = {"own F": args.out / "own", "f_from": args.out / "f_from"}
    argv = {"own F": base + ["--out", str(runs["own F"])],
            "f_from": base + ["--out", str(runs["f_from"]), "--f-from", str(args.ndiv_run)]}
    start = time.perf_counter()
    children = {k: subprocess.Popen(a, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                for k, a in argv.items()}
    seconds = {}
    for name, child in children.items():
        err = child.communicate()[1]
        if child.returncode:
            sys.exit(f"bench_f_from: error: the {name} fit failed: {err.strip().splitlines()[-1]}")
        seconds[name] = float(load_checkpoint(latest_checkpoint(runs[name]))["elapsed_s"])
    print(f"both fits done in {time.perf_counter() - start:.0f} s (side by side)", file=sys.stderr)
    own, taking = (load_checkpoint(latest_checkpoint(r))["models"] for r in runs.values())
    same = all(torch.equal(v, taking[net][k]) for net in own if net not in F_NETS for k, v in own[net].items())
    for name, s in seconds.items():
        print(f"{args.method} {name:7s} {s:8.1f} s")
    ratio = seconds["own F"] / seconds["f_from"]
    print(f"own F / f_from: {ratio:.2f}x; generative model and autoencoder the same tensor for tensor: {same}")
    print(json.dumps({"data": str(args.data), "method": args.method, "seed": args.seed, "seconds": seconds,
                      "ratio": ratio, "same_generative_model": same}))


if __name__ == "__main__":
    main()
