"""`f_from = RUN`: take the forward model F of a finished run instead of training it again.

F is the same model whichever generative model a run fits. With its own encoder (`f_encoder = "state"`)
it reads the state image through that encoder, trained in stage 1 from a stream seeded by (seed, step),
and it predicts the next state and the autoencoder's next-image feature. The autoencoder trains on the
run's first random draws, so it is the same network for every method of one seed. So the rows of one
seed can share one F: the reproduction trains it inside the ndiv fit and hands it to the cVAE and the
cGAN of that seed (scripts/reproduce.py), whose fits then skip F's encoder and F's updates (on rope,
more than half of a fit's time: docs/results.md, "The run").

The run that takes F has G, D, the cVAE and the autoencoder it would have without `f_from`, tensor for
tensor: F draws no random numbers from the run's generator, and its nets are still built (then
overwritten), so the nets built after them start from the same weights (tests/test_fit.py). Its F is
the source's, so its checkpoints hold that F and every reader of the run (evaluate, sample, plan) uses it.
"""
from __future__ import annotations

from pathlib import Path

from ndiv_data.errors import NdivError
from ndiv_train.train.checkpoint import PATTERN, latest_checkpoint, load_checkpoint
from ndiv_train.train.config import config_from_dict
from ndiv_train.train.runs import read_json_object, read_run_json

# what F is and what it reads: the autoencoder's fields and the seed (F predicts its next-image feature), F's
# own fields (architecture, input, how it was trained: the config then says what the run's F is)
F_FIELDS = ("seed", "state_encoder", "feature_dim", "hidden", "ae_steps", "ae_batch", "lr_ae", "ae_state_weight",
            "f_encoder", "f_encoder_steps", "f_feature_dim", "f_coords", "f_readout", "f_motion_state", "f_steps",
            "f_symmetry", "f_chain_dilated", "f_samples_per_state", "dynamics", "lr_f")
F_NETS = ("dyn", "f_enc")  # F and its own encoder


def f_source(cfg, data_path: Path) -> Path:
    """The checkpoint F is taken from: the last one of run `cfg.f_from`, which must be finished and trained
    on the same file with the same F_FIELDS; one NdivError line otherwise."""
    source = Path(cfg.f_from)
    if cfg.f_encoder != "state":
        raise NdivError("f_from takes F with its own encoder: it needs f_encoder = state (F reading the "
                        "autoencoder's feature is tied to that run's generative model)")
    try:
        body = read_run_json(source)
    except NdivError as exc:
        raise NdivError(f"f_from: {exc}") from None
    if Path(body["data"]).resolve() != Path(data_path).resolve():
        raise NdivError(f"f_from {source} was trained on {body['data']}, not on {Path(data_path).resolve()}")
    theirs = config_from_dict(read_json_object(source / "config.json", "config.json"), f"{source}/config.json")
    differ = [f"{k} ({getattr(theirs, k)!r} there, {getattr(cfg, k)!r} here)" for k in F_FIELDS
              if getattr(theirs, k) != getattr(cfg, k)]
    if differ:
        raise NdivError(f"f_from {source} has another F: {', '.join(differ)}")
    if theirs.f_from:
        raise NdivError(f"f_from {source} took its own F from {theirs.f_from}: name that run instead")
    last = latest_checkpoint(source)
    step = int(PATTERN.search(last.name).group(1)) if last else 0  # the file's name holds its step
    if step < theirs.total_steps:
        raise NdivError(f"f_from {source} is not finished (step {step} of {theirs.total_steps}): F is taken "
                        f"from a finished run")
    return last


def load_f(nets, checkpoint: Path, device: str) -> None:
    """Overwrite the run's F nets with the source checkpoint's."""
    saved = load_checkpoint(checkpoint, device)["models"]
    for name in F_NETS:
        if name in nets:
            nets[name].load_state_dict(saved[name])
