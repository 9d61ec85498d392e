"""The training configuration: one flat dataclass, saved with every run as config.json.

Every field can be set from a JSON or TOML file (`--config FILE`) or on the command line
(`--set name=value`); an unknown name or a wrong type is a one-line NdivError, never a silent default.
The defaults were measured on the ball task (benchmarks/train_ball_sweep.py; docs/training.md, "What the
tuning measured": lr 3e-4 with 16,000 steps, G's moving average); the per-task settings of Table 1 are
the presets in ndiv_train/presets/ (train/presets.py).
"""
from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path

from ndiv_data.errors import NdivError
from ndiv_data.io.atomic import write_text_atomic

METHODS = ("ndiv", "gan", "vae", "msgan")
STATE_ENCODERS = ("conv", "mlp")
LR_DECAYS = ("none", "linear")
DYNAMICS = ("direct", "residual", "residual_local", "residual_action", "residual_chain")
F_ENCODERS = ("shared", "state")
F_READOUTS = ("own", "encoder")
F_MOTION_STATES = ("read", "true")
NDIV_KERNELS = ("fused", "autograd")
CONDITIONS = ("state", "none")
REAL_ROWS = ("state", "pooled")
MAX_INT = 2**31 - 1  # every int field (steps, sizes, seed) fits the 32-bit counters and seeds it feeds


