"""DistributedDataParallel on the CPU: 2 gloo processes on tiny data keep identical weights, rank 0 writes."""
from __future__ import annotations

import hashlib
import multiprocessing
import signal
import threading
import time

import torch

from ndiv_train.train import distributed as ddp
from ndiv_train.train.checkpoint import list_checkpoints, load_checkpoint
from ndiv_train.train.fit import fit, train_loop
from ndiv_train.train.runs import plan_run, write_run_files
from tests.train_data import write_tiny

TINY = {"hidden": 16, "feature_dim": 4, "latent_dim": 2, "ae_batch": 4, "samples_per_state": 4,
        "ae_steps": 4, "steps": 8, "checkpoint_every": 6, "log_every": 2}


def _digest(nets) -> str:
    h = hashlib.sha256()
    for name, value in sorted(nets.state_dict().items()):
        h.update(name.encode() + value.detach().cpu().numpy().tobytes())
    return h.hexdigest()


def _worker(rank, world, plan, out_file):
    """Train as one rank, then compare every rank's weights (DDP must keep them identical)."""
    with ddp.spawned_rank(rank, world, "cpu") as ctx:
        result = train_loop(plan, ctx, progress=False)
        digests = ddp.gather(_digest(result.models), ctx)
        if rank == 0:
            out_file.write_text(" ".join(digests))


def test_two_gloo_processes_stay_in_sync_and_only_rank_0_writes(tmp_path):
    data = write_tiny(tmp_path / "sparse.h5", num_states=3, per_state=6, image_size=16)
    plan = plan_run(data, tmp_path / "run", False, TINY)
    write_run_files(plan)
    ddp.spawn(_worker, 2, (plan, tmp_path / "digests.txt"))
    digests = (tmp_path / "digests.txt").read_text().split()
    assert len(digests) == 2 and digests[0] == digests[1]
    saved = load_checkpoint(list_checkpoints(tmp_path / "run")[-1])
    assert saved["step"] == 12 and len(saved["rng"]) == 2  # both ranks' generators, for an exact resume
    assert not torch.equal(saved["rng"][0], saved["rng"][1])  # each rank drew its own batches
    assert [p.name for p in list_checkpoints(tmp_path / "run")] == ["step_0000006.pt", "step_0000012.pt"]
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 6  # the header and steps 2, 4, ..., 12, each written once (by rank 0)


def test_nproc_2_through_fit_differs_from_one_process(tmp_path):
    data = write_tiny(tmp_path / "sparse.h5", num_states=3, per_state=6, image_size=16)
    fit(plan_run(data, tmp_path / "two", False, TINY), nproc=2, progress=False)
    fit(plan_run(data, tmp_path / "one", False, TINY), progress=False)
    two = load_checkpoint(list_checkpoints(tmp_path / "two")[-1])["models"]["gen"]
    one = load_checkpoint(list_checkpoints(tmp_path / "one")[-1])["models"]["gen"]
    assert all(torch.isfinite(v).all() for v in two.values())
    assert any(not torch.equal(one[k], two[k]) for k in one)  # two ranks average two batches per step


def _deaf_to_sigterm(ready):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    ready.set()
    time.sleep(600)


def test_a_second_interrupt_while_ranks_stop_kills_them_at_once():
    """_stop gives a rank that ignores SIGTERM its grace; a second Ctrl-C inside it ends the wait: the rank
    is killed and _stop returns, where the interrupt used to escape with the rank still running."""
    mp = multiprocessing.get_context("spawn")
    ready = mp.Event()
    rank = mp.Process(target=_deaf_to_sigterm, args=(ready,))
    rank.start()
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)  # a background job inherits SIG_IGN
    try:
        assert ready.wait(60)
        # the Ctrl-C lands on another thread than the one waiting, as the kernel may deliver it: the hardest case
        threading.Timer(1.0, lambda: signal.pthread_kill(threading.get_ident(), signal.SIGINT)).start()
        began, escaped = time.monotonic(), False
        try:
            ddp._stop([rank], grace=120.0)
        except KeyboardInterrupt:
            escaped = True
        assert not escaped and not rank.is_alive() and rank.exitcode == -signal.SIGKILL
        assert time.monotonic() - began < 30
    finally:
        signal.signal(signal.SIGINT, inherited)
        if rank.is_alive():
            rank.kill()
            rank.join()
