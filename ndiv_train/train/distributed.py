"""DistributedDataParallel plumbing: `--nproc N` spawns N local processes, torchrun is detected.

gloo on the CPU, nccl on CUDA (one GPU per rank). Every rank draws its own batches (its generator
is seeded with seed and rank); DDP averages the gradients; only rank 0 writes files and prints.
"""
from __future__ import annotations

import os
import socket
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel

from ndiv_data.errors import NdivError


@dataclass(frozen=True)
class Context:
    rank: int = 0
    world: int = 1
    device: str = "cpu"

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def launched_by_torchrun() -> bool:
    return int(os.environ.get("WORLD_SIZE", "1")) > 1 and "RANK" in os.environ


def rank_device(device: str, local_rank: int) -> str:
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise NdivError("--device cuda was asked for, but torch sees no GPU here (use --device cpu)")
        return f"cuda:{local_rank % torch.cuda.device_count()}" if device == "cuda" else device
    return device


def init(rank: int, world: int, device: str, local_rank: int | None = None) -> Context:
    """Join the process group (MASTER_ADDR/PORT from the environment) and pick this rank's device."""
    dev = rank_device(device, rank if local_rank is None else local_rank)
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if dev.startswith("cuda") else "gloo"
        if dev.startswith("cuda"):
            torch.cuda.set_device(dev)
        dist.init_process_group(backend, rank=rank, world_size=world)
    return Context(rank, world, dev)


def init_from_env(device: str) -> Context:
    return init(int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"]), device, int(os.environ.get("LOCAL_RANK", 0)))


def wrap(net, ctx: Context):
    """DDP around a network with trainable parameters; single-process runs, and a network with none
    (G's moving average), get the network itself."""
    if ctx.world == 1 or not any(p.requires_grad for p in net.parameters()):
        return net
    ids = [torch.device(ctx.device).index] if ctx.device.startswith("cuda") else None
    return DistributedDataParallel(net, device_ids=ids)


def all_ok(ok: bool, ctx: Context) -> bool:
    """True only when every rank is ok (so a NaN on one rank stops all of them together)."""
    if ctx.world == 1:
        return ok
    flag = torch.tensor([1 if ok else 0], device=ctx.device if ctx.device.startswith("cuda") else "cpu")
    dist.all_reduce(flag, op=dist.ReduceOp.MIN)
    return bool(flag.item())


def gather(obj, ctx: Context) -> list:
    if ctx.world == 1:
        return [obj]
    out = [None] * ctx.world
    dist.all_gather_object(out, obj)
    return out


def broadcast(obj, ctx: Context):
    """rank 0's `obj` on every rank."""
    if ctx.world == 1:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def barrier(ctx: Context) -> None:
    if ctx.world > 1:
        dist.barrier()


def shutdown() -> None:
    """Leave the process group (after an error too; a rank whose work succeeded calls `finish`)."""
    if dist.is_initialized():
        dist.destroy_process_group()


def finish(ctx: Context) -> None:
    """End a spawned rank whose work succeeded: wait for the others, leave the group, and exit the
    process without the interpreter's teardown.

    Tearing gloo down while another rank still works (rank 0 writing its last checkpoint), or letting
    its native threads meet the interpreter's exit, aborted a rank now and then ("terminate called
    without an active exception", SIGABRT: ~1 in 8 test runs with neither guard; once in a CI run with
    the barrier alone). Every file is closed by now, so skipping the teardown loses nothing.
    """
    barrier(ctx)
    shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


@contextmanager
def spawned_rank(rank: int, world: int, device: str):
    """The body of a spawned rank: join the group, run the work, then `finish` after success, or
    leave the group and re-raise after an error (spawn reports it)."""
    ctx = init(rank, world, device)
    try:
        yield ctx
    except BaseException:
        shutdown()
        raise
    finish(ctx)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(processes, grace: float = 10.0) -> None:
    """SIGTERM the ranks still running, then SIGKILL those that outlive `grace` seconds; an interrupt
    while waiting (a second Ctrl-C) cuts the grace short: the ranks are killed and this returns."""
    for p in processes:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + grace
    try:  # in short slices: the kernel may hand a Ctrl-C to another thread, which does not wake a long join
        while any(p.is_alive() for p in processes) and time.monotonic() < deadline:
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    for p in processes:
        if p.is_alive():
            p.kill()
            p.join()


def spawn(fn, nproc: int, args: tuple, pids: list[int] | None = None) -> None:
    """Run fn(rank, nproc, *args) in nproc local processes; a child's NdivError comes back as one line.
    `pids`, where given, receives the ranks' process ids as soon as they start.

    The ranks never outlive this call: an interrupt or any error here stops them before it propagates.
    torch's spawn alone leaves them running when its caller is interrupted: rank 0 goes on writing into a
    folder this process has given up, and this process waits for them at exit, its error line printed. A
    rank whose parent is killed outright gets SIGINT from Linux (torch's spawn asks for it)."""
    os.environ.setdefault("MASTER_ADDR", "127.0.0.1")
    os.environ["MASTER_PORT"] = str(free_port())
    context = torch.multiprocessing.start_processes(fn, args=(nproc, *args), nprocs=nproc, join=False,
                                                    start_method="spawn")
    if pids is not None:
        pids.extend(p.pid for p in context.processes)
    try:
        while not context.join():
            pass
    except torch.multiprocessing.ProcessRaisedException as exc:
        lines = [ln for ln in str(exc).strip().splitlines() if ln.strip()]
        last = lines[-1] if lines else "a training process failed"
        raise NdivError(last.split("NdivError: ", 1)[-1]) from None
    except torch.multiprocessing.ProcessExitedException as exc:
        raise NdivError(f"a training process died ({exc})") from None
    finally:
        _stop(context.processes)
