"""The training loop, top to bottom. Stage 1 trains the state autoencoder; its encoder is then
frozen and the features of every state and next state are cached; stage 2 trains the generative
model (ndiv / gan: one D then one G update per step; vae: one cVAE update) and the forward dynamics
F jointly, F on the same real rows the step drew; a run with `f_from` takes a finished run's F instead and
trains none (train/f_from.py). docs/training.md gives the reasons.
"""
from __future__ import annotations

import math
import time
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import torch

from ndiv_data.errors import NdivError
from ndiv_data.io.signals import raise_pending
from ndiv_train.train import distributed as ddp
from ndiv_train.train.checkpoint import latest_checkpoint, load_checkpoint, restore, save_checkpoint, state_of
from ndiv_train.train.data import TrainingData
from ndiv_train.train.f_from import f_source, load_f
from ndiv_train.models import Sizes, build_models, update_ema, use_encoder_readout
from ndiv_train.train.runlog import RunLog, format_losses, progress_bar
from ndiv_train.train.runs import RunPlan, run_folder, write_run_files
from ndiv_train.train.steps import (ae_step, cache_features, draw_batches, dynamics_step, f_encoder_step, gan_step, unwrap,
                                    vae_step)


@dataclass(frozen=True)
class FitResult:
    run_dir: Path
    steps: int
    seconds: float
    last_losses: dict
    checkpoint: Path | None
    models: torch.nn.ModuleDict | None = None  # the trained networks (None after a spawned DDP run)


def adam(params, lr: float, betas=(0.9, 0.999)) -> torch.optim.Adam:
    """Adam with its multi-tensor update (foreach): the same numbers as the per-tensor loop, bit for bit
    (checked on a ball fit's every weight and moment), in fewer kernel launches."""
    return torch.optim.Adam(params, lr=lr, betas=betas, foreach=True)


def make_optimizers(cfg, nets) -> dict:
    gan_betas = (cfg.beta1, cfg.beta2)
    gen_params = list(nets["gen"].parameters()) + (list(nets["post"].parameters()) if "post" in nets else [])
    stage1 = [p for name in ("ae", "ae_head", "f_enc") if name in nets for p in nets[name].parameters()]
    opts = {
        "ae": adam(stage1, cfg.lr_ae),
        "gen": adam(gen_params, cfg.lr_g, gan_betas),
        "dyn": adam(nets["dyn"].parameters(), cfg.lr_f),
    }
    if "disc" in nets:
        opts["disc"] = adam(nets["disc"].parameters(), cfg.lr_d, gan_betas)
    return opts


def set_lr(cfg, opts, factor: float) -> None:
    """lr_g, lr_d, lr_f times `factor` (the lr_decay schedule; stateless, so a resume continues it)."""
    base = {"gen": cfg.lr_g, "disc": cfg.lr_d, "dyn": cfg.lr_f}
    for name, lr in base.items():
        if name in opts:
            for group in opts[name].param_groups:
                group["lr"] = lr * factor


class _Inline:
    """submit(fn, ...) that runs fn at once: the step's F update on the loop's own thread."""

    def submit(self, fn, *args):
        done = Future()
        done.set_result(fn(*args))
        return done


@contextmanager
def side_thread(cfg, ctx):
    """Where F's update runs: a second thread beside the GAN or cVAE update (f_thread, a CPU run in one
    process: a second core, and the same numbers, since F shares no tensor it writes with them), or
    inline (GPU runs, whose kernels queue on one stream anyway, and DDP runs, whose gradient all-reduces
    must come in the same order on every rank)."""
    if not (cfg.f_thread and ctx.device == "cpu" and ctx.world == 1):
        yield _Inline()
        return
    # torch's intra-op thread count is per thread (OpenMP): the new thread takes the run's, not the default
    with ThreadPoolExecutor(1, "ndiv-f", initializer=torch.set_num_threads, initargs=(cfg.cpu_threads,)) as pool:
        yield pool


def payload(cfg, data, nets, opts, rng_states, elapsed: float) -> dict:
    return state_of(nets, opts) | {
        "config": cfg.to_dict(),
        "rng": rng_states,
        "elapsed_s": elapsed,
        "state_mean": data.state_norm.mean.cpu(),
        "state_std": data.state_norm.std.cpu(),
    }


