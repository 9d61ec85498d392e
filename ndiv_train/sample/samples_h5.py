"""`ndiv-train sample`: a run's actions and predicted next states for some states, as samples.h5.

The file follows specs/dataset.md's conventions: row-aligned arrays (`action` in physical units,
`state_index` into this file's `states/*`, `next_state` predicted through F, `latent`, and with
--images `next_image`), a copy of the states table, JSON root attributes, a sha256 per array, and an
atomic write (io/h5write.py: a full disk is one error line). Its `schema` is `ndiv.samples`
(not a dataset: no splits, no constraint).
"""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from ndiv_data.errors import NdivError
from ndiv_data.io import schema
from ndiv_data.io.checksums import array_sha256
from ndiv_data.io.h5write import write_h5
from ndiv_data.io.verify import verified_info
from ndiv_train.sample import load_run

SAMPLES_SCHEMA = "ndiv.samples"
SAMPLES_VERSION = "1.0.0"
MAX_SAMPLES = 10**8  # per state: beyond it the arrays outgrow any memory
MAX_SEED = 2**63 - 1  # stored as an int64 attribute


def parse_rows(text: str | None) -> list[int] | None:
    """'0,2,5' or '0-3' -> rows; None -> all states."""
    if not text:
        return None
    rows = []
    try:
        for part in text.split(","):
            lo, sep, hi = part.strip().partition("-")
            rows += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
    except ValueError:
        raise NdivError(f"--states expects rows like 0,2,5 or 0-3, got {text!r}") from None
    return rows


def sample_to_file(run_dir, out, n: int, data=None, states: str | None = None, seed: int = 0,
                   images: bool = False, device: str = "cpu") -> Path:
    """Write `n` samples per state of `data` (default: the run's training file) to `out`."""
    if not 0 < n <= MAX_SAMPLES:
        raise NdivError(f"--n must lie in [1, {MAX_SAMPLES}], got {n}")
    if not 0 <= seed <= MAX_SEED:
        raise NdivError(f"--seed must lie in [0, {MAX_SEED}], got {seed}")
    run = load_run(run_dir, device=device)
    source = Path(data) if data else run.data_path
    rows = parse_rows(states)
    found = verified_info(source)  # what `ndiv-data validate` accepts, sidecar included
    if found.state_layout != run.info.state_layout or found.task != run.info.task:
        raise NdivError(f"{source} is a {found.task} file with another state layout than this {run.info.task} run")
    s, img, ids = run.load_states(source, rows)
    rng = np.random.default_rng(seed)
    z = run.draw_latents(len(s), n, rng)
    actions = run.sample_actions(s, img, n, z=z, rng=rng)  # rng: a noisy-sampling run's conditioning noise
    arrays = {
        "action": run.denormalize(actions).reshape(-1, run.info.action_dim),
        "state_index": np.repeat(np.arange(len(s), dtype=np.int32), n),
        "next_state": run.predict_next_state(s, img, actions).reshape(-1, run.info.state_dim),
        "latent": z.reshape(-1, run.latent_dim),
        "states/id": ids.astype(np.int64),
        "states/state": s.astype(np.float32),
        "states/image": img,
    }
    if images:
        arrays["next_image"] = run.predict_next_image(s, img, actions).reshape(-1, *img.shape[1:])
    info = run.info
    attrs = {
        "schema": SAMPLES_SCHEMA, "schema_version": SAMPLES_VERSION, "kind": "samples", "task": info.task,
        "method": run.method, "run": str(Path(run_dir).resolve()), "checkpoint_step": run.step,
        "source": str(source.resolve()), "source_rows": json.dumps([int(r) for r in (rows or range(len(s)))]),
        "seed": seed, "num_states": len(s), "num_samples": len(s) * n, "samples_per_state": n,
        "latent_dim": run.latent_dim, "latent_prior": run.latent_prior,
        "action_names": json.dumps(list(info.action_names)), "action_units": json.dumps(list(info.action_units)),
        "action_low": info.action_low, "action_high": info.action_high,
        "state_layout": json.dumps(info.state_layout, sort_keys=True), "image_size": info.image_size,
    }
    return write_samples(Path(out), attrs, arrays)


def write_samples(path: Path, attrs: dict, arrays: dict) -> Path:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NdivError(f"cannot create folder {path.parent}: {exc.strerror}") from None

    def fill(f: h5py.File) -> None:
        f.attrs.update(attrs)
        for name, array in arrays.items():
            dset = f.create_dataset(name, data=array, **schema.storage_options(name, array.shape))
            dset.attrs[schema.CHECKSUM_ATTR] = array_sha256(array)

    write_h5(path, fill)  # written atomically: a full disk is one line (io/h5write.py)
    return path
