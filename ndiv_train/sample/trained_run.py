"""A trained run as a Python object: its networks at a checkpoint, sampling and the forward model.

    from ndiv_train.sample import load_run
    run = load_run("runs/ball-ndiv-s0")            # latest checkpoint; load_run(dir, checkpoint=PATH)
                                                    # (G's moving average when the run was fitted with ema > 0)
    a = run.sample_actions(states, images, n=1000)  # (M, n, A) float32, NORMALISED to [-1, 1]
    phys = run.denormalize(a)                       # physical units (the file's action_low/high)
    s1 = run.predict_next_state(states, images, a)  # (M, n, S) float32, physical units (state_layout)
    z = run.draw_latents(M, n, rng)                 # run.latent_prior: 'uniform' U(0,1) or 'normal' N(0,I),
                                                    # then run.latent_codes one-hot dims (0 unless configured)
    a = run.sample_actions(states, images, n, z=z)  # decode given latents (interpolation, etc.)

`states` (M, S) float32 and `images` (M, H, W, 3) uint8 are rows of any ndiv file's states/state and
states/image (`run.load_states(path, rows)` reads them), so held-out states of a dense file work too.
Everything runs under torch.no_grad in eval mode; `rng` is a numpy Generator or an int seed.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch

from ndiv_data.errors import NdivError
from ndiv_data.io.reader import NdivDataset
from ndiv_train.train.checkpoint import latest_checkpoint, load_checkpoint, restore
from ndiv_train.train.config import config_from_dict
from ndiv_train.train.data import Standardizer
from ndiv_train.models import Sizes, ae_input, build_models, condition_on, draw_latents_numpy, latent_prior
from ndiv_train.models.autoencoder import tensor_to_images
from ndiv_train.sample import chain_fit, chain_refine, fit_cache
from ndiv_train.train.runs import read_run_json

CHUNK = 65536  # rows per forward pass when sampling
F_CURRENT = ("read", "given", "fitted")  # where F's current state comes from (TrainedRun.f_current)
# Chain fits and appearances, shared by every run of a process: a fit depends on the image, the read-out
# it starts from and the training file's appearance only, so runs whose F reads alike (one seed's ndiv and
# cGAN on rope) fit each image once. Keys: (the file's key, image sha1, read-out sha1, "soft" | "drawn").
_FITS: dict = {}
_LOOKS: dict = {}  # the file's key (path, mtime, size, chain slice) -> (chain_fit.Appearance, segment length)


class TrainedRun:
    def __init__(self, run_dir: Path, checkpoint: Path, device: str = "cpu"):
        self.run_dir, self.checkpoint, self.device = Path(run_dir), Path(checkpoint), device
        meta = read_run_json(run_dir)
        saved = load_checkpoint(checkpoint, device)
        self.config = config_from_dict(saved["config"], str(checkpoint))
        self.method, self.step, self.data_path = self.config.method, int(saved["step"]), Path(meta["data"])
        if not self.data_path.is_file():  # its sizes and action box are read from it
            raise NdivError(f"the run's training file {self.data_path} is gone: restore it to use this run")
        with NdivDataset(self.data_path) as ds:
            self.info = ds.info
        self.latent_dim, self.latent_prior = self.config.latent_width, latent_prior(self.method)
        self.latent_codes = self.config.latent_codes  # the last latent_codes dims of z are a one-hot code
        sizes = Sizes.of(self.info)
        self.nets = build_models(self.config, sizes).to(device).eval()
        restore(saved, self.nets)
        self.state_norm = Standardizer(saved["state_mean"].to(device), saved["state_std"].to(device))
        self._f_current, self._f_run = "read", None
        self.f_symmetric = self.config.f_symmetry  # an F trained on the chain's symmetric copies predicts their mean
        # The task's own drawing, states (N, S) and a size -> (N, size, size, 3) uint8, of the state alone
        # (ndiv_data.outcomes.drawing(run.data_path), set by code that imports both packages): with it,
        # f_current = "fitted" refines its fit on that drawing (sample/chain_refine.py).
        self.drawing = None

    # --- state features -----------------------------------------------------------------------
    @torch.no_grad()
    def features(self, states, images, encoder: str = "ae") -> torch.Tensor:
        """(M, feature_dim) encoder features of M states: the conditioning of G and D (and of F, unless
        the run has F's own encoder: encoder="f_enc")."""
        states = torch.as_tensor(np.asarray(states, np.float32), device=self.device)
        images = np.asarray(images, np.uint8)
        if self.config.state_encoder == "conv" and images.shape[1:3] != (self.info.image_size,) * 2:
            raise NdivError(f"state images are {images.shape[1]}x{images.shape[2]}, this run was trained on "
                            f"{self.info.image_size}x{self.info.image_size}")
        x = ae_input(self.config.state_encoder, torch.as_tensor(images, device=self.device), states, self.state_norm)
        return self.nets[encoder].encode(x)

    def conditioning(self, states, images) -> torch.Tensor:
        """(M, feature_dim): what G and D read for these states (the feature; zeros for a state-blind run)."""
        return condition_on(self.config, self.features(states, images))

    def draw_latents(self, m: int, n: int, rng=None) -> np.ndarray:
        return draw_latents_numpy(self.method, (m, n, self.config.latent_dim), np.random.default_rng(rng),
                                  self.latent_codes)

    # --- actions and outcomes -----------------------------------------------------------------
    @property
    def sampling_noise(self) -> float:
        """The std of the noise sampling adds to G's conditioning: cond_noise with sample_cond_noise, else 0."""
        noisy = self.config.sample_cond_noise and self.config.condition != "none"
        return self.config.cond_noise if noisy else 0.0

    @torch.no_grad()
    def sample_actions(self, states, images, n: int, z=None, rng=None, eps=None, feature=None) -> np.ndarray:
        """(M, n, A) normalised actions, clipped to [-1, 1]; z (M, n, latent_dim) given or drawn with `rng`.
        A run with sample_cond_noise also draws each sample's conditioning noise from `rng`, after z,
        unless `eps` (M, n, feature_dim) gives it (the noise is sampling_noise * eps). `feature`: the
        states' conditioning(), when the caller has it already (decoding many latents at one state)."""
        rng = np.random.default_rng(rng)  # a Generator passes through unchanged
        feature = self.conditioning(states, images) if feature is None else feature
        z = self.draw_latents(len(feature), n, rng) if z is None else np.asarray(z, np.float32)
        gen = self.nets["gen_ema"] if "gen_ema" in self.nets else self.nets["gen"]
        out = []
        for i in range(0, z.shape[1], CHUNK):
            zi = torch.as_tensor(z[:, i:i + CHUNK], device=self.device)
            cond = feature
            if self.sampling_noise > 0:  # (M, k, F): a draw per sample, as training draws one per row
                e = (rng.standard_normal((*zi.shape[:2], feature.shape[-1])) if eps is None
                     else np.asarray(eps)[:, i:i + CHUNK]).astype(np.float32)
                cond = feature[:, None, :] + self.sampling_noise * torch.as_tensor(e, device=self.device)
            out.append(gen(cond, zi).clamp(-1, 1).cpu().numpy())
        return np.concatenate(out, axis=1)

    @torch.no_grad()
    def plausibility(self, states, images, actions, feature=None) -> np.ndarray | None:
        """(M, n) D's scores of normalised actions (M, n, A) at these states, on the clean feature (hinge
        loss: real actions were pushed to >= 1, generated ones to <= -1); None for a run without D.
        `feature`: the states' conditioning(), as in sample_actions."""
        if "disc" not in self.nets:
            return None
        feature = self.conditioning(states, images) if feature is None else feature
        actions = np.asarray(actions, np.float32)
        parts = [self.nets["disc"](torch.as_tensor(actions[:, i:i + CHUNK], device=self.device), feature).cpu().numpy()
                 for i in range(0, actions.shape[1], CHUNK)]
        return np.concatenate(parts, axis=1)

    @property
    def _f_encoder(self) -> str:
        """The encoder F reads: its own ("f_enc") when the run has one, else the autoencoder."""
        return "f_enc" if "f_enc" in self.nets else "ae"

    @torch.no_grad()
    def _dynamics(self, states, images, actions):
        feature = self.features(states, images, self._f_encoder)
        actions = np.asarray(actions, np.float32)
        current = None
        if self.f_current == "given":
            current = torch.as_tensor(np.asarray(states, np.float32), device=self.device)[:, None, :]
        elif self.f_current == "fitted":
            current = torch.as_tensor(self.fitted_states(images, feature), device=self.device)[:, None, :]
        for i in range(0, actions.shape[1], CHUNK):
            yield self.nets["dyn"](feature, torch.as_tensor(actions[:, i:i + CHUNK], device=self.device), current)

    @torch.no_grad()
    def fitted_states(self, images, feature=None) -> np.ndarray:
        """(M, S) physical units: F's read-out of each image, its chain then fitted to the image by render
        and compare (sample/chain_fit.py; f_current = "fitted") and, with `self.drawing`, refined on the
        task's own drawing (sample/chain_refine.py). Fits are kept by image and read-out for the process
        (_FITS) and on disk (sample/fit_cache.py), so planning many goals at one state fits it once, and runs
        that read it alike share it, in this process or another."""
        images = np.asarray(images, np.uint8)
        if feature is None:
            feature = self.features(np.zeros((len(images), self.info.state_dim), np.float32), images,
                                    self._f_encoder)
        read = self.nets["dyn"].read_state(feature).cpu().numpy()
        a, b = self.nets["dyn"].geometry.chain
        source = self._file_key()
        keys = [(source, hashlib.sha1(img.tobytes()).hexdigest(), hashlib.sha1(r.tobytes()).hexdigest())
                for img, r in zip(images, read)]
        kind = "soft" if self.drawing is None else "drawn"
        for k in keys:  # fits another process kept (sample/fit_cache.py): the final one, else the soft one under it
            for which in dict.fromkeys((kind, "soft")):
                if (*k, kind) in _FITS or (*k, which) in _FITS:
                    break
                if (kept := fit_cache.load((*k, which))) is not None:
                    _FITS[(*k, which)] = kept
                    break
        if any((*k, kind) not in _FITS for k in keys):
            look, rest = self._appearance(source)
        todo = [i for i, k in enumerate(keys) if (*k, kind) not in _FITS and (*k, "soft") not in _FITS]
        if todo:
            chains = chain_fit.fit_chain(images[todo], read[todo, a:b].reshape(len(todo), -1, 2), look, rest)
            for i, c in zip(todo, chains):
                _FITS[(*keys[i], "soft")] = c
                fit_cache.save((*keys[i], "soft"), c)
        for i in [i for i, k in enumerate(keys) if (*k, kind) not in _FITS]:
            draw = self._chain_drawing(read[i], len(images[i]))
            _FITS[(*keys[i], kind)] = chain_refine.refine_chain(images[i], _FITS[(*keys[i], "soft")], draw, rest,
                                                                look.pixel)
            fit_cache.save((*keys[i], kind), _FITS[(*keys[i], kind)])
        read[:, a:b] = np.stack([_FITS[(*k, kind)].ravel() for k in keys])
        return read

    def _chain_drawing(self, state: np.ndarray, size: int):
        """chain_refine's drawing: chains (n, P, 2) -> (n, size, size, 3) uint8, the rest of the state `state`'s."""
        a, b = self.nets["dyn"].geometry.chain

        def draw(chains):
            states = np.repeat(np.asarray(state, np.float64)[None], len(chains), axis=0)
            states[:, a:b] = chains.reshape(len(chains), -1)
            return self.drawing(states, size)
        return draw

    def _file_key(self) -> tuple:
        """The training file and the chain's slice of the state, as the fits and appearances are kept."""
        stat = self.data_path.stat()
        return (str(self.data_path.resolve()), stat.st_mtime_ns, stat.st_size, *self.nets["dyn"].geometry.chain)

    def _appearance(self, key: tuple):
        """chain_fit's appearance, calibrated on the training file's last states (its image-only states
        when it has them), and the chain's segment length there (the median); one per file and process
        (`key`: self._file_key())."""
        a, b = self.nets["dyn"].geometry.chain
        if key not in _LOOKS:
            with NdivDataset(self.data_path) as ds:
                n = len(ds.array("states/id"))
                rows = np.arange(max(0, n - chain_fit.CALIBRATION_IMAGES), n)
                images, states = ds.array("states/image")[rows], ds.array("states/state")[rows]
            chains = states[:, a:b].reshape(len(states), -1, 2)
            params = self.info.sim_params
            rest = float(np.median(np.linalg.norm(np.diff(chains, axis=1), axis=-1)))
            _LOOKS[key] = (chain_fit.calibrate(images, chains, float(params["half_extent"]),
                                               float(params.get("width", rest))), rest)
        return _LOOKS[key]

    @property
    def f_current(self) -> str:
        """Where F's current state comes from: "read" (its readout of the image, as in training), "given"
        (the low-dimensional state passed in: what F's motion model gives when the state is known) or
        "fitted" (a chain's readout fitted to the image by render and compare, the image alone: 0.45 cm off
        on rope with the soft drawing of sample/chain_fit.py, 0.09 cm refined on the task's own drawing
        when `drawing` is set, sample/chain_refine.py)."""
        return self._f_current

    @f_current.setter
    def f_current(self, value: str) -> None:
        if value not in F_CURRENT:
            raise NdivError(f"F's current state is one of {', '.join(F_CURRENT)}, got {value!r}")
        if value != "read" and self.config.dynamics == "direct":
            raise NdivError(f"{self.run_dir}'s F maps the feature straight to the next state (dynamics = direct): "
                            "it cannot be given the current state")
        if value == "fitted" and (self.nets["dyn"].geometry.chain is None or self.config.state_encoder != "conv"):
            raise NdivError(f"f_current = fitted fits a chain (the rope) to its image: {self.run_dir}'s states "
                            "are not a chain read from images")
        self._f_current = value

    @property
    def f_symmetric(self) -> bool:
        """Whether F's chain motion is the mean over the chain's symmetries (ForwardDynamics.chain_motion's
        average_symmetries): the push as given, mirrored, reversed and both, each motion taken back to the
        given chain's frame."""
        return "dyn" in self.nets and self.nets["dyn"].average_symmetries

    @f_symmetric.setter
    def f_symmetric(self, value: bool) -> None:
        if not value:
            if "dyn" in self.nets:
                self.nets["dyn"].average_symmetries = False
            return
        if self.config.dynamics != "residual_chain" or self.nets["dyn"].geometry.chain != (0, self.info.state_dim):
            raise NdivError(f"f_symmetric averages a chain's symmetries: {self.run_dir}'s F does not move a state "
                            "that is one chain alone (dynamics = residual_chain)")
        self.nets["dyn"].average_symmetries = True

    def forward_from(self, other: "TrainedRun | None") -> None:
        """Predict next states with another run's F (and its f_current), trained on the same file: every
        row of a comparison ranked by one forward model (or several: sample/forward_mean.py's MeanForward).
        None: this run's own F again."""
        if other is not None and other.data_path.resolve() != self.data_path.resolve():
            raise NdivError(f"{other.run_dir} was trained on {other.data_path}, {self.run_dir} on {self.data_path}: "
                            "a run's forward model predicts for runs of its own training file only")
        self._f_run = other

    @property
    def forward_model(self) -> dict:
        """Which F predicts for this run: {"run": its folder, "current": its f_current, "symmetric": its
        f_symmetric}."""
        src = self if self._f_run is None else self._f_run
        return {"run": str(src.run_dir), "current": src.f_current, "symmetric": src.f_symmetric}

    def predict_next_state(self, states, images, actions) -> np.ndarray:
        """(M, n, S) next states in physical units, through F, for normalised actions (M, n, A); F adds
        its motion to the state it reads from the image, or to `states` with f_current = "given"."""
        if self._f_run is not None:
            return self._f_run.predict_next_state(states, images, actions)
        parts = [self.state_norm.inverse(s).cpu().numpy() for s, _ in self._dynamics(states, images, actions)]
        return np.concatenate(parts, axis=1)

    @torch.no_grad()
    def predict_next_image(self, states, images, actions) -> np.ndarray:
        """(M, n, H, W, 3) uint8 next images through F and the AE decoder (conv-encoder runs only)."""
        if self._f_run is not None:
            return self._f_run.predict_next_image(states, images, actions)
        if self.config.state_encoder != "conv":
            raise NdivError(f"{self.run_dir} uses the mlp state encoder: it predicts no images")
        parts = []
        for _, f in self._dynamics(states, images, actions):
            m, k = f.shape[:2]
            parts.append(tensor_to_images(self.nets["ae"].decode(f.reshape(m * k, -1))).reshape(m, k, *images.shape[1:]))
        return np.concatenate(parts, axis=1)

    def denormalize(self, actions) -> np.ndarray:
        low, high = self.info.action_low, self.info.action_high
        return ((np.asarray(actions, np.float64) + 1.0) * 0.5 * (high - low) + low).astype(np.float32)

    @staticmethod
    def load_states(path, rows=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(states, images, ids) of `rows` (default: all) of any ndiv file's states table."""
        with NdivDataset(path) as ds:
            states, images, ids = ds.array("states/state"), ds.array("states/image"), ds.array("states/id")
        rows = np.arange(len(states)) if rows is None else np.asarray(rows, np.int64)
        if rows.size == 0 or rows.min() < 0 or rows.max() >= len(states):
            raise NdivError(f"--states must be rows 0..{len(states) - 1} of {path}, got {rows.tolist()}")
        return states[rows], images[rows], ids[rows]


def load_run(run_dir, checkpoint=None, device: str = "cpu") -> TrainedRun:
    """The trained networks of a run folder, at its latest checkpoint (or `checkpoint`)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise NdivError(f"no such run folder: {run_dir}")
    ckpt = Path(checkpoint) if checkpoint else latest_checkpoint(run_dir)
    if ckpt is None or not ckpt.is_file():
        raise NdivError(f"{run_dir} has no checkpoint yet (train it with `ndiv-train fit --out {run_dir}`)")
    return TrainedRun(run_dir, ckpt, device)