def train_loop(plan: RunPlan, ctx: ddp.Context, progress: bool = True) -> FitResult:
    cfg = plan.cfg
    if ctx.device == "cpu":
        torch.set_num_threads(cfg.cpu_threads)  # measured: 1 thread is 2-20x faster here (docs/training.md)
    data = TrainingData(plan.data_path, ctx.device, plan.info)
    sizes = Sizes.of(data.info)
    nets = build_models(cfg, sizes).to(ctx.device)
    if cfg.dynamics != "direct":
        nets["dyn"].set_scales(data.state_norm.mean, data.state_norm.std, data.states_state[data.state_index],
                               data.next_state)
    start, elapsed, last = 0, 0.0, latest_checkpoint(plan.run_dir) if plan.resume else None
    if cfg.f_from and last is None:  # a new run taking a finished run's F, checked by fit() (a resumed one has
        load_f(nets, latest_checkpoint(Path(cfg.f_from)), ctx.device)  # it in its own checkpoint)
    opts = make_optimizers(cfg, nets)
    gen = torch.Generator().manual_seed(cfg.seed * 7919 + ctx.rank)  # this rank's batches and latents
    if last is not None:
        saved = load_checkpoint(last, ctx.device)
        restore(saved, nets, opts)
        if len(saved["rng"]) != ctx.world:
            raise NdivError(f"{last} was written by {len(saved['rng'])} processes; resume it with --nproc {len(saved['rng'])}")
        gen.set_state(saved["rng"][ctx.rank])
        start, elapsed = int(saved["step"]), float(saved["elapsed_s"])
    trained = {name: ddp.wrap(net, ctx) for name, net in nets.items()}
    log = RunLog(plan.run_dir, start if plan.resume else None) if ctx.is_main else None
    feats, losses, t0 = None, {}, time.perf_counter() - elapsed
    with progress_bar(progress and ctx.is_main) as bar, side_thread(cfg, ctx) as side:
        task = bar.add_task("train", total=cfg.total_steps, completed=start, losses="")
        for step in range(start, cfg.total_steps):
            raise_pending()  # an interrupt whose raise a finalizer swallowed ends the fit here
            if step < cfg.ae_steps:
                stage, out = "ae", ae_step(cfg, data, trained, opts, gen)
            elif step < cfg.stage1_steps:  # F's encoder alone (nothing to do when F is taken from f_from)
                stage, out = "f_enc", {} if cfg.f_from else f_encoder_step(cfg, data, trained, opts, step)
            else:
                if feats is None:  # stage boundary, or a resume inside stage 2: same encoder, same features
                    feats = cache_features(cfg, data, unwrap(nets["ae"]), unwrap(nets["f_enc"]) if "f_enc" in nets else None)
                    if cfg.f_readout == "encoder":
                        use_encoder_readout(nets)
                stage, now = cfg.method, cfg.at_step(step)  # now: N and ndiv_lambda of this step (samples_start)
                set_lr(cfg, opts, cfg.lr_factor(step))
                batches = draw_batches(now, data, feats, gen)
                f_on = not cfg.f_from and (not cfg.f_steps or step < cfg.stage1_steps + cfg.f_steps)  # F's length
                f_update = (side.submit(dynamics_step, now, data, feats, trained, opts, batches[-1].rows)
                            if f_on else None)
                out = (vae_step if cfg.method == "vae" else gan_step)(now, trained, opts, batches)
                out |= f_update.result() if f_on else {}
                if "gen_ema" in nets:
                    update_ema(nets["gen_ema"], nets["gen"], cfg.ema_decay(step))
            losses = {k: float(v) for k, v in out.items()}
            finite = all(math.isfinite(v) for v in losses.values())
            if not ddp.all_ok(finite, ctx):
                good = latest_checkpoint(plan.run_dir)
                bad = ", ".join(f"{k}={v}" for k, v in losses.items()) or "on another rank"
                kept = f"the last good checkpoint is {good}" if good else "no checkpoint was written yet"
                raise NdivError(f"training stopped at step {step + 1}: a loss is not finite ({bad}); {kept}")
            done = step + 1
            if ctx.is_main:
                bar.update(task, completed=done, description=stage, losses=format_losses(losses))
                if done % cfg.log_every == 0 or done == cfg.total_steps or done in (cfg.ae_steps, cfg.stage1_steps):
                    log.write(done, stage, time.perf_counter() - t0, losses)
            if done % cfg.checkpoint_every == 0 or done == cfg.total_steps:
                rng = ddp.gather(gen.get_state(), ctx)
                if ctx.is_main:
                    save_checkpoint(plan.run_dir, done, payload(cfg, data, nets, opts, rng, time.perf_counter() - t0),
                                    cfg.keep_checkpoints)
    if log:
        log.close()
    return FitResult(plan.run_dir, cfg.total_steps - start, time.perf_counter() - t0 - elapsed, losses,
                     latest_checkpoint(plan.run_dir), nets)


def _worker(rank: int, world: int, plan: RunPlan, progress: bool) -> None:
    with ddp.spawned_rank(rank, world, plan.cfg.device) as ctx:
        train_loop(plan, ctx, progress)


def fit(plan: RunPlan, nproc: int = 1, progress: bool = True) -> FitResult:
    """Train the plan's run: in this process, in `nproc` spawned DDP processes, or as one torchrun rank."""
    if nproc < 1:
        raise NdivError(f"--nproc must be at least 1, got {nproc}")
    if plan.cfg.f_from and not plan.resume:  # here, or on every torchrun rank, before anything is written:
        f_source(plan.cfg, plan.data_path)  # a wrong source is one line and no run folder
    if ddp.launched_by_torchrun():
        ctx = ddp.init_from_env(plan.cfg.device)  # a rendezvous: every rank planned before rank 0 writes
        try:
            plan = ddp.broadcast(plan, ctx)
            if ctx.is_main:
                write_run_files(plan)
            ddp.barrier(ctx)
            result = train_loop(plan, ctx, progress)
            ddp.barrier(ctx)  # leave together: see ddp.finish
            return result
        finally:
            ddp.shutdown()
    ddp.rank_device(plan.cfg.device, 0)  # a missing GPU is a clear error here, not in a child process
    ranks: list[int] = []  # the spawned ranks' pids (rank 0 writes the TensorBoard log)
    with run_folder(plan, writers=ranks):  # locked; a new run that fails before its first checkpoint leaves no folder
        if nproc == 1:
            return train_loop(plan, ddp.Context(0, 1, ddp.rank_device(plan.cfg.device, 0)), progress)
        t0 = time.perf_counter()
        ddp.spawn(_worker, nproc, (plan, progress), pids=ranks)
        return FitResult(plan.run_dir, plan.cfg.total_steps, time.perf_counter() - t0, {},
                         latest_checkpoint(plan.run_dir))
