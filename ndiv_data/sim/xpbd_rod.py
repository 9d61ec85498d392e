"""A rope lying on a table: a chain of P particles simulated with XPBD in small substeps.

Each substep of length dt, for every rope (one candidate push):

    p_i <- x_i + v_i dt                                     predict
    bending   C_i = p_i-1 - 2 p_i + p_i+1 (a vector)        soft: compliance `bend_compliance` (m/N),
                                                            Gauss-Seidel in three colours (i mod 3)
    stretch   C_k = |p_k - p_k+1| - rest_length             stiff: all P-1 constraints of a rope solved
                                                            at once, a tridiagonal system (Thomas
                                                            algorithm), `stretch_iterations` times
    friction  d_i = p_i - x_i:  |d_i| <= mu_s g dt^2  =>  p_i <- x_i             static (sticks)
                                else  p_i <- p_i - mu_k g dt^2 d_i / |d_i|       kinetic (slides)
    v_i <- (p_i - x_i) / dt * (1 - damping dt);   x_i <- p_i

Friction acts on the whole displacement of the substep, last, so that static friction holds a rope
against its own bending stiffness and tension, as a real rope lies curved on a table; at rest the
displacement is exactly zero. The direct stretch solve keeps every segment within ~0.1% of its rest
length even right after a hard push, where Gauss-Seidel sweeps along a 40-particle chain fall behind.

A push (arc, angle, impulse) is an impulse spread over the particles near the contact point
(Gaussian in arc length, sd `contact_width`): the total momentum is the impulse. Every rope is
simulated until it is at rest (all particles slower than `rest_speed` for `rest_steps` substeps in a
row), each on its own: a rope at rest is frozen, so its result does not depend on which other ropes
share the batch.

Two Warp layouts compute the same numbers: `env` (one thread per rope: the whole simulation in one
launch, each rope leaving its loop when at rest) and `particle` (one thread per particle or bending
constraint, a launch per colour per substep, in xpbd_rod_particle.py; the chain solve stays one thread
per rope). On a CPU the first is faster (benchmarks/bench_rope.py), so it is the default.
`simulate_numpy` is the same substep in float32 NumPy, vectorised over ropes: the reference for tests
and benchmarks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ndiv_data.sim.warp_setup import init_warp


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


# --- layout `env`: one thread per rope, the whole simulation in one launch -------------------------
@wp.kernel
def simulate_ropes(
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    p: wp.array2d(dtype=wp.vec2),
    normal: wp.array2d(dtype=wp.vec2),
    upper: wp.array2d(dtype=float),
    rhs: wp.array2d(dtype=float),
    w: float,
    rest: float,
    bend_alpha: float,
    stretch_alpha: float,
    stretch_iterations: int,
    static_reach: float,
    kinetic_step: float,
    dt: float,
    keep: float,
    max_steps: int,
    rest_speed: float,
    rest_steps: int,
    steps_taken: wp.array(dtype=wp.int32),
):
    e = wp.tid()
    n = x.shape[1]
    calm = int(0)
    taken = int(max_steps)
    for step in range(max_steps):
        for i in range(n):
            p[e, i] = x[e, i] + v[e, i] * dt
        for colour in range(3):
            for i in range(colour + 1, n - 1, 3):
                lam = bend_delta(p[e, i - 1], p[e, i], p[e, i + 1], w, bend_alpha)
                p[e, i - 1] = p[e, i - 1] + lam * w
                p[e, i] = p[e, i] - lam * (2.0 * w)
                p[e, i + 1] = p[e, i + 1] + lam * w
        for it in range(stretch_iterations):
            solve_stretch(p, normal, upper, rhs, e, w, rest, stretch_alpha)
        fastest = float(0.0)
        for i in range(n):
            moved = table_friction(x[e, i], p[e, i], static_reach, kinetic_step)
            vi = (moved - x[e, i]) * (keep / dt)
            v[e, i] = vi
            x[e, i] = moved
            fastest = wp.max(fastest, wp.length(vi))
        if fastest < rest_speed:
            calm += 1
        else:
            calm = 0
        if calm >= rest_steps:
            taken = step + 1
            break
    steps_taken[e] = taken


def _constants(params: RodParams) -> dict:
    dt = params.dt
    limit = params.gravity * dt * dt
    return {
        "w": 1.0 / params.particle_mass,
        "rest": params.rest_length,
        "bend_alpha": params.bend_compliance / (dt * dt),
        "stretch_alpha": params.stretch_compliance / (dt * dt),
        "static_reach": params.mu_static * limit,
        "kinetic_step": params.mu_kinetic * limit,
        "keep": max(0.0, 1.0 - params.damping * dt),
    }


def simulate_warp(states: np.ndarray, actions: np.ndarray, params: RodParams, device: str = "cpu",
                  layout: str = "env", max_steps: int | None = None, rest_speed: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Final particle positions (N, 2P) and substeps taken (N,) of ropes `states` hit by pushes `actions`.

    A rope that is not at rest after `max_steps` reports max_steps (the caller decides what that
    means). `rest_speed` < 0 disables the rest test (fixed work, for benchmarks).
    """
    init_warp()
    n_env, n = len(states), params.num_particles
    max_steps = params.max_steps if max_steps is None else int(max_steps)
    rest_speed = params.rest_speed if rest_speed is None else float(rest_speed)
    if n_env == 0:
        return np.zeros((0, 2 * n), np.float32), np.zeros(0, np.int32)
    start = np.ascontiguousarray(np.asarray(states, np.float32).reshape(n_env, n, 2))
    x = wp.array(start, dtype=wp.vec2, device=device)
    v = wp.array(push_velocities(start, actions, params), dtype=wp.vec2, device=device)
    p = wp.zeros_like(x)
    steps = wp.full(n_env, max_steps, dtype=wp.int32, device=device)
    normal = wp.zeros_like(x)
    upper = wp.zeros((n_env, n), dtype=float, device=device)
    rhs = wp.zeros((n_env, n), dtype=float, device=device)
    c = _constants(params)
    if layout == "env":
        wp.launch(simulate_ropes, dim=n_env, device=device, inputs=[
            x, v, p, normal, upper, rhs, c["w"], c["rest"], c["bend_alpha"], c["stretch_alpha"],
            params.stretch_iterations, c["static_reach"], c["kinetic_step"], params.dt, c["keep"], max_steps,
            rest_speed, params.rest_steps, steps])
    elif layout == "particle":
        from ndiv_data.sim.xpbd_rod_particle import run_particle_layout

        run_particle_layout(x, v, p, normal, upper, rhs, steps, c, params, max_steps, rest_speed, device)
    else:
        raise ValueError(f"unknown layout {layout!r} (env or particle)")
    return x.numpy().reshape(n_env, 2 * n), steps.numpy()