@dataclass
class TrainConfig:
    method: str = "ndiv"  # ndiv | gan (ndiv without the ndiv term) | vae (conditional VAE) | msgan (mode seeking)
    seed: int = 0
    device: str = "cpu"
    cpu_threads: int = 1  # torch intra-op threads on the CPU: these nets are small, threads cost more than they give
    f_thread: bool = True  # a CPU run in one process updates F on a second thread beside G and D: a second core,
    # the same numbers (train/fit.py, side_thread)
    # stage 1: state autoencoder; stage 2: generative model and forward dynamics, jointly
    ae_steps: int = 300
    steps: int = 16000
    state_encoder: str = "conv"  # conv: the state image; mlp: the low-dimensional state vector
    feature_dim: int = 16
    ae_state_weight: float = 0.0  # > 0: stage 1 also regresses the true state from the feature (a head, then dropped),
    # weighted so against the reconstruction: the feature then encodes the object's pose (docs/training.md)
    latent_dim: int = 4  # continuous latent dims: U(0,1) for the GANs, N(0, I) for the cVAE
    latent_codes: int = 0  # K > 0 appends a one-hot code drawn uniformly from K (a discrete latent part; GANs only)
    hidden: int = 128
    ae_batch: int = 32
    states_per_step: int = 8  # states drawn per step (fewer when the file has fewer)
    samples_per_state: int = 32  # N latents (and N real actions) per state and step
    samples_start: int = 0  # > 0: N is this over the first samples_start_until of stage 2, then samples_per_state,
    # with ndiv_lambda scaled by samples_start / samples_per_state meanwhile (the ndiv term's pull falls like 1/N):
    # a cheaper step while the lr is high (docs/training.md); 0: N = samples_per_state throughout
    samples_start_until: float = 0.0  # the fraction of stage 2 that draws samples_start
    f_samples_per_state: int = 32  # F's rows per state and step: the first of the step's N real rows (all when N is less)
    f_encoder: str = "shared"  # shared: F reads the autoencoder's feature, as G and D do; state: F has its own image
    # encoder, trained in stage 1 to regress the true state (conv runs only; models/autoencoder.py, docs/training.md)
    f_encoder_steps: int = 0  # with f_encoder = state, stage 1 lasts max(ae_steps, this): the autoencoder trains in
    # its first ae_steps, F's encoder throughout (its extra steps draw from a stream of their own, so G and D see
    # the same random numbers as without them)
    f_feature_dim: int = 0  # with f_encoder = state, the width of F's own feature (0: feature_dim): a rope's 80-d
    # state reads out of 16 numbers no better than ~4 cm (docs/results.md)
    f_coords: bool = False  # with f_encoder = state, F's encoder also sees each pixel's coordinates (CoordConv):
    # a read-out of where things are, which plain strided convolutions learn slowly (docs/results.md)
    f_readout: str = "own"  # where a residual F reads the current state: own: its read-out MLP, trained in stage 2 on
    # the images whose state the file gives with a push (the training states and next states); encoder: F's own
    # encoder's stage-1 head (f_encoder = state), trained on every image, image-only states too, and frozen after
    f_motion_state: str = "read"  # the current state a residual F's motion is trained from: read: its read-out of
    # the image, as F predicts from an image; true: the file's state, as F predicts when the state is given (the
    # read-out still trains as f_readout says; docs/planning.md)
    f_steps: int = 0  # > 0: F (and its read-out) train in the first f_steps stage-2 steps only, then stay as they are;
    # F draws no random numbers, so G, D and the cVAE are the same either way (0: every step)
    f_symmetry: bool = False  # with dynamics = residual_chain and f_motion_state = true, F's chain motion also
    # trains on each push mirrored, reversed and both, which a rope's physics obeys (models/dynamics.py,
    # chain_symmetries): 600 pushes teach it as 2,400
    f_chain_dilated: bool = False  # residual_chain's convolutions dilated 1, 2, 4: each point sees 28 points each
    # way along the chain instead of 12, at the same cost
    f_from: str = ""  # a finished run whose F (and F's own encoder) this run takes instead of training its own: the
    # same data, seed and F fields; stage 1 then trains the autoencoder alone and stage 2 updates no F (train/f_from.py)
    dynamics: str = "direct"  # direct: F maps (feature, action) to the next state; residual: F adds the predicted
    # motion (in the object's frame where the state has a pose) to the current state read from the feature;
    # residual_local: residual, and a chain's points (the rope's) each move in their own tangent/normal frame;
    # residual_action: the same, the motion predicted from the action alone (a rigid object's, in its frame; models/dynamics.py)
    # residual_chain: residual, each point of a chain pushed at a point moving as 1-D convolutions along the chain
    # (the same weights at every point) predict it, in the contact's frame
    lr_ae: float = 1e-3
    lr_g: float = 3e-4
    lr_d: float = 3e-4
    lr_f: float = 3e-4
    lr_decay: str = "none"  # none | linear: the lr of G, D and F falls linearly to 0 over stage 2
    lr_decay_start: float = 0.0  # linear: the fraction of stage 2 the lr stays constant before it falls
    d_action_scale: float = 1.0  # D sees this times the action: spectral norm bounds D's slope in the action by it
    d_steps: int = 1  # discriminator updates per generator update (ndiv, gan, msgan)
    ema: float = 0.999  # > 0: sample from an exponential moving average of G's weights with this decay
    beta1: float = 0.0  # Adam betas of G, D and the cVAE; at 0.5 the ball cGAN's D died (docs/training.md)
    beta2: float = 0.999
    ndiv_lambda: float = 10.0  # weight of the ndiv term in the generator loss
    ndiv_alpha: float = 0.8
    ndiv_kernel: str = "fused"  # fused: the ndiv loss with its gradient written out (train/losses.py), a ball step
    # 1.7x faster at N = 512 here; autograd: the reference formula through autograd (equal to ~1e-6, not bit-identical)
    ms_lambda: float = 1.0  # msgan: weight of the mode-seeking term (Mao et al. use 1)
    kl_weight: float = 0.05  # cVAE: squared error summed over action dims + kl_weight * KL
    condition: str = "state"  # state: G, D and the cVAE read the state feature; none: they read zeros, a
    # state-blind model of the pooled training actions (a reference for what conditioning gains on unseen
    # states; F still reads the state)
    real_rows: str = "state"  # state: each drawn state's N real actions come from its own rows; pooled (with
    # condition = none): from every training row, so a state-blind model with states_per_step = 1 and a large N
    # fits the pooled actions as ball's ndiv fits its one state's
    cond_noise: float = 0.0  # > 0: N(0, std^2) noise on the state feature G, D and the cVAE are conditioned on
    # in training (the features are layer-normalised: unit variance per dim), so nearby states share their
    # actions: a bandwidth of the conditional, for data with few actions per state (docs/training.md)
    sample_cond_noise: bool = False  # true: sampling adds the same N(0, cond_noise^2) noise to the feature, a fresh
    # draw per sample, so G reads conditions from the distribution it was trained on and samples the smoothed
    # conditional E_eps p(a | f + eps); false: G reads the clean feature (training is the same either way)
    real_noise: float = 0.0  # > 0: N(0, std^2) noise on the real actions of each step (normalised box),
    # "instance noise": G (or the cVAE) then fits the training actions smoothed by that kernel
    preset: str = "none"  # the preset this run started from (TASK/ROW, train/presets.py), or none: a record only
    checkpoint_every: int = 500
    keep_checkpoints: int = 3
    log_every: int = 25

    @property
    def total_steps(self) -> int:
        return self.stage1_steps + self.steps

    @property
    def stage1_steps(self) -> int:
        """Stage 1's length: the autoencoder's steps, or F's encoder's where it trains longer."""
        return max(self.ae_steps, self.f_encoder_steps) if self.f_encoder == "state" else self.ae_steps

    @property
    def f_width(self) -> int:
        """The width of the feature F reads: its own encoder's (f_feature_dim, if set) or the autoencoder's."""
        return self.f_feature_dim if self.f_encoder == "state" and self.f_feature_dim else self.feature_dim

    @property
    def latent_width(self) -> int:
        """G's latent input: latent_dim continuous dims, then latent_codes one-hot dims."""
        return self.latent_dim + self.latent_codes

    @property
    def label(self) -> str:
        """The run's row in evaluation tables: the method, marked when its latent has a discrete part
        (+codes) and when G is conditioned on nothing (+blind)."""
        return self.method + ("+codes" if self.latent_codes else "") + ("+blind" if self.condition == "none" else "")

    def ema_decay(self, step: int) -> float:
        """The moving average's decay after 0-based global `step`: min(ema, (1 + k) / (10 + k)) with k
        the stage-2 step, so the average forgets the initial weights within a short run too."""
        k = step - self.stage1_steps
        return min(self.ema, (1 + k) / (10 + k))

    def lr_factor(self, step: int) -> float:
        """Multiplier of lr_g, lr_d and lr_f at 0-based global `step`: 1 during stage 1; with lr_decay =
        linear, 1 over the first lr_decay_start of stage 2, then falling linearly to 0 at its end."""
        if self.lr_decay == "none" or step < self.stage1_steps or self.steps == 0:
            return 1.0
        done = (step - self.stage1_steps) / self.steps
        return min(1.0, (1.0 - done) / (1.0 - self.lr_decay_start))

    def at_step(self, step: int) -> "TrainConfig":
        """The config a stage-2 step at 0-based global `step` trains with: self, or, during the
        samples_start stretch, self with N = samples_start and ndiv_lambda scaled to it (a function of the
        step, so a resume continues the schedule)."""
        if not self.samples_start or step - self.stage1_steps >= self.samples_start_until * self.steps:
            return self
        return self._stretch

    @functools.cached_property
    def _stretch(self) -> "TrainConfig":
        """The samples_start stretch's config, built once (configs are not changed in place: overrides
        make new ones), not on every step of the loop."""
        return dataclasses.replace(self, samples_per_state=self.samples_start, samples_start=0,
                                   ndiv_lambda=self.ndiv_lambda * self.samples_start / self.samples_per_state)

    def check(self) -> "TrainConfig":
        if self.method not in METHODS:
            raise NdivError(f"unknown method {self.method!r} (choose one of {', '.join(METHODS)})")
        if self.state_encoder not in STATE_ENCODERS:
            raise NdivError(f"unknown state_encoder {self.state_encoder!r} (choose one of {', '.join(STATE_ENCODERS)})")
        if self.f_encoder not in F_ENCODERS:
            raise NdivError(f"unknown f_encoder {self.f_encoder!r} (choose one of {', '.join(F_ENCODERS)})")
        if self.f_readout not in F_READOUTS:
            raise NdivError(f"unknown f_readout {self.f_readout!r} (choose one of {', '.join(F_READOUTS)})")
        if self.f_readout == "encoder" and (self.f_encoder != "state" or self.dynamics == "direct"):
            raise NdivError("f_readout = encoder reads the state with F's own encoder: it needs f_encoder = state "
                            "and a residual dynamics")
        if self.f_motion_state not in F_MOTION_STATES:
            raise NdivError(f"unknown f_motion_state {self.f_motion_state!r} (choose one of {', '.join(F_MOTION_STATES)})")
        chain_only = [name for name in ("f_symmetry", "f_chain_dilated") if getattr(self, name)]
        if chain_only and self.dynamics != "residual_chain":
            raise NdivError(f"{chain_only[0]} is for F's chain motion: it needs dynamics = residual_chain")
        if self.f_symmetry and self.f_motion_state != "true":
            raise NdivError("f_symmetry trains the chain motion on pushes of the true state turned about: it needs "
                            "f_motion_state = true")
        if self.f_motion_state == "true" and self.dynamics == "direct":
            raise NdivError("f_motion_state = true trains a motion added to the true state: it needs a residual dynamics")
        if self.f_encoder == "state" and self.state_encoder != "conv":
            raise NdivError("f_encoder = state is an image encoder: it needs state_encoder = conv")
        if self.dynamics not in DYNAMICS:
            raise NdivError(f"unknown dynamics {self.dynamics!r} (choose one of {', '.join(DYNAMICS)})")
        if self.ndiv_kernel not in NDIV_KERNELS:
            raise NdivError(f"unknown ndiv_kernel {self.ndiv_kernel!r} (choose one of {', '.join(NDIV_KERNELS)})")
        if self.condition not in CONDITIONS:
            raise NdivError(f"unknown condition {self.condition!r} (choose one of {', '.join(CONDITIONS)})")
        if self.real_rows not in REAL_ROWS:
            raise NdivError(f"unknown real_rows {self.real_rows!r} (choose one of {', '.join(REAL_ROWS)})")
        if self.real_rows == "pooled" and self.condition != "none":
            raise NdivError("real_rows = pooled pairs each state with other states' actions: it needs condition = none")
        if self.lr_decay not in LR_DECAYS:
            raise NdivError(f"unknown lr_decay {self.lr_decay!r} (choose one of {', '.join(LR_DECAYS)})")
        if not 0 <= self.lr_decay_start < 1:
            raise NdivError(f"lr_decay_start must lie in [0, 1), got {self.lr_decay_start}")
        if self.latent_codes and self.method == "vae":
            raise NdivError("latent_codes is for the GAN methods: the cVAE's posterior is a Gaussian (set latent_codes=0)")
        if self.sample_cond_noise and self.cond_noise == 0:
            raise NdivError("sample_cond_noise = true adds the training's conditioning noise at sampling: "
                            "set cond_noise > 0")
        if not 0 <= self.ema < 1:
            raise NdivError(f"ema must lie in [0, 1), got {self.ema}")
        if self.device != "cpu" and not self.device.startswith("cuda"):
            raise NdivError(f"unknown device {self.device!r} (use cpu or cuda)")
        positive = ("cpu_threads", "feature_dim", "latent_dim", "hidden", "ae_batch", "states_per_step", "checkpoint_every",
                    "keep_checkpoints", "log_every", "f_samples_per_state", "d_steps", "d_action_scale", "lr_ae", "lr_g", "lr_d", "lr_f")
        for name in positive:
            if getattr(self, name) <= 0:
                raise NdivError(f"config field {name} must be positive, got {getattr(self, name)}")
        for name in ("ae_steps", "steps", "seed", "latent_codes", "ndiv_lambda", "ms_lambda", "kl_weight", "real_noise",
                     "ae_state_weight", "cond_noise", "f_encoder_steps", "f_feature_dim", "f_steps"):
            if getattr(self, name) < 0:
                raise NdivError(f"config field {name} must be non-negative, got {getattr(self, name)}")
        for name in ("samples_per_state",) + (("samples_start",) if self.samples_start else ()):
            if getattr(self, name) < 2:
                raise NdivError(f"{name} must be at least 2 (the ndiv loss compares pairs), got {getattr(self, name)}")
        if not 0 <= self.samples_start_until <= 1:
            raise NdivError(f"samples_start_until must lie in [0, 1], got {self.samples_start_until}")
        if not (0 <= self.beta1 < 1 and 0 <= self.beta2 < 1):
            raise NdivError(f"Adam betas must lie in [0, 1), got beta1={self.beta1}, beta2={self.beta2}")
        if self.steps + self.ae_steps == 0:
            raise NdivError("nothing to train: steps and ae_steps are both 0")
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


