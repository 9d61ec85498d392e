"""A learned check of an action's outcome, from the training rows alone: p(outcome valid | image, F's outcome).

    from ndiv_train.sample.outcome_check import fit_check
    run.drawing = ndiv_data.outcomes.drawing(run.data_path)   # the task's drawing of a state alone
    check = fit_check(run, seed=0)                            # 1.5-2 minutes (roller) on one core
    p = check.probability(image, predicted)                   # (m,) for F's next states (m, S) at one image

`ndiv-train evaluate --check` adds the row `<method>+check` (evaluation/method_rows.py, CheckSampler):
ceil(n / KEEP) of G's draws at a state, the n with the highest p kept, in the order drawn.

Rope's and roller's outcome limits (table edge, keep-out disc, self-contact; specs/tasks.md) are a
function of the outcome and of what the state image shows, and no training row names them: every row
of the sparse file is valid. The check is a small convolutional net that sees the state image beside
the task's drawing of F's predicted next state (the object alone, where F says it comes to rest), so
an outcome over the grey disc, off the table or folded onto itself is a local pattern of the pair.

It is fitted positive-unlabelled, case-control (Elkan & Noto 2008): labelled = the training actions at
their own states (all valid), unlabelled = the pooled training actions replayed at the same states (in
a cell, the cells being shared in the object's frame, with an outcome valid or not). Both go through
F, so F's error is alike on both sides, and both use the same images, so an image itself tells nothing.
With r(x) = g / (1 - g) * n_u / n_l the classifier's density ratio of labelled to unlabelled, a valid x
has r = 1 / pi and an invalid one 0, so p(valid | x) = r(x) / c with c the mean of r over the held-out
(validation) rows, clipped to [0, 1]. The images are augmented by the square table's eight symmetries.
Everything here is the trainer's (torch, no Warp): the drawing is passed in.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
import torch.nn.functional as F

from ndiv_data.errors import NdivError
from ndiv_data.io.reader import NdivDataset

KEEP = 0.9  # the fraction of G's draws the `+check` row keeps (roller, 3 fits: SW 0.0516 at 0.9, 0.0615 at 0.8)
REPLAYS = 8  # unlabelled rows per labelled one (32 gave the same held-out ranking, roller seed 0)
STEPS = 300  # more overfits the unlabelled rows (roller seed 0, held-out AUC against the rule 0.88; 0.80 at 1,000)
BATCH = 256
LR = 3e-3
WIDTH = 16
CHUNK = 2048  # pairs per forward pass when scoring


class CheckNet(nn.Module):
    """(B, 6, H, W) in [-1, 1] -> (B,) logit of `labelled`: strided convolutions, then the max and the mean
    over the map (an overlap anywhere counts), then a small MLP."""

    def __init__(self, width: int = WIDTH):
        super().__init__()
        chans = [6, width, 2 * width, 4 * width]
        layers = []
        for a, b in zip(chans[:-1], chans[1:]):
            layers += [nn.Conv2d(a, b, 4, stride=2, padding=1), nn.LeakyReLU(0.2)]
        layers += [nn.Conv2d(chans[-1], chans[-1], 3, padding=1), nn.LeakyReLU(0.2)]
        self.conv = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Linear(2 * chans[-1], 64), nn.LeakyReLU(0.2), nn.Linear(64, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv(x)
        return self.head(torch.cat([h.amax((2, 3)), h.mean((2, 3))], 1))[:, 0]


def pairs_to_tensor(images: np.ndarray, drawn: np.ndarray) -> torch.Tensor:
    """uint8 (B, H, W, 3) state images and (B, H, W, 3) drawings of outcomes -> float (B, 6, H, W) in [-1, 1]."""
    x = torch.as_tensor(np.concatenate([images, drawn], axis=-1))
    return x.permute(0, 3, 1, 2).float().div(127.5).sub(1.0)


def to_pairs(images: np.ndarray, predicted: np.ndarray, drawing) -> torch.Tensor:
    """(B, 6, H, W) pairs of state images (B, H, W, 3) and the drawings of outcomes (B, S) at their size."""
    return pairs_to_tensor(images, drawing(predicted, images.shape[1]))


def symmetry(x: torch.Tensor, k: int) -> torch.Tensor:
    """The k-th (0..7) of the square's eight symmetries on (B, C, H, W): k % 4 quarter turns, then a flip
    when k >= 4."""
    x = torch.rot90(x, k % 4, (2, 3))
    return torch.flip(x, (3,)) if k >= 4 else x


@dataclass
class OutcomeCheck:
    net: CheckNet
    drawing: object  # states (N, S), size -> (N, size, size, 3) uint8: the task's drawing of a state alone
    ratio_scale: float  # n_u / n_l
    c: float  # the mean density ratio over the validation rows (1 / pi for a perfect classifier)
    validation_auc: float  # labelled validation rows against held-back unlabelled ones (a sanity figure)

    @torch.no_grad()
    def probability(self, image: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """(m,) p(outcome valid) of F's next states (m, S), physical units, at one state image (H, W, 3)."""
        predicted = np.asarray(predicted, np.float64)
        if len(predicted) == 0:
            return np.zeros(0)
        images = np.broadcast_to(np.asarray(image, np.uint8)[None], (len(predicted), *np.shape(image)))
        return np.clip(self._ratio(images, predicted) / self.c, 0.0, 1.0)

    def _ratio(self, images: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """(m,) the density ratio of F's next states (m, S) at images (m, H, W, 3); 0 where F gave no outcome."""
        ok = np.isfinite(predicted).all(axis=1)
        out = np.zeros(len(predicted))
        for i in range(0, len(predicted), CHUNK):
            p = np.where(ok[i:i + CHUNK, None], predicted[i:i + CHUNK], 0.0)
            out[i:i + CHUNK] = ratios(self.net, to_pairs(images[i:i + CHUNK], p, self.drawing),
                                      self.ratio_scale)
        return np.where(ok, out, 0.0)


def likeliest(p: np.ndarray, n: int) -> np.ndarray:
    """Indices of the n highest of p (ties: the first), in the order drawn."""
    return np.sort(np.argsort(-np.asarray(p), kind="stable")[:n])


def training_pairs(run, replays: int, rng) -> dict:
    """The labelled rows (train split, and the validation split held out) and the unlabelled ones: each
    state's image, F's outcome, the state and the normalised action. {split: (images (n, H, W, 3) uint8,
    predicted (n, S), states (n, S), actions (n, A))}."""
    with NdivDataset(run.data_path) as ds:
        index, states, images = ds.array("state_index"), ds.array("states/state"), ds.array("states/image")
        actions = ds.normalize_action(ds.array("action")).astype(np.float32)
        train, val = ds.split("train"), ds.split("val")
    if images.ndim != 4:
        raise NdivError(f"the outcome check reads state images: {run.data_path} has none")
    pooled = actions[train]
    out: dict[str, list] = {k: [] for k in ("labelled", "val", "unlabelled", "unlabelled_val")}
    for row in np.unique(index[train]):
        mine = {"labelled": train[index[train] == row], "val": val[index[val] == row]}
        n = len(mine["labelled"])
        draws = {"labelled": actions[mine["labelled"]], "val": actions[mine["val"]],
                 "unlabelled": pooled[rng.integers(0, len(pooled), replays * n)],
                 "unlabelled_val": pooled[rng.integers(0, len(pooled), max(1, len(mine["val"])) * replays)]}
        for name, a in draws.items():
            if len(a) == 0:
                continue
            predicted = run.predict_next_state(states[row][None], images[row][None], a[None])[0]
            out[name].append((np.repeat(images[row][None], len(a), 0), predicted.astype(np.float64),
                              np.repeat(states[row][None], len(a), 0), a))
    return {k: tuple(np.concatenate(part) for part in zip(*v)) for k, v in out.items() if v}


def auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """The probability that a positive scores above a negative (ties count half)."""
    scores = np.concatenate([positive, negative])
    _, inverse, counts = np.unique(scores, return_inverse=True, return_counts=True)
    starts = np.cumsum(counts) - counts  # ties get their mean rank
    ranks = starts[inverse] + (counts[inverse] + 1) / 2
    n_p, n_n = len(positive), len(negative)
    return float((ranks[:n_p].sum() - n_p * (n_p + 1) / 2) / (n_p * n_n))


def fit_pairs(pairs: dict, seed: int = 0, steps: int = STEPS, lr: float = LR, width: int = WIDTH):
    """(net, n_u / n_l, c, validation AUC) of a check fitted on {"labelled", "unlabelled"[, "val",
    "unlabelled_val"]: (B, 6, H, W) tensors}, c over "val" (else "labelled"), the AUC nan without "val"."""
    generator = np.random.default_rng(seed)
    torch.manual_seed(seed)
    x = torch.cat([pairs["labelled"], pairs["unlabelled"]])
    y = torch.cat([torch.ones(len(pairs["labelled"])), torch.zeros(len(pairs["unlabelled"]))])
    net = CheckNet(width)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    for _ in range(steps):
        idx = torch.as_tensor(generator.integers(0, len(x), BATCH))
        loss = F.binary_cross_entropy_with_logits(net(symmetry(x[idx], int(generator.integers(0, 8)))), y[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    net.eval()
    scale = len(pairs["unlabelled"]) / len(pairs["labelled"])
    val = ratios(net, pairs.get("val", pairs["labelled"]), scale)
    c = max(float(val.mean()), 1e-12)
    score = auc(val, ratios(net, pairs["unlabelled_val"], scale)) if "val" in pairs and "unlabelled_val" in pairs \
        else float("nan")
    return net, scale, c, score


@torch.no_grad()
def ratios(net: CheckNet, x: torch.Tensor, scale: float) -> np.ndarray:
    """(B,) the density ratio labelled / unlabelled, g / (1 - g) * n_u / n_l, of pairs (B, 6, H, W)."""
    out = []
    for i in range(0, len(x), CHUNK):
        g = torch.sigmoid(net(x[i:i + CHUNK])).double().numpy()
        out.append(g / np.maximum(1 - g, 1e-12) * scale)
    return np.concatenate(out) if out else np.zeros(0)


def fit_check(run, seed: int = 0, steps: int = STEPS, replays: int = REPLAYS, lr: float = LR,
              width: int = WIDTH) -> OutcomeCheck:
    """The outcome check of a run's training file, through the run's F (its f_current as set)."""
    if run.drawing is None:
        raise NdivError("the outcome check draws F's outcomes on the task's drawing: set run.drawing "
                        "(ndiv_data.outcomes.drawing(run.data_path)) first")
    data = training_pairs(run, replays, np.random.default_rng(seed))
    pairs = {k: to_pairs(im, p, run.drawing) for k, (im, p, _, _) in data.items()}
    net, ratio_scale, c, score = fit_pairs(pairs, seed, steps, lr, width)
    return OutcomeCheck(net, run.drawing, ratio_scale, c, score)
