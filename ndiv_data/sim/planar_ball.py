"""A ball sliding on a square table with direction-dependent Coulomb friction and rim walls.

One Warp thread per environment (one candidate push); each physical step is its own kernel:

    v <- v - min(|v|, mu(theta) g dt) v/|v|        friction, mu(theta) = mu_x cos^2 + mu_y sin^2
    x <- x + v dt                                   semi-implicit Euler
    |x_i| > b  =>  x_i <- sign(x_i) b, v_i <- -e v_i   rim walls, restitution e, b = half_extent - radius

`simulate_numpy` is the same step in NumPy: the reference for tests and the speed benchmark.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ndiv_data.sim.warp_setup import init_warp


@dataclass(frozen=True)
class BallParams:
    mass: float = 0.1  # kg
    radius: float = 0.03  # m
    half_extent: float = 0.5  # m, the table is [-half_extent, half_extent]^2
    mu_x: float = 0.15  # friction coefficient when sliding along x
    mu_y: float = 0.35  # ... along y
    gravity: float = 9.81  # m/s^2
    restitution: float = 0.5  # normal velocity kept after a wall hit
    dt: float = 0.002  # s
    max_steps: int = 4000  # 8 s of simulated time; every push comes to rest well before
    rest_check_every: int = 100  # steps between host-side "all at rest?" checks


@wp.func
def friction_coefficient(v: wp.vec2, mu_x: float, mu_y: float):
    speed_sq = wp.dot(v, v)
    if speed_sq == 0.0:
        return mu_x
    return (mu_x * v[0] * v[0] + mu_y * v[1] * v[1]) / speed_sq


@wp.kernel
def apply_friction(vel: wp.array(dtype=wp.vec2), mu_x: float, mu_y: float, gravity: float, dt: float):
    i = wp.tid()
    v = vel[i]
    speed = wp.length(v)
    if speed > 0.0:
        dv = wp.min(speed, friction_coefficient(v, mu_x, mu_y) * gravity * dt)
        vel[i] = v - v * (dv / speed)


@wp.kernel
def integrate(pos: wp.array(dtype=wp.vec2), vel: wp.array(dtype=wp.vec2), dt: float):
    i = wp.tid()
    pos[i] = pos[i] + vel[i] * dt


@wp.kernel
def collide_walls(pos: wp.array(dtype=wp.vec2), vel: wp.array(dtype=wp.vec2), bound: float, restitution: float):
    i = wp.tid()
    p = pos[i]
    v = vel[i]
    for k in range(2):
        if p[k] > bound:
            p[k] = bound
            v[k] = -restitution * v[k]
        elif p[k] < -bound:
            p[k] = -bound
            v[k] = -restitution * v[k]
    pos[i] = p
    vel[i] = v


def simulate_warp(start: np.ndarray, impulse: np.ndarray, params: BallParams, device: str = "cpu") -> np.ndarray:
    """Final positions (N, 2) of balls at `start` (N, 2) m hit by `impulse` (N, 2) N s."""
    init_warp()
    n = len(start)
    if n == 0:
        return np.zeros((0, 2), np.float32)
    pos = wp.array(np.asarray(start, np.float32), dtype=wp.vec2, device=device)
    vel = wp.array((np.asarray(impulse, np.float64) / params.mass).astype(np.float32), dtype=wp.vec2, device=device)
    bound = params.half_extent - params.radius
    for step in range(params.max_steps):
        wp.launch(apply_friction, dim=n, inputs=[vel, params.mu_x, params.mu_y, params.gravity, params.dt], device=device)
        wp.launch(integrate, dim=n, inputs=[pos, vel, params.dt], device=device)
        wp.launch(collide_walls, dim=n, inputs=[pos, vel, bound, params.restitution], device=device)
        if (step + 1) % params.rest_check_every == 0 and not np.any(vel.numpy()):
            break
    return pos.numpy()


def simulate_numpy(start: np.ndarray, impulse: np.ndarray, params: BallParams) -> np.ndarray:
    """The same time-stepping as simulate_warp, in float32 NumPy."""
    f32 = np.float32
    pos = np.array(start, dtype=f32)
    vel = (np.asarray(impulse, np.float64) / params.mass).astype(f32)
    mu_x, mu_y, g, dt = f32(params.mu_x), f32(params.mu_y), f32(params.gravity), f32(params.dt)
    bound, e = f32(params.half_extent - params.radius), f32(params.restitution)
    for step in range(params.max_steps):
        speed_sq = np.sum(vel * vel, axis=1)
        moving = speed_sq > 0
        safe = np.where(moving, speed_sq, f32(1))
        mu = np.where(moving, (mu_x * vel[:, 0] ** 2 + mu_y * vel[:, 1] ** 2) / safe, mu_x)
        speed = np.sqrt(speed_sq)
        dv = np.minimum(speed, mu * g * dt)
        vel = np.where(moving[:, None], vel - vel * (dv / np.where(moving, speed, f32(1)))[:, None], vel)
        pos = pos + vel * dt
        over, under = pos > bound, pos < -bound
        pos = np.where(over, bound, np.where(under, -bound, pos))
        vel = np.where(over | under, -e * vel, vel)
        if (step + 1) % params.rest_check_every == 0 and not np.any(vel):
            break
    return pos.astype(f32)