FIELDS = {f.name: f for f in dataclasses.fields(TrainConfig)}


def _parse(name: str, text: str, kind: type, source: str):
    """A --set value (text) as the field's type: ints are digits, bools true/false, floats any float."""
    text = text.strip()
    try:
        if kind is bool:
            return {"true": True, "false": False}[text.lower()]
        return kind(text)  # int("20.7") and int("true") fail, as the config file refuses 20.7 and true
    except (KeyError, ValueError):
        raise NdivError(f"{source}: {name} must be a {_NAMES[kind]}, got {text!r}") from None


_NAMES = {bool: "bool (true or false)", int: "int", float: "float", str: "str"}


def _coerce(name: str, value, source: str):
    kind = type(getattr(TrainConfig, name))
    if isinstance(value, str) and kind is not str:
        value = _parse(name, value, kind, source)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if type(value) is not kind:
        raise NdivError(f"{source}: {name} must be a {_NAMES[kind]}, got {value!r}")
    if kind is float and not math.isfinite(value):
        raise NdivError(f"{source}: {name} must be a finite number, got {value!r}")
    if kind is int and abs(value) > MAX_INT:
        raise NdivError(f"{source}: {name} is too large ({value}; at most {MAX_INT})")
    return value


def _unknown(name: str, source: str) -> NdivError:
    close = difflib.get_close_matches(name, FIELDS, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return NdivError(f"{source}: unknown config field {name!r}{hint}")


def apply_overrides(cfg: TrainConfig, values: dict, source: str) -> TrainConfig:
    """A copy of `cfg` with `values` set; unknown names and wrong types raise one-line NdivErrors."""
    changes = {}
    for name, value in values.items():
        if name not in FIELDS:
            raise _unknown(name, source)
        changes[name] = _coerce(name, value, source)
    return dataclasses.replace(cfg, **changes)


def parse_assignments(items: list[str]) -> dict:
    """['lr_g=1e-4', 'method=gan'] -> {'lr_g': '1e-4', 'method': 'gan'} (typed later by apply_overrides)."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise NdivError(f"--set expects NAME=VALUE, got {item!r}")
        out[name.strip()] = value.strip()
    return out


def _toml():
    try:
        import tomllib  # Python 3.11+
    except ImportError:  # Python 3.10: the same parser as the tomli package, if installed
        try:
            import tomli as tomllib
        except ImportError:
            raise NdivError("TOML config files need Python 3.11 or the tomli package: use a .json file") from None
    return tomllib


def load_config_file(path) -> dict:
    """Field values from a .json or .toml file (a flat table; a [train] table is accepted too)."""
    path = Path(path)
    if not path.is_file():
        raise NdivError(f"no such config file: {path}")
    try:
        if path.suffix == ".toml":
            body = _toml().loads(path.read_text())
        elif path.suffix == ".json":
            body = json.loads(path.read_text())
        else:
            raise NdivError(f"config file {path} must end in .json or .toml")
    except (ValueError, UnicodeDecodeError) as exc:  # TOMLDecodeError and JSONDecodeError are ValueErrors
        raise NdivError(f"config file {path} does not parse ({str(exc).splitlines()[0]})") from None
    if isinstance(body, dict) and isinstance(body.get("train"), dict) and len(body) == 1:
        body = body["train"]
    if not isinstance(body, dict):
        raise NdivError(f"config file {path} must hold a table of field = value")
    return body


def save_config(cfg: TrainConfig, path: Path) -> None:
    write_text_atomic(path, json.dumps(cfg.to_dict(), indent=2) + "\n")


# fields added after runs were saved without them, with the value those runs trained with
SAVED_BEFORE = {"ndiv_kernel": "autograd"}


def config_from_dict(values: dict, source: str) -> TrainConfig:
    """A saved run's config (config.json, a checkpoint's): a field it lacks takes the value it trained with."""
    return apply_overrides(TrainConfig(), SAVED_BEFORE | values, source).check()
