"""One optimisation step of each kind; fit.py calls them in order. Each returns its losses (tensors)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ndiv_train.train import losses
from ndiv_train.models import ae_input, condition_on, draw_latents
from ndiv_train.models.dynamics import chain_symmetries, readout_target


def unwrap(module):
    """The plain module under a DistributedDataParallel wrapper (calls on it skip gradient sync)."""
    return getattr(module, "module", module)


def real_actions(cfg, data, rows: torch.Tensor, gen) -> torch.Tensor:
    """The training actions of `rows`, plus N(0, real_noise^2) noise drawn from the run's generator
    when real_noise > 0 (instance noise: the model fits the kernel-smoothed training actions)."""
    real = data.action[rows]
    if cfg.real_noise == 0:
        return real
    return real + cfg.real_noise * torch.randn(real.shape, generator=gen).to(real.device)


def conditioning(cfg, feats, state_rows: torch.Tensor, gen) -> torch.Tensor:
    """The features of the drawn states (zeros with condition = none), plus N(0, cond_noise^2) noise drawn
    from the run's generator when cond_noise > 0 (the draw happens only then, so runs without it keep
    their random stream)."""
    feature = condition_on(cfg, feats["state"][state_rows.to(feats["state"].device)])  # (B, F)
    if cfg.cond_noise == 0:
        return feature
    return feature + cfg.cond_noise * torch.randn(feature.shape, generator=gen).to(feature.device)


def stage1_batch(cfg, data, gen) -> tuple[torch.Tensor, torch.Tensor]:
    """(encoder inputs, true states) of ae_batch images drawn from the states table and the next states."""
    n_states = len(data.states_state)
    pick = torch.randint(0, n_states + data.num_rows, (cfg.ae_batch,), generator=gen).to(data.action.device)
    from_states = pick < n_states
    s_row, n_row = pick.clamp(max=n_states - 1), (pick - n_states).clamp(min=0)
    images = torch.where(from_states[:, None, None, None], data.states_image[s_row], data.next_image[n_row])
    vectors = torch.where(from_states[:, None], data.states_state[s_row], data.next_state[n_row])
    return ae_input(cfg.state_encoder, images, vectors, data.state_norm), vectors


def state_target(data, nets, vectors: torch.Tensor) -> torch.Tensor:
    """What a stage-1 state head regresses for these true states (models/dynamics.py, readout_target), in
    the state geometry F was built with."""
    return readout_target(unwrap(nets["dyn"]).geometry, vectors, data.state_norm.mean, data.state_norm.std)


def f_encoder_loss(data, nets, x: torch.Tensor, vectors: torch.Tensor) -> torch.Tensor:
    """F's own encoder against the true states of its images."""
    return losses.l2_loss(nets["f_enc"](x), state_target(data, nets, vectors))


def f_encoder_step(cfg, data, nets, opts, step: int) -> dict:
    """A stage-1 step of F's own encoder alone (after the autoencoder's ae_steps). Its batch comes from a
    generator seeded by (seed, step), not from the run's: stateless, so a resume needs nothing saved."""
    x, vectors = stage1_batch(cfg, data, torch.Generator().manual_seed(cfg.seed * 1_000_003 + step))
    loss = f_encoder_loss(data, nets, x, vectors)
    opts["ae"].zero_grad(set_to_none=True)  # the autoencoder's gradients stay None: Adam leaves it alone
    loss.backward()
    opts["ae"].step()
    return {"f_enc": loss.detach()}


