"""Render and compare: a chain state (the rope) fitted to its image, from F's read-out.

F's learned read-out of a held-out rope is 2.0-2.6 cm off per particle (docs/results.md), while a
64 x 64 image holds the rope to a fraction of its 1.7 cm pixels. `fit_chain` moves the chain's points
until a soft rendering of them matches the image: the rope a stroke with flat ends, its first point
(the marked end) a dot drawn over it (specs/tasks.md, "Images"). It compares the two blurred, coarse to
fine, with Adam, and after every step projects each segment back to its rest length, since the rope
barely stretches (more than 1% is outside the outcome limits). On rope's held-out states it reads the
rope 0.42-0.48 cm off per particle, by seed ("Rope's forward model", docs/results.md); at the truth
this drawing's best match is itself 0.27 cm off, and chain_refine.py takes the fit on to 0.08-0.10 cm
on the task's own drawing.

What the image shows is calibrated once, from training images whose states are known (`calibrate`):
the table's, the rope's, the end's and the keep-out disc's colours, the stroke's and the dot's widths
in pixels, and the softness of their edges. The view is the spec's: the table and an 8% margin. Both
drawings are compared as coverage: each pixel's colour is unmixed into how much rope and how much dot
it shows over the table, with the disc's colour as a third component, so the disc, the table's rim
and the floor show no rope and do not pull it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

VIEW_MARGIN = 1.08  # specs/tasks.md: the table fills the view with an 8% margin
SCHEDULE = ((3.0, 150), (2.0, 150), (1.0, 150), (0.5, 100))  # (blur sigma in pixels, Adam steps), coarse to fine
CALIBRATION_IMAGES = 16
STEP = 0.1  # Adam's step, in pixels per pixel of blur: finer blur, finer steps
STEP_FLOOR = 0.5  # blur below this (a sigma-0 stage) steps as this blur does
OTHER_COLOUR_GAP = 0.1  # a pixel this far from the table's colour (RGB in [0, 1]) is not the table


@dataclass
class Appearance:
    """How a chain is drawn: colours in [0, 1] RGB, widths in pixels, and the image's geometry."""

    table: torch.Tensor  # (3,)
    body: torch.Tensor  # (3,) the rope
    end: torch.Tensor  # (3,) the dot on its first point
    other: torch.Tensor  # (3,) what else lies on the table (the keep-out disc); the table's colour if nothing
    half_width: torch.Tensor  # () stroke half-width, px
    end_radius: torch.Tensor  # () the end dot's radius, px
    softness: torch.Tensor  # () edge ramp width, px
    size: int
    view_half: float  # m: the image shows [-view_half, view_half]^2
    table_half: float  # m: the table is [-table_half, table_half]^2

    @property
    def pixel(self) -> float:
        """m: one pixel's width."""
        return 2.0 * self.view_half / self.size

    def shape(self) -> list[torch.Tensor]:
        return [self.half_width, self.end_radius, self.softness]


def pixel_centres(size: int, view_half: float, dtype=torch.float32) -> torch.Tensor:
    """(size * size, 2) world (x, y) of each pixel's centre, row-major, row 0 at the top (y up)."""
    j = torch.arange(size, dtype=dtype)
    xs = (j / (0.5 * size) - 1.0) * view_half
    ys = (1.0 - j / (0.5 * size)) * view_half
    yy, xx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([xx, yy], -1).reshape(-1, 2)


def segment_distance(grid: torch.Tensor, points: torch.Tensor, cap: torch.Tensor | float | None = None) -> torch.Tensor:
    """(B, HW) distance from each pixel centre (HW, 2) to the polyline through points (B, P, 2). With
    `cap` (a half-width, m) its two ends are flat, as a filled stroke's are: past an end, a pixel's
    distance is the larger of its distance from the end segment's line and cap plus how far past it is."""
    a, ab = points[:, :-1], points[:, 1:] - points[:, :-1]
    ap = grid[None, :, None, :] - a[:, None]
    length2 = (ab * ab).sum(-1).clamp_min(1e-12)[:, None]
    t_raw = (ap * ab[:, None]).sum(-1) / length2
    t = t_raw.clamp(0, 1)
    dist = (ap - t[..., None] * ab[:, None]).norm(dim=-1)  # (B, HW, P - 1)
    if cap is not None:
        length = length2.sqrt()
        across = (ap[..., 0] * ab[:, None, :, 1] - ap[..., 1] * ab[:, None, :, 0]).abs() / length
        first = torch.where(t_raw[..., 0] < 0, torch.maximum(across[..., 0], cap - t_raw[..., 0] * length[..., 0]),
                            dist[..., 0])
        last = torch.where(t_raw[..., -1] > 1,
                           torch.maximum(across[..., -1], cap + (t_raw[..., -1] - 1) * length[..., -1]), dist[..., -1])
        dist = torch.cat([first[..., None], dist[..., 1:-1], last[..., None]], -1)
    return dist.min(-1).values


def coverage(images, look: Appearance, grid: torch.Tensor) -> torch.Tensor:
    """(B, H, W, 2) how much of each pixel the rope and the end's dot cover, unmixed from its colour
    (least squares over the rope's, the dot's and the other colour against the table's), clipped to
    [0, 1]; zero off the table (its rim and the floor)."""
    rgb = to_unit(images) - look.table
    basis = torch.stack([look.body, look.end, look.other], 1) - look.table[:, None]  # (3, 3)
    mix = rgb.reshape(-1, 3) @ torch.linalg.pinv(basis).T
    on_table = (grid.abs() < look.table_half - look.pixel).all(-1).to(rgb.dtype)
    return (mix[:, :2].clamp(0, 1).reshape(len(rgb), -1, 2) * on_table[None, :, None]).reshape(*rgb.shape[:3], 2)


