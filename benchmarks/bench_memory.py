"""Peak memory of generate and merge against the file's size: rope dense files of 40,000 and 400,000 rows.

Each step runs in a fresh interpreter and reports its own peak RSS (ru_maxrss; one worker, so no
child processes): generating the rope request with 4 held-out states x 10,000 rows (40,000, the
default size) and with 40 (400,000), both with 64 x 64 images and the default 600 sparse rows; then
merging 16 shards of the larger request. The shard files are cut from the generated files with the
shard writer itself (io/shards.py: the same rows of the same unit ranges that `generate --shard K/16`
samples, as tests/test_shards.py checks; the sparse shards' component column, which the merged
sparse file does not hold, is left zero), which saves simulating the 400,000 rows a second time; the
merged files must be byte-identical to the generated ones. Each dense file is also exported (`export
--to parquet` and `--to lerobot`, which stream too). Bounded memory means the peaks do not grow
with the rows (the goal: under 20 % from the small to the large file, and under 1.5 GB).

    .venv/bin/python benchmarks/bench_memory.py [--small-states 4] [--large-states 40] [--shards 16]
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REQUEST = dict(task="rope", n=600, dense_n=10_000, seed=0, image_size=64)

GENERATE = """
import json, resource, sys, time
from ndiv_data.generate import GenerateRequest, generate
start = time.time()
generate(GenerateRequest(out=sys.argv[1], test_states=int(sys.argv[2]), **json.loads(sys.argv[3])))
print(json.dumps({"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "seconds": time.time() - start}))
"""

CUT = """
import json, sys
from pathlib import Path
import h5py
import numpy as np
from ndiv_data.generate import GenerateRequest, plan_kind, shard_bounds, versions
from ndiv_data.io.shards import ROW_NAMES, shard_path, write_shard
from ndiv_data.io.stream import Rows, Segment
src, out, count = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[4])
req = GenerateRequest(out=out, test_states=int(sys.argv[3]), **json.loads(sys.argv[5]))
stored = {"component": "constraint/component"}
for kind in ("sparse", "dense"):
    plan = plan_kind(req, kind)
    starts = [0]
    for unit in plan.units:
        starts.append(starts[-1] + unit.count)
    with h5py.File(src / f"{kind}.h5", "r") as f:
        specs = {name: (f[stored.get(name, name)].shape[1:], f[stored.get(name, name)].dtype) for name in ROW_NAMES
                 if stored.get(name, name) in f}
    for k in range(count):
        a, b = shard_bounds(len(plan.units), k, count)
        rows = {name: Rows([Segment(src / f"{kind}.h5", stored.get(name, name), starts[a], starts[b])], *spec)
                for name, spec in specs.items()}
        if "component" not in rows:  # the merged sparse file holds no component: zeros stand in for it
            rows["component"] = np.zeros(starts[b] - starts[a], np.int16)
        write_shard(shard_path(out / str(k), kind, k, count), kind, req.content_key(), versions(), (k, count),
                    (a, b, len(plan.units)), rows)
"""

EXPORT = """
import json, resource, sys, time
from ndiv_data.export import export
start = time.time()
export(sys.argv[1], sys.argv[2], sys.argv[3])
print(json.dumps({"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "seconds": time.time() - start}))
"""

MERGE = """
import json, resource, sys, time
from pathlib import Path
from ndiv_data.merge import merge_shards
start = time.time()
merge_shards(sorted(Path(sys.argv[1]).iterdir()), sys.argv[2])
print(json.dumps({"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "seconds": time.time() - start}))
"""


def run(code: str, *args) -> dict:
    done = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, cwd=ROOT)
    if done.returncode != 0:
        sys.exit(f"bench_memory: error: a step failed:\n{done.stderr[-3000:]}")
    lines = done.stdout.strip().splitlines()
    return json.loads(lines[-1]) if lines else {}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small-states", type=int, default=4)
    parser.add_argument("--large-states", type=int, default=40)
    parser.add_argument("--shards", type=int, default=16)
    parser.add_argument("--dense-n", type=int, default=REQUEST["dense_n"], help="rows per held-out state")
    parser.add_argument("--tmp", type=Path, default=None, help="scratch folder (a few GB for the large request)")
    args = parser.parse_args()
    from ndiv_data.io.checksums import file_sha256

    REQUEST["dense_n"] = args.dense_n
    request = json.dumps(REQUEST)
    results = {}
    with tempfile.TemporaryDirectory(dir=args.tmp) as tmp:
        tmp = Path(tmp)
        for label, states in (("small", args.small_states), ("large", args.large_states)):
            rows = states * REQUEST["dense_n"]
            step = run(GENERATE, tmp / label, states, request)
            size = (tmp / label / "dense.h5").stat().st_size
            results[f"generate_{rows}"] = step | {"rows": rows, "dense_h5_mb": round(size / 1e6, 1)}
            print(f"generate rope, dense {rows:>7} rows: peak RSS {step['peak_rss_mb']:7.1f} MB, "
                  f"{step['seconds']:6.0f} s, dense.h5 {size / 1e6:.0f} MB", flush=True)
        large_rows = args.large_states * REQUEST["dense_n"]
        started = time.time()
        run(CUT, tmp / "large", tmp / "shards", args.large_states, args.shards, request)
        step = run(MERGE, tmp / "shards", tmp / "merged")
        same = all(file_sha256(tmp / "merged" / f"{k}.h5") == file_sha256(tmp / "large" / f"{k}.h5")
                   for k in ("sparse", "dense"))
        results[f"merge_{args.shards}_shards_{large_rows}"] = step | {"byte_identical": same}
        print(f"merge {args.shards} shards of the {large_rows}-row request: peak RSS {step['peak_rss_mb']:7.1f} MB, "
              f"{step['seconds']:6.0f} s (cutting them {time.time() - started - step['seconds']:.0f} s); "
              f"byte-identical to the generated files: {same}", flush=True)
        shutil.rmtree(tmp / "shards")
        for label, states in (("small", args.small_states), ("large", args.large_states)):
            rows = states * REQUEST["dense_n"]
            for fmt in ("parquet", "lerobot"):
                step = run(EXPORT, tmp / label / "dense.h5", fmt, tmp / label / fmt)
                results[f"export_{fmt}_{rows}"] = step
                print(f"export {fmt:8s} dense {rows:>7} rows: peak RSS {step['peak_rss_mb']:7.1f} MB, "
                      f"{step['seconds']:6.0f} s", flush=True)
                shutil.rmtree(tmp / label / fmt)
    small_rows = args.small_states * REQUEST["dense_n"]
    for step in ("generate", "export_parquet", "export_lerobot"):
        small, large = results[f"{step}_{small_rows}"]["peak_rss_mb"], results[f"{step}_{large_rows}"]["peak_rss_mb"]
        results[f"{step}_peak_growth"] = round(large / small - 1, 4)
    results["max_peak_rss_mb"] = round(max(r["peak_rss_mb"] for r in results.values() if isinstance(r, dict)), 1)
    growth = ", ".join(f"{step} {100 * results[f'{step}_peak_growth']:+.1f} %"
                       for step in ("generate", "export_parquet", "export_lerobot"))
    print(f"peak growth from {small_rows} to {large_rows} rows: {growth} (goal: under +20 %); highest peak "
          f"{results['max_peak_rss_mb']:.0f} MB (goal: under 1,500 MB)")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
