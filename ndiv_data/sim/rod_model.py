"""The rope's model, shared by both Warp layouts and the NumPy reference (xpbd_rod.py, xpbd_rod_particle.py).

Here: the parameters (RodParams), the push (an impulse spread along the rope), the per-substep
constants the solvers read (RodConstants, one Warp struct, so that every layout and the reference
use the same float32 values), the constraint math as Warp functions, and the geometry a task checks
outcomes with (segment stretch, self contact) and the energy tests trace.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp


@dataclass(frozen=True)
class RodParams:
    num_particles: int = 40
    length: float = 0.6  # m, rest length of the whole rope
    mass: float = 0.06  # kg, the whole rope
    width: float = 0.025  # m, the rope's thickness: drawn, and kept clear of the table edge and keep-out disc
    half_extent: float = 0.5  # m, the table is [-half_extent, half_extent]^2
    gravity: float = 9.81  # m/s^2
    mu_static: float = 0.5
    mu_kinetic: float = 0.4
    bend_compliance: float = 1.0  # m/N; friction holds curvature radii above ~L0^2 / (compliance mu_s m_i g)
    stretch_compliance: float = 0.0  # m/N, inextensible
    stretch_iterations: int = 1  # direct solves per substep
    damping: float = 0.5  # 1/s, air drag on every particle
    contact_width: float = 0.02  # m, sd of the push's spread along the rope
    dt: float = 0.001  # s, substep
    max_steps: int = 3000  # 3 s; a rope not at rest by then has no next state
    rest_speed: float = 1e-3  # m/s
    rest_steps: int = 10
    # the task's hidden valid set and images (not read by the kernels); specs/tasks.md
    cells: str = "shared"  # shared: one set of cells for every state, in the rope's own frame; per_state: each its own
    show_keepout: bool = True  # draw the keep-out disc in the state images

    @property
    def rest_length(self) -> float:
        return self.length / (self.num_particles - 1)

    @property
    def particle_mass(self) -> float:
        return self.mass / self.num_particles


# --- the push -------------------------------------------------------------------------------------
def contact_frame(positions: np.ndarray, arc: np.ndarray, params: RodParams
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contact point, unit tangent and left unit normal (each (N, 2)) at arc length `arc` (N,) m."""
    pos = np.asarray(positions, np.float64).reshape(len(arc), params.num_particles, 2)
    n = pos.shape[1]
    u = np.clip(np.asarray(arc, np.float64) / params.rest_length, 0.0, n - 1 - 1e-9)
    seg = np.minimum(u.astype(np.int64), n - 2)
    frac = (u - seg)[:, None]
    rows = np.arange(len(arc))
    a, b = pos[rows, seg], pos[rows, seg + 1]
    tangent = b - a
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    return a + frac * (b - a), tangent, normal


def push_direction(positions: np.ndarray, actions: np.ndarray, params: RodParams) -> np.ndarray:
    """World direction (N, 2) of pushes (arc, angle, impulse): the left normal turned by `angle` towards the tangent."""
    actions = np.asarray(actions, np.float64)
    _, tangent, normal = contact_frame(positions, actions[:, 0], params)
    angle = actions[:, 1:2]
    return np.cos(angle) * normal + np.sin(angle) * tangent


def push_velocities(positions: np.ndarray, actions: np.ndarray, params: RodParams) -> np.ndarray:
    """Particle velocities (N, P, 2) float32 right after the pushes (the ropes start at rest)."""
    actions = np.asarray(actions, np.float64)
    n = params.num_particles
    arc_i = np.arange(n) * params.rest_length
    weight = np.exp(-0.5 * ((arc_i[None, :] - actions[:, :1]) / params.contact_width) ** 2)
    weight /= weight.sum(axis=1, keepdims=True)
    impulse = push_direction(positions, actions, params) * actions[:, 2:3]
    return (weight[:, :, None] * impulse[:, None, :] / params.particle_mass).astype(np.float32)


# --- the constants of a substep, one kernel argument ---------------------------------------------
@wp.struct
class RodConstants:
    """What the solvers read, derived from RodParams once (float fields are float32 in Warp and NumPy)."""

    w: float  # inverse particle mass, 1/kg
    rest: float  # m, rest length of a segment
    bend_alpha: float  # bend compliance / dt^2
    stretch_alpha: float  # stretch compliance / dt^2
    static_reach: float  # m, the largest substep displacement static friction holds: mu_s g dt^2
    kinetic_step: float  # m, what kinetic friction takes off a sliding displacement: mu_k g dt^2
    keep: float  # the fraction of velocity left after a substep of air drag
    dt: float  # s, substep
    rest_speed: float  # m/s; below it for rest_steps substeps in a row a rope is at rest (< 0: never)
    rest_steps: int
    max_steps: int
    stretch_iterations: int


def rod_constants(params: RodParams, max_steps: int | None = None, rest_speed: float | None = None) -> RodConstants:
    """The constants of `params`; `max_steps`, `rest_speed` override the params' (benchmarks: fixed work)."""
    dt = params.dt
    limit = params.gravity * dt * dt
    c = RodConstants()
    c.w = 1.0 / params.particle_mass
    c.rest = params.rest_length
    c.bend_alpha = params.bend_compliance / (dt * dt)
    c.stretch_alpha = params.stretch_compliance / (dt * dt)
    c.static_reach = params.mu_static * limit
    c.kinetic_step = params.mu_kinetic * limit
    c.keep = max(0.0, 1.0 - params.damping * dt)
    c.dt = dt
    c.rest_speed = params.rest_speed if rest_speed is None else float(rest_speed)
    c.rest_steps = params.rest_steps
    c.max_steps = params.max_steps if max_steps is None else int(max_steps)
    c.stretch_iterations = params.stretch_iterations
    return c


