"""Time to quality on ball: fit ndiv and the cVAE with their presets, score every checkpoint, print the curve.

    .venv/bin/python benchmarks/bench_time_to_quality.py [--seeds 0,1,2] [--methods ndiv,vae] [--every 2000]

Each (method, seed) is one `ndiv-train fit` with its preset (the documented row), run as a child
process, one at a time on both cores by default (`--jobs`, `--threads`: the goal is a fit's own wall
time on this 2-core machine; `--set` overrides a config field of every fit). Every `--every` stage-2 steps a checkpoint is
kept; each is scored against the dense ground truth like `ndiv-train evaluate` scores a run (n samples
at the test state: action JSD, SW, validity, coverage, modes hit), at the wall time the fit had taken
to reach it (metrics.csv's time_s). The ball targets (docs/results.md): JSD <= 0.05, validity >= 0.9,
coverage >= 0.8, every mode hit. Printed: the curve, per fit the first checkpoint that meets every
target and its time; the last line is one JSON object. The machine's other load inflates the times:
the JSON records the load average.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ndiv_train.evaluation.method_rows import RunSampler  # noqa: E402
from ndiv_train.evaluation.references import load_train  # noqa: E402
from ndiv_train.evaluation.scoring import score_actions  # noqa: E402
from ndiv_train.evaluation.truth import load_truth  # noqa: E402
from ndiv_train.sample import load_run  # noqa: E402
from ndiv_train.train.checkpoint import list_checkpoints  # noqa: E402

TARGETS = {"jsd": ("<=", 0.05), "validity": (">=", 0.9), "coverage": (">=", 0.8), "modes": (">=", 1.0)}
KEYS = ("jsd", "sw", "validity", "coverage", "modes")


def meets(scores: dict) -> bool:
    return all(scores[k] <= v if op == "<=" else scores[k] >= v for k, (op, v) in TARGETS.items())


def fit(data: Path, run: Path, method: str, seed: int, every: int, steps: int | None, threads: int,
        sets: list[str]) -> float:
    """One fit with the method's preset, checkpoints every `every` steps kept; its wall time in seconds."""
    argv = [sys.executable, "-m", "ndiv_cli.train", "fit", "--data", str(data / "sparse.h5"), "--method", method,
            "--seed", str(seed), "--out", str(run), "--quiet", "--set", f"checkpoint_every={every}",
            "--set", "keep_checkpoints=1000", "--set", f"cpu_threads={threads}",
            # two intra-op threads already use both cores: F's own thread beside them cost 25.6 s against
            # 23.9 s for 1,550 steps (docs/results.md, "Time to quality")
            "--set", f"f_thread={'false' if threads > 1 else 'true'}"]
    argv += (["--steps", str(steps)] if steps else []) + [arg for s in sets for arg in ("--set", s)]
    start = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS=str(threads)))
    if done.returncode != 0:
        sys.exit(f"bench: fit {run.name} failed:\n{done.stderr[-2000:]}")
    return time.perf_counter() - start


def curve(run: Path, truth, n: int) -> list[dict]:
    """Scores of every checkpoint of `run` at the fit's elapsed time (the mean over the test states)."""
    with open(run / "metrics.csv", newline="") as handle:
        elapsed = {int(r["step"]): float(r["time_s"]) for r in csv.DictReader(handle)}
    points = []
    for ckpt in list_checkpoints(run):
        trained = load_run(run, checkpoint=ckpt)
        rows = RunSampler(trained)
        rng = np.random.default_rng(0)
        per_state = [score_actions(rows.sample(s, n, rng), s, truth) for s in truth.states]
        scores = {k: float(np.mean([p[k] for p in per_state])) for k in KEYS}
        points.append({"step": trained.step, "time_s": elapsed.get(trained.step), **scores, "meets": meets(scores)})
    return points


