"""A chain's fit refined on the task's own drawing: render and compare with the renderer that drew the image.

`chain_fit.fit_chain` compares the image with a soft drawing calibrated from training images; at the
truth that drawing's best match is itself 0.27 cm off per particle (rope, seed 0's held-out states), so
the fit cannot come closer than that. Where the task's own drawing is at hand (`ndiv_data.outcomes.drawing`,
passed in by the code that composes the two packages: the trainer does not import the tasks), this
module takes the soft fit the rest of the way. The drawing is OpenCV's and not differentiable, so:

1. a slide along the rope: the rope's pixels barely change when it slides along itself, only its two
   ends do, and that is where the soft fit is most off; the slide of least error within a pixel either
   way comes first;
2. Levenberg-Marquardt on the points, its Jacobian by central differences of the drawing, coarse to fine
   (the images Gaussian-blurred by 1, 0.5 and 0 pixels), with each segment's length held near its rest
   length and a weak bending prior as extra residuals: the last segment's direction is barely seen in the
   image (its flat end is three pixels across), and without the prior the free end wanders; then the
   segments are projected back to their rest length. Both steps run twice (ROUNDS).

The drawing draws the state alone: the keep-out disc is left out, so its pixels add the same error to
every candidate. On rope (seed 0's F run, its 10 held-out states) the fit goes from 0.45 to 0.09 cm
per particle; docs/results.md has every seed.
"""
from __future__ import annotations

from typing import Callable

import cv2
import numpy as np
import torch

from ndiv_train.sample.chain_fit import project_lengths

SLIDE_PIXELS = 1.0  # the slide search covers this far either way along the rope
SLIDE_STEPS = 61
SLIDE_BLUR = 0.5  # px
SCHEDULE = (1.0, 0.5, 0.0)  # Gaussian blur of both images, px, coarse to fine
ITERATIONS = 20  # Levenberg-Marquardt steps at most per blur
DIFF_STEP = 0.3  # px: a point's move in the central differences
LENGTH_WEIGHT = 1000.0  # residual per pixel of a segment's length off its rest length (an image residual is 0-255)
BEND_WEIGHT = 150.0  # residual per pixel of a point's second difference: the bending prior
DAMPING = (1e-3, 0.3, 10.0, 1e4)  # Levenberg-Marquardt: initial, factor on a better step, on a worse one, give up
ROUNDS = 2  # slide, then Levenberg-Marquardt, twice: the first slide is chosen before the rope's shape is right
PROJECTION_SWEEPS = 200  # the last projection to rest length: one chain, so the sweeps cost nothing


def slide(points: np.ndarray, arc: float) -> np.ndarray:
    """(P, 2): the chain slid `arc` m along itself (towards its last point): each point moved to the
    chain's point `arc` further on, the end segments extended past the ends."""
    points = np.asarray(points, np.float64)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    start = np.concatenate([[0.0], np.cumsum(seg)])  # each point's arc length
    at = start + arc
    i = np.clip(np.searchsorted(start[1:], at, side="right"), 0, len(seg) - 1)
    t = (at - start[i]) / seg[i]
    return points[i] + t[:, None] * (points[i + 1] - points[i])


def _blurred(images: np.ndarray, sigma: float) -> np.ndarray:
    images = np.asarray(images, np.float32)
    if sigma > 0:
        images = np.stack([cv2.GaussianBlur(img, (0, 0), sigma) for img in images])
    return images.astype(np.float64)


def _second_difference(n: int) -> np.ndarray:
    """(2 (n - 2), 2 n): the second difference of n points, x and y interleaved."""
    d = np.zeros((n - 2, n))
    for i in range(n - 2):
        d[i, i:i + 3] = (1.0, -2.0, 1.0)
    return np.kron(d, np.eye(2))


def _constraints(x: np.ndarray, rest: float, pixel: float, bend: np.ndarray):
    """The length and bending residuals of points `x` (2 P,) and their Jacobian."""
    points = x.reshape(-1, 2)
    d = np.diff(points, axis=0)
    length = np.linalg.norm(d, axis=1)
    u = d / np.maximum(length, 1e-12)[:, None]
    jac = np.zeros((len(d), x.size))
    for i in range(len(d)):
        jac[i, 2 * i:2 * i + 2], jac[i, 2 * i + 2:2 * i + 4] = -u[i], u[i]
    residual = np.concatenate([LENGTH_WEIGHT * (length - rest), BEND_WEIGHT * bend @ x]) / pixel
    return residual, np.concatenate([LENGTH_WEIGHT * jac, BEND_WEIGHT * bend]) / pixel


def refine_chain(image: np.ndarray, points: np.ndarray, draw: Callable[[np.ndarray], np.ndarray], rest: float,
                 pixel: float) -> np.ndarray:
    """(P, 2) m: the chain `points` (P, 2) of `image` (H, W, 3) uint8 refined on `draw`, the task's drawing
    of chains (n, P, 2) -> (n, H, W, 3) uint8; `rest` m a segment's length, `pixel` m a pixel's width."""
    x = np.asarray(points, np.float64)
    for _ in range(ROUNDS):
        x = _levenberg_marquardt(image, _best_slide(image, x, draw, pixel), draw, rest, pixel)
    chain = torch.as_tensor(x[None])
    project_lengths(chain, rest, sweeps=PROJECTION_SWEEPS)
    return chain[0].numpy()


def _best_slide(image, points, draw, pixel) -> np.ndarray:
    """The chain slid along itself by the arc, within SLIDE_PIXELS either way, whose drawing is nearest the image."""
    arcs = np.linspace(-SLIDE_PIXELS, SLIDE_PIXELS, SLIDE_STEPS) * pixel
    candidates = np.stack([slide(points, a) for a in arcs])
    error = ((_blurred(draw(candidates), SLIDE_BLUR) - _blurred(image[None], SLIDE_BLUR)) ** 2).sum((1, 2, 3))
    return candidates[int(np.argmin(error))]


def _levenberg_marquardt(image, points, draw, rest, pixel) -> np.ndarray:
    """The chain's points moved by Levenberg-Marquardt on the drawing's error, coarse to fine."""
    x = points.ravel()
    n = x.size
    bend, step = _second_difference(n // 2), DIFF_STEP * pixel
    moves = np.eye(n) * step
    for sigma in SCHEDULE:
        target = _blurred(image[None], sigma)[0].ravel()

        def residual(x):
            image_part = _blurred(draw(x.reshape(1, -1, 2)), sigma)[0].ravel() - target
            return np.concatenate([image_part, _constraints(x, rest, pixel, bend)[0]])

        damping, better, worse, give_up = DAMPING
        r = residual(x)
        cost = r @ r
        for _ in range(ITERATIONS):
            drawn = _blurred(draw(np.concatenate([x + moves, x - moves]).reshape(2 * n, -1, 2)), sigma)
            jac = np.concatenate([((drawn[:n] - drawn[n:]).reshape(n, -1) / (2 * step)).T,
                                  _constraints(x, rest, pixel, bend)[1]])
            normal, gradient = jac.T @ jac, jac.T @ r
            while damping < give_up:
                trial = x - np.linalg.solve(normal + damping * np.diag(np.diag(normal) + 1e-9), gradient)
                r_trial = residual(trial)
                if r_trial @ r_trial < cost:
                    x, r, cost, damping = trial, r_trial, r_trial @ r_trial, damping * better
                    break
                damping *= worse
            else:
                break  # no better step at this blur
    return x.reshape(-1, 2)