# --- NumPy reference: the same substep, vectorised over ropes and over each colour -----------------
def simulate_numpy(states: np.ndarray, actions: np.ndarray, params: RodParams, max_steps: int | None = None,
                   rest_speed: float | None = None, trace: bool = False):
    """As simulate_warp, in float32 NumPy.

    With trace=True also returns, per substep (row 0: right after the push), the mechanical energy
    (T, N) J and the largest relative segment stretch (T, N) of every rope.
    """
    f32 = np.float32
    n_env, n = len(states), params.num_particles
    max_steps = params.max_steps if max_steps is None else int(max_steps)
    rest_speed = f32(params.rest_speed if rest_speed is None else rest_speed)
    c = {k: f32(v) for k, v in _constants(params).items()}
    w, dt = c["w"], f32(params.dt)
    x = np.asarray(states, f32).reshape(n_env, n, 2).copy()
    v = push_velocities(x, actions, params)
    active = np.ones(n_env, bool)
    calm = np.zeros(n_env, np.int64)
    steps = np.full(n_env, max_steps, np.int32)
    energies, stretches = [rope_energy(x, v, params)], [segment_stretch(x, params)]
    for step in range(max_steps):
        idx = np.flatnonzero(active)
        if len(idx) == 0:
            break
        xa, va = x[idx], v[idx]
        p = xa + va * dt
        for colour in range(3):
            mid = np.arange(colour + 1, n - 1, 3)
            lam = (p[:, mid - 1] - f32(2) * p[:, mid] + p[:, mid + 1]) * (f32(-1) / (f32(6) * w + c["bend_alpha"]))
            p[:, mid - 1] += lam * w
            p[:, mid] -= lam * (f32(2) * w)
            p[:, mid + 1] += lam * w
        for _ in range(params.stretch_iterations):
            p = _solve_stretch_numpy(p, w, c["rest"], c["stretch_alpha"])
        d = p - xa
        dist = np.sqrt(np.sum(d * d, axis=2, keepdims=True))
        slide = p - d * (c["kinetic_step"] / np.maximum(dist, f32(1e-30)))
        p = np.where(dist <= c["static_reach"], xa, slide)
        va = (p - xa) * (c["keep"] / dt)
        x[idx], v[idx] = p, va
        fastest = np.sqrt(np.sum(va * va, axis=2)).max(axis=1)
        calm[idx] = np.where(fastest < rest_speed, calm[idx] + 1, 0)
        done = idx[calm[idx] >= params.rest_steps]
        active[done] = False
        steps[done] = step + 1
        if trace:
            energies.append(rope_energy(x, v, params))
            stretches.append(segment_stretch(x, params))
    out = x.reshape(n_env, 2 * n)
    if trace:
        return out, steps, np.stack(energies), np.stack(stretches)
    return out, steps


