"""Loader speed: samples/s of images through each loader, lazily from HDF5 against the same arrays in RAM.

Usage: PYTHONPATH=. python benchmarks/bench_loaders.py [--data DIR] [--epochs 3] [--batch-size 64]

Without --data it generates the ball task (dense.h5: 10,000 rows of 64x64 next_image) in a temporary
folder. Every rate is shuffled random access over the whole file, the median over epochs after the
first (the first also pays worker start-up; it is reported separately); lazy and in-RAM loaders
take turns epoch by epoch, so that their ratio holds on a machine whose load drifts. The PyTorch rows compare
the lazy Dataset with `in_memory=True` (the same arrays in RAM, the same DataLoader, the same
workers); "h5py decode" rows read images through h5py's filter pipeline instead of
loaders.chunks, also at several chunk-cache sizes, from which core.DEFAULT_CACHE_BYTES is chosen.
The last line is one JSON object with every figure.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from ndiv_data.loaders.core import DEFAULT_CACHE_BYTES

FIELDS = ("action", "next_image")
MIB = 1 << 20
CACHES = (0, 1 * MIB, 64 * MIB, 256 * MIB)  # direct reads, h5py's default, and two that hold many decoded images


def rates_of(*make_epochs, epochs: int) -> list[dict]:
    """samples/s of each make_epoch() (a pass that returns its number of samples), taking turns
    epoch by epoch so that every contender sees the same machine load (a shared machine drifts)."""
    runs = [[] for _ in make_epochs]
    for _ in range(epochs):
        for run, make_epoch in zip(runs, make_epochs):
            start = time.perf_counter()
            n = make_epoch()
            run.append(n / (time.perf_counter() - start))
    return [{"samples_per_s": round(statistics.median(r[1:] or r)), "first_epoch": round(r[0])} for r in runs]


def rate(make_epoch, epochs: int) -> dict:
    return rates_of(make_epoch, epochs=epochs)[0]


def torch_epoch(path, workers: int, batch_size: int, direct: bool = True, **options):
    from ndiv_data.loaders.torch import torch_loader

    loader = torch_loader(path, batch_size=batch_size, num_workers=workers, shuffle=True, fields=FIELDS, **options)
    loader.dataset.reader.decode_direct = direct  # workers fork from this object on the first epoch

    def epoch() -> int:
        return sum(len(b["action"]) for b in loader)

    epoch.loader = loader
    return epoch


def torch_rate(path, workers: int, batch_size: int, epochs: int, **options) -> dict:
    return rate(torch_epoch(path, workers, batch_size, **options), epochs)


def jax_rate(path, batch_size: int, epochs: int, on_device: bool) -> dict:
    import jax

    from ndiv_data.loaders.jax import jax_batches, prefetch_to_device

    def epoch():
        batches = jax_batches(path, batch_size=batch_size, fields=FIELDS, image_dtype="float32")
        n = 0
        for batch in prefetch_to_device(batches) if on_device else batches:
            n += len(batch["action"])
        if on_device:
            jax.block_until_ready(batch)
        return n

    return rate(epoch, epochs)


def tf_rate(path, batch_size: int, epochs: int, in_memory: bool) -> dict:
    from ndiv_data.loaders.tf import tf_dataset

    ds = tf_dataset(path, batch_size=batch_size, fields=FIELDS, in_memory=in_memory)
    return rate(lambda: sum(int(b["action"].shape[0]) for b in ds), epochs)


def table(rows: list[tuple[str, dict]]) -> str:
    lines = [f"{'loader':48s} {'samples/s':>10s} {'1st epoch':>10s}"]
    lines += [f"{name:48s} {r['samples_per_s']:10d} {r['first_epoch']:10d}" for name, r in rows]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="folder with dense.h5 (default: generate one)")
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--batch-size", type=int, default=64)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.data
        if folder is None:
            from ndiv_data.generate import GenerateRequest, generate

            folder = Path(tmp)
            generate(GenerateRequest("ball", folder, n=600, dense_n=10_000, image_size=64))
        path = folder / "dense.h5"
        figures = run_all(path, args.batch_size, args.epochs)
    print(table([(k, v) for k, v in figures["rates"].items()]))
    for workers in (0, 2):
        print(f"lazy / in-RAM, {workers} workers: {figures[f'ratio_{workers}_workers']:.2f}")
    print(f"cache_bytes chosen by this run (first pass; 0 = direct chunk reads): {figures['chosen_cache_bytes']} "
          f"(the default: {figures['default_cache_bytes']}); load average {figures['load_average']} on {figures['cpus']} CPUs")
    print(json.dumps(figures))


def run_all(path: Path, batch_size: int, epochs: int) -> dict:
    import ndiv_data

    with ndiv_data.open(path) as ds:
        rows, shape = ds.info.num_samples, ds["next_image"].shape[1:]
    rates = {}
    for workers in (0, 2):  # contenders take turns epoch by epoch: each ratio sees one machine load
        names = [f"torch {workers} workers, lazy (direct chunks)", f"torch {workers} workers, lazy (h5py decode)",
                 f"torch {workers} workers, in RAM"]
        found = rates_of(torch_epoch(path, workers, batch_size), torch_epoch(path, workers, batch_size, direct=False),
                         torch_epoch(path, workers, batch_size, in_memory=True), epochs=epochs)
        rates.update(zip(names, found))
    # Chunk caches serve h5py's reads only; judged on the first pass (nothing cached yet, as for any
    # file larger than the cache), the least RAM within 10% of the fastest.
    # One after another, each closed before the next: HDF5 shares an open dataset's chunk cache
    # between all handles of the file in a process, so caches run side by side would be one cache.
    first_pass = {0: rates["torch 0 workers, lazy (direct chunks)"]["first_epoch"]}
    for cache in CACHES[1:]:
        epoch = torch_epoch(path, 0, batch_size, cache_bytes=cache)
        rates[f"torch 0 workers, h5py decode, cache {cache // MIB} MiB"] = rate(epoch, epochs)
        first_pass[cache] = rates[f"torch 0 workers, h5py decode, cache {cache // MIB} MiB"]["first_epoch"]
        epoch.loader.dataset.reader.close()
    best = max(first_pass.values())
    chosen = next(c for c in CACHES if first_pass[c] >= 0.9 * best)
    rates["jax, numpy batches (float32 images)"] = jax_rate(path, batch_size, epochs, on_device=False)
    rates["jax, prefetch_to_device (float32 images)"] = jax_rate(path, batch_size, epochs, on_device=True)
    rates["tf.data, from_generator (lazy)"] = tf_rate(path, batch_size, epochs, in_memory=False)
    rates["tf.data, from_tensor_slices (in RAM)"] = tf_rate(path, batch_size, epochs, in_memory=True)
    ratio = {w: rates[f"torch {w} workers, lazy (direct chunks)"]["samples_per_s"] / rates[f"torch {w} workers, in RAM"]["samples_per_s"]
             for w in (0, 2)}
    return {
        "file": {"rows": rows, "image_shape": list(shape), "size_bytes": os.path.getsize(path)},
        "batch_size": batch_size,
        "epochs": epochs,
        "fields": list(FIELDS),
        "cpus": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "rates": rates,
        "ratio_0_workers": round(ratio[0], 3),
        "ratio_2_workers": round(ratio[2], 3),
        "target_ratio_2_workers": 0.5,
        "chosen_cache_bytes": chosen,
        "default_cache_bytes": DEFAULT_CACHE_BYTES,
    }


if __name__ == "__main__":
    main()