def mean_curve(curves: list[list[dict]]) -> list[dict]:
    """The seeds' curves averaged at the steps every seed has: time, each score, and how many seeds met
    every target there."""
    steps = sorted(set.intersection(*[{p["step"] for p in c} for c in curves]))
    at = [{p["step"]: p for p in c} for c in curves]
    return [{"step": s, "time_s": float(np.mean([a[s]["time_s"] for a in at]))}
            | {k: float(np.mean([a[s][k] for a in at])) for k in KEYS}
            | {"seeds_meeting": sum(a[s]["meets"] for a in at)} for s in steps]


def ensure_data(folder: Path, dense_n: int) -> Path:
    if not (folder / "dense.h5").exists():
        subprocess.run([sys.executable, "-m", "ndiv_cli.data", "generate", "ball", "--dense-n", str(dense_n),
                        "--out", str(folder)], check=True, capture_output=True)
    return folder


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "bench-time-to-quality")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--methods", default="ndiv,vae")
    parser.add_argument("--every", type=int, default=2000, help="stage-2 steps between scored checkpoints")
    parser.add_argument("--steps", type=int, default=None, help="stage-2 steps (default: the preset's)")
    parser.add_argument("--dense-n", type=int, default=20_000, help="dense rows per state (the full run's)")
    parser.add_argument("--n", type=int, default=10_000, help="samples scored per checkpoint")
    parser.add_argument("--jobs", type=int, default=1, help="fits side by side (1: each fit alone, on --threads cores)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads of each fit (cpu_threads)")
    parser.add_argument("--set", dest="sets", action="append", default=[], help="a config override for every fit")
    args = parser.parse_args(argv)
    data = ensure_data(args.out / "data", args.dense_n)
    jobs = [(m, int(s)) for m in args.methods.split(",") for s in args.seeds.split(",")]
    runs = {job: args.out / f"{job[0]}-s{job[1]}" for job in jobs}
    todo = [job for job in jobs if not list_checkpoints(runs[job])]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        walls = dict(zip(todo, pool.map(lambda j: fit(data, runs[j], j[0], j[1], args.every, args.steps, args.threads, args.sets), todo)))
    truth = load_truth(data / "dense.h5", n=args.n)
    load_train(data / "sparse.h5", truth)  # the same pairing check `ndiv-train evaluate` makes
    result = {"load_average_1min": os.getloadavg()[0], "cores": os.cpu_count(), "jobs": args.jobs,
              "threads": args.threads, "sets": args.sets, "fits": []}
    print(f"{'fit':<10}{'step':>7}{'time_s':>9}" + "".join(f"{k:>10}" for k in KEYS) + "  targets")
    for job in jobs:
        points = curve(runs[job], truth, args.n)
        for p in points:
            print(f"{runs[job].name:<10}{p['step']:>7}{p['time_s'] or float('nan'):>9.1f}"
                  + "".join(f"{p[k]:>10.4f}" for k in KEYS) + ("  met" if p["meets"] else ""))
        first = next((p for p in points if p["meets"]), None)
        result["fits"].append({"method": job[0], "seed": job[1], "wall_s": walls.get(job), "curve": points,
                               "first_meeting_targets": first})
    result["mean_curves"] = {}
    for method in args.methods.split(","):
        fits = [f for f in result["fits"] if f["method"] == method]
        mean = mean_curve([f["curve"] for f in fits])
        result["mean_curves"][method] = mean
        print(f"\n{method}, mean of {len(fits)} seeds: | step | time_s | " + " | ".join(KEYS) + " | seeds meeting every target |")
        for p in mean:
            print(f"| {p['step']:,} | {p['time_s']:.0f} | " + " | ".join(f"{p[k]:.3f}" for k in KEYS)
                  + f" | {p['seeds_meeting']} of {len(fits)} |")
        firsts = [f["first_meeting_targets"] for f in fits]
        print(f"{method}: first checkpoint meeting every target, per seed: "
              + ", ".join(f"seed {f['seed']} " + (f"step {p['step']:,} at {p['time_s']:.0f} s" if p else "never")
                          for f, p in zip(fits, firsts)))
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