def ae_step(cfg, data, nets, opts, gen) -> dict:
    """Reconstruct a batch of state and next-state inputs (images or vectors), L2."""
    x, vectors = stage1_batch(cfg, data, gen)
    if cfg.ae_state_weight == 0:
        loss = losses.l2_loss(nets["ae"](x), x)
        out = {"ae": loss.detach()}
    else:  # the feature also reads out the true state, through a head used in stage 1 only
        decoded, feature = nets["ae"](x, with_feature=True)
        recon = losses.l2_loss(decoded, x)
        readout = losses.l2_loss(nets["ae_head"](feature), state_target(data, nets, vectors))
        loss = recon + cfg.ae_state_weight * readout
        out = {"ae": recon.detach(), "ae_state": readout.detach()}
    if "f_enc" in nets and not cfg.f_from:  # F's own encoder: the state, read out of the same images
        f_loss = f_encoder_loss(data, nets, x, vectors)
        loss = loss + f_loss
        out["f_enc"] = f_loss.detach()
    opts["ae"].zero_grad(set_to_none=True)
    loss.backward()
    opts["ae"].step()
    return out


@dataclass(frozen=True)
class Batch:
    """One update's draw: states, their rows, the conditioning, the real actions and the latents."""

    rows: torch.Tensor  # (B, N) training rows
    feature: torch.Tensor  # (B, F) what G, D and the posterior are conditioned on
    real: torch.Tensor  # (B, N, A)
    z: torch.Tensor  # (B, N, latent width): U(0,1) for the GANs, the reparameterisation's N(0, I) for the cVAE


def draw_batch(cfg, data, feats, gen) -> Batch:
    """States, N rows of each, their conditioning, the real actions and N latents, drawn from the run's
    generator in this order."""
    k, state_rows = data.draw_states(cfg.states_per_step, gen)
    if cfg.real_rows == "pooled":  # a state-blind model's data: the training actions of every state
        rows = data.draw_pooled_rows(len(k), cfg.samples_per_state, gen)
    else:
        rows = data.draw_rows(k, cfg.samples_per_state, gen)
    feature = conditioning(cfg, feats, state_rows, gen)
    real = real_actions(cfg, data, rows, gen)
    z = draw_latents(cfg.method, (len(k), cfg.samples_per_state, cfg.latent_dim), gen, feature.device,
                     cfg.latent_codes)
    return Batch(rows, feature, real, z)


def draw_batches(cfg, data, feats, gen) -> list[Batch]:
    """A step's batches, drawn before any update (so F can start on the last one's rows): d_steps for
    the GANs (one per D update; G's update reuses the last), one for the cVAE."""
    return [draw_batch(cfg, data, feats, gen) for _ in range(1 if cfg.method == "vae" else cfg.d_steps)]


def gan_step(cfg, nets, opts, batches: list[Batch]) -> dict:
    """One D update per batch, then one G update on the last batch's states and latents; ndiv adds
    lambda * ndiv_loss, msgan ms_lambda * mode_seeking_loss (both within each state's group of N)."""
    for b in batches:
        fake = nets["gen"](b.feature, b.z)
        scores = nets["disc"](torch.cat([b.real, fake.detach()], dim=1), b.feature)
        d_loss = losses.d_hinge_loss(scores[:, : b.real.shape[1]], scores[:, b.real.shape[1]:])
        opts["disc"].zero_grad(set_to_none=True)
        d_loss.backward()
        opts["disc"].step()

    disc = unwrap(nets["disc"]).requires_grad_(False)  # G's update needs D's input gradient, not its weights'
    g_adv = losses.g_hinge_loss(disc(fake, b.feature))
    out = {"d": d_loss.detach(), "g": g_adv.detach()}
    g_loss = g_adv
    if cfg.method == "ndiv":
        ndiv = losses.ndiv_loss_fused if cfg.ndiv_kernel == "fused" else losses.ndiv_loss
        nd = ndiv(b.z, fake, cfg.ndiv_alpha)
        g_loss = g_adv + cfg.ndiv_lambda * nd
        out["ndiv"] = nd.detach()
    elif cfg.method == "msgan":
        ms = losses.mode_seeking_loss(b.z, fake)
        g_loss = g_adv + cfg.ms_lambda * ms
        out["ms"] = ms.detach()
    opts["gen"].zero_grad(set_to_none=True)
    g_loss.backward()
    disc.requires_grad_(True)
    opts["gen"].step()
    return out