def _solve_stretch_numpy(p: np.ndarray, w, rest, alpha_tilde) -> np.ndarray:
    """solve_stretch for ropes p (N, P, 2) float32, vectorised over ropes, sequential along them."""
    f32 = np.float32
    m = p.shape[1] - 1
    d = p[:, :-1] - p[:, 1:]
    length = np.sqrt(np.sum(d * d, axis=2))
    normal = np.where((length > f32(1e-9))[:, :, None], d / np.maximum(length, f32(1e-9))[:, :, None], f32(0))
    rhs = rest - length
    upper = np.zeros_like(rhs)
    diag = f32(2) * w + alpha_tilde
    for k in range(m):
        denom = np.full(len(p), diag, f32)
        b = rhs[:, k]
        if k > 0:
            lower = -w * np.sum(normal[:, k - 1] * normal[:, k], axis=1)
            denom = diag - lower * upper[:, k - 1]
            b = b - lower * rhs[:, k - 1]
        if k < m - 1:
            upper[:, k] = -w * np.sum(normal[:, k] * normal[:, k + 1], axis=1) / denom
        rhs[:, k] = b / denom
    p = p.copy()
    lam_next = np.zeros(len(p), f32)
    for k in range(m - 1, -1, -1):
        lam = rhs[:, k] - upper[:, k] * lam_next
        delta = normal[:, k] * (w * lam)[:, None]
        p[:, k] += delta
        p[:, k + 1] -= delta
        lam_next = lam
    return p


def rope_energy(x: np.ndarray, v: np.ndarray, params: RodParams) -> np.ndarray:
    """Kinetic plus bending energy (N,) J of ropes x, v (N, P, 2)."""
    x, v = np.asarray(x, np.float64), np.asarray(v, np.float64)
    kinetic = 0.5 * params.particle_mass * np.sum(v * v, axis=(1, 2))
    curvature = x[:, :-2] - 2 * x[:, 1:-1] + x[:, 2:]
    bending = 0.5 * np.sum(curvature * curvature, axis=(1, 2)) / params.bend_compliance
    return kinetic + bending


# --- geometry of a rope, for outcome checks --------------------------------------------------------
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