# --- Warp: the constraint math, shared by both layouts ---------------------------------------------
@wp.func
def bend_delta(a: wp.vec2, b: wp.vec2, c: wp.vec2, w: float, alpha_tilde: float):
    """The Lagrange step (a vector) of the bending constraint C = a - 2 b + c, gradient weights 1, -2, 1:
    a, b, c then move by w, -2 w, w times it."""
    curvature = a - 2.0 * b + c
    return curvature * (-1.0 / (6.0 * w + alpha_tilde))


@wp.func
def solve_stretch(p: wp.array2d(dtype=wp.vec2), normal: wp.array2d(dtype=wp.vec2), upper: wp.array2d(dtype=float),
                  rhs: wp.array2d(dtype=float), e: int, w: float, rest: float, alpha_tilde: float):
    """One XPBD step of all stretch constraints of rope `e` at once (a direct tridiagonal solve).

    With C_k = |p_k - p_k+1| - rest and n_k its unit gradient, solve (J W J^T + alpha) lam = -C, where
    J W J^T is tridiagonal (2w on the diagonal, -w n_k . n_k+1 beside it), by the Thomas algorithm,
    then p += W J^T lam. `normal`, `upper`, `rhs` are scratch rows of length >= P - 1.
    """
    m = p.shape[1] - 1
    for k in range(m):
        d = p[e, k] - p[e, k + 1]
        length = wp.length(d)
        if length > 1.0e-9:
            normal[e, k] = d / length
        else:
            normal[e, k] = wp.vec2(0.0, 0.0)
        rhs[e, k] = rest - length
    diag = 2.0 * w + alpha_tilde
    for k in range(m):
        denom = diag
        b = rhs[e, k]
        if k > 0:
            lower = -w * wp.dot(normal[e, k - 1], normal[e, k])
            denom = diag - lower * upper[e, k - 1]
            b = b - lower * rhs[e, k - 1]
        if k < m - 1:
            upper[e, k] = -w * wp.dot(normal[e, k], normal[e, k + 1]) / denom
        else:
            upper[e, k] = 0.0
        rhs[e, k] = b / denom
    lam_next = float(0.0)
    for j in range(m):
        k = m - 1 - j
        lam = rhs[e, k] - upper[e, k] * lam_next
        delta = normal[e, k] * (w * lam)
        p[e, k] = p[e, k] + delta
        p[e, k + 1] = p[e, k + 1] - delta
        lam_next = lam


@wp.func
def table_friction(x: wp.vec2, p: wp.vec2, static_reach: float, kinetic_step: float):
    """Coulomb friction on the substep's displacement: stick below the static reach, else slow by the kinetic step."""
    d = p - x
    dist = wp.length(d)
    if dist <= static_reach:
        return x
    return p - d * (kinetic_step / dist)


# --- energy and geometry of a rope ----------------------------------------------------------------
def rope_energy(x: np.ndarray, v: np.ndarray, params: RodParams) -> np.ndarray:
    """Kinetic plus bending energy (N,) J of ropes x, v (N, P, 2)."""
    x, v = np.asarray(x, np.float64), np.asarray(v, np.float64)
    kinetic = 0.5 * params.particle_mass * np.sum(v * v, axis=(1, 2))
    curvature = x[:, :-2] - 2 * x[:, 1:-1] + x[:, 2:]
    bending = 0.5 * np.sum(curvature * curvature, axis=(1, 2)) / params.bend_compliance
    return kinetic + bending


def segment_stretch(states: np.ndarray, params: RodParams) -> np.ndarray:
    """Largest relative deviation (N,) of a segment length from the rest length."""
    pos = np.asarray(states, np.float64).reshape(len(states), params.num_particles, 2)
    lengths = np.linalg.norm(np.diff(pos, axis=1), axis=2)
    return np.abs(lengths / params.rest_length - 1.0).max(axis=1)


def self_contact(states: np.ndarray, params: RodParams, chunk: int = 4096) -> np.ndarray:
    """(N,) bool: two parts of a rope closer than its width (it would lie on or cross itself).

    The simulation has no self-collision, so such a state is not physical. Checked between particles
    at least pi * width / 2 apart along the rope (at that arc length even the tightest hairpin, two
    strands side by side, keeps them a width apart); a crossing always brings particles within
    rest_length / sqrt(2) < width of each other.
    """
    pos = np.asarray(states, np.float32).reshape(len(states), params.num_particles, 2)
    gap = int(np.ceil(0.5 * np.pi * params.width / params.rest_length))
    i, j = np.triu_indices(pos.shape[1], k=gap)
    out = np.zeros(len(pos), bool)
    for lo in range(0, len(pos), chunk):
        d = pos[lo:lo + chunk, i] - pos[lo:lo + chunk, j]
        out[lo:lo + chunk] = (np.einsum("nkd,nkd->nk", d, d) < params.width ** 2).any(axis=1)
    return out