def vae_step(cfg, nets, opts, batches: list[Batch]) -> dict:
    """Encode real actions to q(z|a,s), decode mu + sigma * eps (eps the batch's latents) with the
    generator, rec + KL."""
    (b,) = batches
    mu, logvar = nets["post"](b.real, b.feature)
    recon = nets["gen"](b.feature, mu + b.z * (0.5 * logvar).exp())
    total, rec, kl = losses.vae_loss(recon, b.real, mu, logvar, cfg.kl_weight)
    opts["gen"].zero_grad(set_to_none=True)
    total.backward()
    opts["gen"].step()
    return {"rec": rec.detach(), "kl": kl.detach()}


def dynamics_step(cfg, data, feats, nets, opts, rows: torch.Tensor) -> dict:
    """F(state feature, real action) -> standardised next state and next-image feature, L2, on the first
    f_samples_per_state of each state's rows (drawn uniformly, so any of them are a uniform sample):
    F needs no more rows than the baselines' 32 per state, however many the generative model draws."""
    rows = rows[:, : cfg.f_samples_per_state].reshape(-1)
    feature = feats["f_state"][data.state_index[rows]]
    current = data.states_state[data.state_index[rows]] if cfg.f_motion_state == "true" else None
    action, nxt = data.action[rows], data.next_state[rows]
    if cfg.f_symmetry:  # each push, and its images under the chain's symmetries (F's chain motion only)
        current, action, nxt = chain_symmetries(unwrap(nets["dyn"]), current, action, nxt)
        feature = feature.repeat(len(action) // len(rows), 1)
    pred_state, pred_image_feature = nets["dyn"](feature, action, current)
    target = data.state_norm.forward(nxt)
    if cfg.dynamics != "direct":  # the motion, and the readout of the current state from every known image
        loss = unwrap(nets["dyn"]).loss(pred_state, target)
        if cfg.f_readout == "own":  # (the encoder's head, f_readout = encoder, stays as stage 1 left it)
            loss = loss + readout_loss(cfg, data, feats, unwrap(nets["dyn"]), rows)
    else:
        loss = losses.l2_loss(pred_state, target)
    if pred_image_feature.shape[-1]:  # the next image's feature: of the file's pushes only (no images of the copies)
        loss = loss + losses.l2_loss(pred_image_feature[: len(rows)], feats["next"][rows])
    opts["dyn"].zero_grad(set_to_none=True)
    loss.backward()
    opts["dyn"].step()
    return {"f": loss.detach()}


def readout_loss(cfg, data, feats, dyn, rows: torch.Tensor) -> torch.Tensor:
    """The residual F's readout against the true states: the step's training states and its rows' next
    states (every image of the file whose state is known)."""
    states = data.state_index[rows]
    feature = torch.cat([feats["f_state"][states], feats["f_next"][rows]])
    truth = torch.cat([data.states_state[states], data.next_state[rows]])
    return dyn.readout_loss(feature, truth)


@torch.no_grad()
def cache_features(cfg, data, ae, f_enc=None, chunk: int = 256) -> dict:
    """State features of every state and of every training row's next state, with the trained encoder
    (`state`, `next`), and F's (`f_state`, `f_next`: its own encoder's where it has one, else the same)."""
    def encode(net, images, vectors):
        parts = [net.encode(ae_input(cfg.state_encoder, images[i:i + chunk], vectors[i:i + chunk], data.state_norm))
                 for i in range(0, len(images), chunk)]
        return torch.cat(parts)

    out = {"state": encode(ae, data.states_image, data.states_state),
           "next": encode(ae, data.next_image, data.next_state)}
    if f_enc is None:
        return out | {"f_state": out["state"], "f_next": out["next"]}
    return out | {"f_state": encode(f_enc, data.states_image, data.states_state),
                  "f_next": encode(f_enc, data.next_image, data.next_state)}
