"""Where a stage-2 step of a preset goes: the GAN update (D then G), F's update, G's moving average,
and inside the GAN update the ndiv loss with its backward, for each ndiv_kernel side by side.

    .venv/bin/python benchmarks/profile_step.py [--data data/ball/sparse.h5] [--preset ball/ndiv] [--threads 1]
        [--compile]

The steps are train/steps.py's own, on the preset's nets (freshly initialised: a step's cost does not
depend on the weights) and the file's cached features. Each part is the best of --repeats timed blocks
of --steps steps. The ndiv loss alone is timed on the step's shapes (the states drawn, N samples).
The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from timing import best_time  # noqa: E402
from ndiv_train.models import Sizes, build_models, draw_latents, update_ema  # noqa: E402
from ndiv_train.train import losses  # noqa: E402
from ndiv_train.train.config import TrainConfig, apply_overrides, load_config_file  # noqa: E402
from ndiv_train.train.data import TrainingData, open_training_file  # noqa: E402
from ndiv_train.train.fit import make_optimizers  # noqa: E402
from ndiv_train.train.presets import preset_path  # noqa: E402
from ndiv_train.train.steps import cache_features, draw_batches, dynamics_step, gan_step  # noqa: E402


def profile(data_path: Path, preset: str, kernel: str, steps: int, repeats: int, compiled: bool = False) -> dict:
    """ms per step of each part, for the preset with `kernel` as its ndiv_kernel (with `compiled`, G's and
    D's networks through torch.compile; its first step, the compilation, is reported apart)."""
    cfg = apply_overrides(TrainConfig(), load_config_file(preset_path(*preset.split("/", 1))), preset)
    cfg = apply_overrides(cfg, {"ndiv_kernel": kernel}, "profile").check()
    data = TrainingData(data_path, "cpu", open_training_file(data_path))
    nets = build_models(cfg, Sizes.of(data.info))
    opts = make_optimizers(cfg, nets)
    if compiled:
        nets["gen"].net, nets["disc"].net = torch.compile(nets["gen"].net), torch.compile(nets["disc"].net)
    feats = cache_features(cfg, data, nets["ae"])
    gen = torch.Generator().manual_seed(0)
    rows = {}

    def gan():
        batches = draw_batches(cfg, data, feats, gen)
        rows["last"] = batches[-1].rows
        gan_step(cfg, nets, opts, batches)

    def dyn():
        dynamics_step(cfg, data, feats, nets, opts, rows["last"])

    def ema():
        update_ema(nets["gen_ema"], nets["gen"], cfg.ema)

    k, _ = data.draw_states(cfg.states_per_step, gen)
    z = draw_latents(cfg.method, (len(k), cfg.samples_per_state, cfg.latent_dim), gen, "cpu", cfg.latent_codes)
    a = torch.randn(len(k), cfg.samples_per_state, data.info.action_dim).requires_grad_()
    ndiv = losses.ndiv_loss_fused if kernel == "fused" else losses.ndiv_loss

    def loss():
        ndiv(z, a, cfg.ndiv_alpha).backward()

    parts = {"gan update (D, then G)": gan, "  of which the ndiv loss and its backward": loss,
             "F update": dyn, "G's moving average": ema}
    first = time.perf_counter()
    gan()  # warm up every part once (and compile)
    out = {"first GAN update (compiles with --compile)": 1000 * (time.perf_counter() - first)}
    for name, fn in parts.items():
        fn()
        out[name] = 1000 * best_time(lambda: [fn() for _ in range(steps)], repeats) / steps
    out["step"] = out["gan update (D, then G)"] + out["F update"] + out["G's moving average"]
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT / "data" / "ball" / "sparse.h5")
    parser.add_argument("--preset", default="ball/ndiv")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=50, help="steps per timed block")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--compile", action="store_true",
                        help="also the fused kernel with G and D through torch.compile")
    args = parser.parse_args(argv)
    if not args.data.exists():
        sys.exit(f"profile_step: error: no {args.data} (run `ndiv-data generate ball` first, or pass --data)")
    torch.set_num_threads(args.threads)
    kernels = ("autograd", "fused")
    result = {k: profile(args.data, args.preset, k, args.steps, args.repeats) for k in kernels}
    if args.compile:
        result["compiled"] = profile(args.data, args.preset, "fused", args.steps, args.repeats, compiled=True)
    print(f"{args.preset} on {args.data}, {args.threads} thread(s), ms per stage-2 step (best of {args.repeats} x {args.steps})")
    print(f"{'part':<44}" + "".join(f"{k:>10}" for k in result) + f"{'ratio':>8}")
    for part in result["fused"]:
        a, f = result["autograd"][part], result["fused"][part]
        extra = f"{result['compiled'][part]:>10.2f}" if args.compile else ""
        print(f"{part:<44}{a:>10.2f}{f:>10.2f}{extra}{a / f:>8.2f}")
    print(json.dumps({"preset": args.preset, "threads": args.threads, "ms_per_step": result}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
