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
and benchmarks. The parameters, the push, the constraint math and the substep constants (one Warp
struct, read by every layout and the reference alike) are rod_model.py's.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from ndiv_data.sim.rod_model import (RodConstants, RodParams, bend_delta, push_velocities, rod_constants, rope_energy,
                                     segment_stretch, solve_stretch, table_friction)
from ndiv_data.sim.warp_setup import init_warp
from ndiv_data.sim.xpbd_rod_particle import run_particle_layout


# --- layout `env`: one thread per rope, the whole simulation in one launch -------------------------
@wp.kernel
def simulate_ropes(
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    p: wp.array2d(dtype=wp.vec2),
    normal: wp.array2d(dtype=wp.vec2),
    upper: wp.array2d(dtype=float),
    rhs: wp.array2d(dtype=float),
    c: RodConstants,
    steps_taken: wp.array(dtype=wp.int32),
):
    e = wp.tid()
    n = x.shape[1]
    calm = int(0)
    taken = int(c.max_steps)
    for step in range(c.max_steps):
        for i in range(n):
            p[e, i] = x[e, i] + v[e, i] * c.dt
        for colour in range(3):
            for i in range(colour + 1, n - 1, 3):
                lam = bend_delta(p[e, i - 1], p[e, i], p[e, i + 1], c.w, c.bend_alpha)
                p[e, i - 1] = p[e, i - 1] + lam * c.w
                p[e, i] = p[e, i] - lam * (2.0 * c.w)
                p[e, i + 1] = p[e, i + 1] + lam * c.w
        for it in range(c.stretch_iterations):
            solve_stretch(p, normal, upper, rhs, e, c.w, c.rest, c.stretch_alpha)
        fastest = float(0.0)
        for i in range(n):
            moved = table_friction(x[e, i], p[e, i], c.static_reach, c.kinetic_step)
            vi = (moved - x[e, i]) * (c.keep / c.dt)
            v[e, i] = vi
            x[e, i] = moved
            fastest = wp.max(fastest, wp.length(vi))
        if fastest < c.rest_speed:
            calm += 1
        else:
            calm = 0
        if calm >= c.rest_steps:
            taken = step + 1
            break
    steps_taken[e] = taken


def simulate_warp(states: np.ndarray, actions: np.ndarray, params: RodParams, device: str = "cpu",
                  layout: str = "env", max_steps: int | None = None, rest_speed: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Final particle positions (N, 2P) and substeps taken (N,) of ropes `states` hit by pushes `actions`.

    A rope that is not at rest after `max_steps` reports max_steps (the caller decides what that
    means). `rest_speed` < 0 disables the rest test (fixed work, for benchmarks).
    """
    init_warp()
    n_env, n = len(states), params.num_particles
    c = rod_constants(params, max_steps, rest_speed)
    if n_env == 0:
        return np.zeros((0, 2 * n), np.float32), np.zeros(0, np.int32)
    start = np.ascontiguousarray(np.asarray(states, np.float32).reshape(n_env, n, 2))
    x = wp.array(start, dtype=wp.vec2, device=device)
    v = wp.array(push_velocities(start, actions, params), dtype=wp.vec2, device=device)
    p = wp.zeros_like(x)
    steps = wp.full(n_env, c.max_steps, dtype=wp.int32, device=device)
    normal = wp.zeros_like(x)
    upper = wp.zeros((n_env, n), dtype=float, device=device)
    rhs = wp.zeros((n_env, n), dtype=float, device=device)
    if layout == "env":
        wp.launch(simulate_ropes, dim=n_env, device=device, inputs=[x, v, p, normal, upper, rhs, c, steps])
    elif layout == "particle":
        run_particle_layout(x, v, p, normal, upper, rhs, steps, c, device)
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
    c = rod_constants(params, max_steps, rest_speed)
    max_steps = c.max_steps
    w, rest, dt, keep = f32(c.w), f32(c.rest), f32(c.dt), f32(c.keep)
    bend_alpha, stretch_alpha = f32(c.bend_alpha), f32(c.stretch_alpha)
    static_reach, kinetic_step, rest_speed = f32(c.static_reach), f32(c.kinetic_step), f32(c.rest_speed)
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
            lam = (p[:, mid - 1] - f32(2) * p[:, mid] + p[:, mid + 1]) * (f32(-1) / (f32(6) * w + bend_alpha))
            p[:, mid - 1] += lam * w
            p[:, mid] -= lam * (f32(2) * w)
            p[:, mid + 1] += lam * w
        for _ in range(c.stretch_iterations):
            p = _solve_stretch_numpy(p, w, rest, stretch_alpha)
        d = p - xa
        dist = np.sqrt(np.sum(d * d, axis=2, keepdims=True))
        slide = p - d * (kinetic_step / np.maximum(dist, f32(1e-30)))
        p = np.where(dist <= static_reach, xa, slide)
        va = (p - xa) * (keep / dt)
        x[idx], v[idx] = p, va
        fastest = np.sqrt(np.sum(va * va, axis=2)).max(axis=1)
        calm[idx] = np.where(fastest < rest_speed, calm[idx] + 1, 0)
        done = idx[calm[idx] >= c.rest_steps]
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