def soft_render(points: torch.Tensor, look: Appearance, grid: torch.Tensor) -> torch.Tensor:
    """(B, H, W, 2) the coverage of the chains' stroke (its ends flat) and of their first point's dot: it
    ramps linearly over `softness` pixels at their edges; the dot is drawn over the stroke, as the task's
    renderer does."""
    pixel = look.pixel
    soft = look.softness.abs().clamp_min(0.2)
    stroke = segment_distance(grid, points, look.half_width * pixel) / pixel
    body = ((look.half_width - stroke) / soft + 0.5).clamp(0, 1)
    dot = ((look.end_radius - (grid[None] - points[:, :1]).norm(dim=-1) / pixel) / soft + 0.5).clamp(0, 1)
    return torch.stack([body * (1 - dot), dot], -1).reshape(len(points), look.size, look.size, 2)


def blur(images: torch.Tensor, sigma: float) -> torch.Tensor:
    """(B, H, W, C) separable Gaussian blur, edges replicated; sigma 0 returns the images."""
    if sigma <= 0:
        return images
    k = 2 * int(3 * sigma) + 1
    g = torch.exp(-0.5 * ((torch.arange(k, dtype=images.dtype) - k // 2) / sigma) ** 2)
    g = g / g.sum()
    b, h, w, c = images.shape
    x = images.permute(0, 3, 1, 2).reshape(b * c, 1, h, w)
    x = F.conv2d(F.pad(x, (k // 2,) * 4, mode="replicate"), g.view(1, 1, 1, k))
    x = F.conv2d(x, g.view(1, 1, k, 1))
    return x.reshape(b, c, h, w).permute(0, 2, 3, 1)


def to_unit(images) -> torch.Tensor:
    """uint8 (B, H, W, 3) -> float (B, H, W, 3) in [0, 1]."""
    return torch.as_tensor(np.asarray(images), dtype=torch.float32) / 255.0


def project_lengths(points: torch.Tensor, rest: float, sweeps: int = 5) -> None:
    """In place: move each segment's two ends along it, half the excess each, to length `rest`; even
    segments, then odd ones (no two in a pass share a point), `sweeps` times."""
    for _ in range(sweeps):
        for parity in (0, 1):
            a, b = points[:, parity:-1:2], points[:, parity + 1::2]
            n = min(a.shape[1], b.shape[1])
            d = b[:, :n] - a[:, :n]
            length = d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
            fix = 0.5 * (length - rest) * d / length
            points[:, parity:parity + 2 * n:2] += fix
            points[:, parity + 1:parity + 1 + 2 * n:2] -= fix


@torch.enable_grad()
def calibrate(images, chains, table_half: float, width: float, steps: int = 200) -> Appearance:
    """The appearance of training `images` (B, H, W, 3) uint8 whose true `chains` (B, P, 2) m are known:
    the colours are medians (the table of every pixel; the rope of the pixels on its centre line, away
    from the end; the end of the pixel at the first point; the other colour of the table's pixels far from
    the rope that are not the table's), then the widths and the softness by Adam on the squared error
    of the coverage."""
    images, chains = np.asarray(images)[:CALIBRATION_IMAGES], np.asarray(chains)[:CALIBRATION_IMAGES]
    rgb = to_unit(images).reshape(len(images), -1, 3)
    pts = torch.as_tensor(chains, dtype=torch.float32)
    size, view_half = images.shape[1], VIEW_MARGIN * table_half
    grid, pixel = pixel_centres(size, view_half), 2.0 * view_half / size
    line, end = segment_distance(grid, pts) / pixel, (grid[None] - pts[:, :1]).norm(dim=-1) / pixel
    table = rgb.reshape(-1, 3).median(0).values
    far = (line > 4) & (grid.abs() < table_half - 2 * pixel).all(-1)[None]
    others = rgb[far & ((rgb - table).norm(dim=-1) > OTHER_COLOUR_GAP)]
    look = Appearance(table=table, body=rgb[(line < 0.3) & (end > 3 * width / pixel)].median(0).values,
                      end=rgb[torch.arange(len(rgb)), end.argmin(1)].median(0).values,
                      other=others.median(0).values if len(others) else table.clone(),
                      half_width=torch.tensor(0.5 * width / pixel), end_radius=torch.tensor(0.6 * width / pixel),
                      softness=torch.tensor(1.0), size=size, view_half=view_half, table_half=table_half)
    obs = coverage(images, look, grid)
    for p in look.shape():
        p.requires_grad_(True)
    opt = torch.optim.Adam(look.shape(), lr=0.02)
    for _ in range(steps):
        loss = (soft_render(pts, look, grid) - obs).pow(2).sum((1, 2, 3)).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    for p in look.shape():
        p.requires_grad_(False)
    return look


@torch.enable_grad()
def fit_chain(images, init, look: Appearance, rest: float, schedule=SCHEDULE) -> np.ndarray:
    """(B, P, 2) m: the chains of `images` (B, H, W, 3) uint8, from `init` (B, P, 2) m (F's read-out),
    fitted by render and compare with segments held at `rest` m."""
    grid, pixel = pixel_centres(look.size, look.view_half), look.pixel
    obs = coverage(images, look, grid)
    points = torch.as_tensor(np.asarray(init), dtype=torch.float32).clone()
    points.requires_grad_(True)
    for sigma, steps in schedule:
        target = blur(obs, sigma)
        opt = torch.optim.Adam([points], lr=STEP * max(sigma, STEP_FLOOR) * pixel)
        for _ in range(steps):
            loss = (blur(soft_render(points, look, grid), sigma) - target).pow(2).sum((1, 2, 3)).sum()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            with torch.no_grad():
                project_lengths(points, rest)
    return points.detach().numpy().astype(np.float32)
