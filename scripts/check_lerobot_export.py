"""Load `ndiv-data export --to lerobot` with a real lerobot and compare every frame with the HDF5 rows.

    python scripts/check_lerobot_export.py [DATA_FOLDER]     # default: a small roller folder made here

Not part of `make test`: the released lerobot needs Python >= 3.12 (0.5 and later) or torch < 2.11 and
datasets < 5 (0.4.x), which the test environment does not have. It runs with lerobot 0.4.x installed
with `--no-deps` into a folder of its own beside the test environment's torch, datasets and pyarrow:

    pip download --no-deps -d /tmp/lrdl lerobot==0.4.4 torchvision==0.28.0
    pip install --no-deps --target /tmp/lr /tmp/lrdl/*.whl accelerate safetensors av
    PYTHONPATH=/tmp/lr python scripts/check_lerobot_export.py

(or in any environment where `import lerobot` works; then nothing else is needed). torchvision's
native operators are built against the CUDA torch and do not load beside the CPU torch; lerobot only
uses its Python transforms, so when the native library is absent this script declares the two operator
schemas that torchvision registers at import (nms, qnms) before importing it. Every value of every
frame is compared: the last line printed is one JSON object (frames checked, lerobot's version).
"""
from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def import_lerobot():
    import torch

    try:
        import torchvision  # noqa: F401
    except (RuntimeError, ImportError):
        for name in list(sys.modules):
            if name.startswith("torchvision"):
                del sys.modules[name]
        lib = torch.library.Library("torchvision", "DEF")
        for op in ("nms", "qnms"):
            lib.define(f"{op}(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
        import_lerobot.keep = lib  # the schemas live as long as the library object
    import lerobot
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return lerobot, LeRobotDataset


def check(folder: Path, out: Path) -> dict:
    import h5py

    from ndiv_data.export import export
    from ndiv_data.io.card import dataset_files

    lerobot, LeRobotDataset = import_lerobot()
    export(folder, "lerobot", out)
    checked = {}
    for h5 in dataset_files(folder):  # the files the export wrote, no shard or temporary file
        ds = LeRobotDataset(f"ndiv/{h5.stem}", root=out / h5.stem)
        with h5py.File(h5, "r") as f:
            order = (np.concatenate([f["splits/train"][()], f["splits/val"][()]]) if "splits" in f
                     else np.arange(f.attrs["num_samples"]))
            sidx = f["state_index"][()]
            states, images = f["states/state"][()], f["states/image"][()]
            assert ds.num_episodes == len(order) and len(ds) == 2 * len(order), (ds.num_episodes, len(ds))
            for episode, row in enumerate(order):
                first, second = ds[2 * episode], ds[2 * episode + 1]
                to_hwc = lambda t: np.round(t.numpy().transpose(1, 2, 0) * 255).astype(np.uint8)  # noqa: E731
                assert int(first["episode_index"]) == episode and int(first["ndiv.row"]) == row
                np.testing.assert_array_equal(first["observation.state"].numpy(), states[sidx[row]])
                np.testing.assert_array_equal(to_hwc(first["observation.image"]), images[sidx[row]])
                np.testing.assert_array_equal(first["action"].numpy(), f["action"][row])
                np.testing.assert_array_equal(second["observation.state"].numpy(), f["next_state"][row])
                np.testing.assert_array_equal(to_hwc(second["observation.image"]), f["next_image"][row])
                assert not bool(first["next.done"]) and bool(second["next.done"])
                assert float(second["timestamp"]) - float(first["timestamp"]) == 1.0 / ds.fps
                if "constraint" in f:
                    assert int(first["ndiv.component"]) == f["constraint/component"][row]
                assert first["task"].startswith(f.attrs["task"])
        # the standard way to ask for an outcome: delta_timestamps, one frame ahead
        ahead = LeRobotDataset(f"ndiv/{h5.stem}", root=out / h5.stem, delta_timestamps={"observation.state": [0.0, 1.0]})
        pair = ahead[0]["observation.state"].numpy()
        with h5py.File(h5, "r") as f:
            np.testing.assert_array_equal(pair[1], f["next_state"][order[0]])
        checked[h5.stem] = len(ds)
    return {"lerobot": lerobot.__version__, "frames_checked": checked}


def small_folder(tmp: Path) -> Path:
    from ndiv_data.generate import GenerateRequest, generate

    generate(GenerateRequest("roller", tmp / "data", n=150, dense_n=100, states=2, test_states=2, seed=5, image_size=16))
    return tmp / "data"


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(sys.argv[1]) if len(sys.argv) > 1 else small_folder(Path(tmp))
        result = check(folder, Path(tmp) / "lerobot")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
