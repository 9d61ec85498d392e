"""A rigid capsule (a roller) lying on a table, hit by a horizontal impulse; planar rigid-body motion.

Body frame: axis a = (cos theta, sin theta), left normal n = (-sin theta, cos theta). The state of
motion is the centre velocity v, the yaw rate w (about the vertical) and the roll rate s (about the
capsule's own axis, signed so that rolling without slipping is v.n = r s). The contact with the table
is the line under the axis. Each step of length dt:

    rolling resistance  s <- s - sign(s) min(|s|, c_rr m g r dt / I_roll)       a torque on the roll,
                                                                                 slipping or not
    torsion             w <- w - sign(w) min(|w|, mu m g (L/4) dt / I_yaw)     the contact line spun
    contact friction    slip u = (v.a, v.n - r s): the impulse that stops it, P = -(m u_a, m_eff u_n)
                        with m_eff = m / (1 + m r^2 / I_roll); if |P| <= mu m g dt it sticks (P
                        applied), else Coulomb slides: P = -mu m g dt u / |u|;
                        v += P / m,  s += -P_n r / I_roll
    integrate           x <- x + v dt,  theta <- theta + w dt

So the capsule slides along its axis and rolls across it: hit through the centre across the axis it
slips until v = r s, keeping v0 / (1 + I_roll / (m r^2)) (2/3 of v0 for a solid cylinder), then
rolling resistance stops it. Inertia is that of a uniform capsule (a cylinder of length `length` and
two hemispherical caps). A capsule whose centre leaves the table has fallen: it stops there.

One Warp thread per capsule runs the whole simulation and stops when at rest, so a capsule's result
does not depend on the batch. `simulate_numpy` is the same step in float32 NumPy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ndiv_data.sim.warp_setup import init_warp


@dataclass(frozen=True)
class CapsuleParams:
    radius: float = 0.025  # m
    length: float = 0.15  # m, between the centres of the two end caps
    mass: float = 0.1  # kg
    half_extent: float = 0.5  # m, the table is [-half_extent, half_extent]^2
    gravity: float = 9.81  # m/s^2
    mu: float = 0.3  # sliding friction of the contact
    rolling_resistance: float = 0.05  # c_rr: the roll is braked by a torque c_rr m g r
    dt: float = 0.001  # s
    max_steps: int = 8000  # 8 s; a capsule not at rest by then has no next state
    rest_speed: float = 1e-3  # m/s, for the centre and for the surface speeds of yaw and roll
    rest_steps: int = 10
    # the task's hidden valid set and images (not read by the kernels); specs/tasks.md
    cells: str = "shared"  # shared: one set of cells for every state, in the capsule's own frame; per_state: each its own
    show_keepout: bool = True  # draw the keep-out disc in the state images

    def masses(self) -> tuple[float, float]:
        """(cylinder, both caps) masses of a uniform capsule."""
        v_cyl = np.pi * self.radius ** 2 * self.length
        v_caps = 4.0 / 3.0 * np.pi * self.radius ** 3
        return self.mass * v_cyl / (v_cyl + v_caps), self.mass * v_caps / (v_cyl + v_caps)

    @property
    def inertia_roll(self) -> float:
        """About the capsule's own axis, kg m^2."""
        m_cyl, m_caps = self.masses()
        return (0.5 * m_cyl + 0.4 * m_caps) * self.radius ** 2

    @property
    def inertia_yaw(self) -> float:
        """About the vertical through the centre, kg m^2."""
        m_cyl, m_caps = self.masses()
        r, h = self.radius, self.length
        return m_cyl * (h * h / 12 + r * r / 4) + m_caps * (0.4 * r * r + h * h / 4 + 3 * h * r / 8)


def hit_velocities(states: np.ndarray, actions: np.ndarray, params: CapsuleParams) -> np.ndarray:
    """(vx, vy, w, s) (N, 4) float32 right after hits (hit_along, hit_height, push_angle, impulse)."""
    states, actions = np.asarray(states, np.float64), np.asarray(actions, np.float64)
    theta = states[:, 2]
    axis = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    normal = np.stack([-axis[:, 1], axis[:, 0]], axis=1)
    angle = actions[:, 2:3]
    impulse = actions[:, 3:4] * (np.cos(angle) * normal + np.sin(angle) * axis)
    across = np.sum(impulse * normal, axis=1)
    v = impulse / params.mass
    yaw = actions[:, 0] * across / params.inertia_yaw
    roll = actions[:, 1] * across / params.inertia_roll
    return np.column_stack([v, yaw, roll]).astype(np.float32)


def _constants(params: CapsuleParams) -> dict:
    m, g, r, dt = params.mass, params.gravity, params.radius, params.dt
    return {
        "roll_brake": params.rolling_resistance * m * g * r * dt / params.inertia_roll,
        "yaw_brake": params.mu * m * g * (params.length / 4) * dt / params.inertia_yaw,
        "friction_impulse": params.mu * m * g * dt,
        "mass": m,
        "m_eff": m / (1.0 + m * r * r / params.inertia_roll),
        "r_over_i": r / params.inertia_roll,
        "radius": r,
    }


@wp.func
def brake(rate: float, step: float):
    """`rate` slowed by `step` towards zero, never past it."""
    return wp.sign(rate) * wp.max(wp.abs(rate) - step, 0.0)


@wp.kernel
def simulate_capsules(
    pose: wp.array(dtype=wp.vec3),  # x, y, theta
    motion: wp.array(dtype=wp.vec4),  # vx, vy, w, s
    roll_brake: float,
    yaw_brake: float,
    friction_impulse: float,
    mass: float,
    m_eff: float,
    r_over_i: float,
    radius: float,
    half_extent: float,
    dt: float,
    max_steps: int,
    rest_speed: float,
    rest_steps: int,
    half_length: float,
    steps_taken: wp.array(dtype=wp.int32),
):
    e = wp.tid()
    q = pose[e]
    m = motion[e]
    v = wp.vec2(m[0], m[1])
    w = m[2]
    s = m[3]
    calm = int(0)
    taken = int(max_steps)
    for step in range(max_steps):
        s = brake(s, roll_brake)
        w = brake(w, yaw_brake)
        axis = wp.vec2(wp.cos(q[2]), wp.sin(q[2]))
        normal = wp.vec2(-axis[1], axis[0])
        slip_a = wp.dot(v, axis)
        slip_n = wp.dot(v, normal) - radius * s
        stop_a = -mass * slip_a
        stop_n = -m_eff * slip_n
        pa = stop_a
        pn = stop_n
        if stop_a * stop_a + stop_n * stop_n > friction_impulse * friction_impulse:
            slip = wp.sqrt(slip_a * slip_a + slip_n * slip_n)
            pa = -friction_impulse * slip_a / slip
            pn = -friction_impulse * slip_n / slip
        v = v + (axis * pa + normal * pn) / mass
        s = s - pn * r_over_i
        q = wp.vec3(q[0] + v[0] * dt, q[1] + v[1] * dt, q[2] + w * dt)
        if wp.abs(q[0]) > half_extent or wp.abs(q[1]) > half_extent:
            taken = step + 1  # fallen off the table: it stays where it left it
            break
        fastest = wp.max(wp.length(v), wp.max(wp.abs(w) * half_length, wp.abs(s) * radius))
        if fastest < rest_speed:
            calm += 1
        else:
            calm = 0
        if calm >= rest_steps:
            taken = step + 1
            break
    pose[e] = q
    motion[e] = wp.vec4(v[0], v[1], w, s)
    steps_taken[e] = taken


def simulate_warp(states: np.ndarray, actions: np.ndarray, params: CapsuleParams, device: str = "cpu",
                  max_steps: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Final poses (N, 3), final (vx, vy, w, s) (N, 4) and steps taken (N,) of capsules hit by `actions`."""
    init_warp()
    n_env = len(states)
    max_steps = params.max_steps if max_steps is None else int(max_steps)
    if n_env == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 4), np.float32), np.zeros(0, np.int32)
    pose = wp.array(np.asarray(states, np.float32)[:, :3], dtype=wp.vec3, device=device)
    motion = wp.array(hit_velocities(states, actions, params), dtype=wp.vec4, device=device)
    steps = wp.zeros(n_env, dtype=wp.int32, device=device)
    c = _constants(params)
    wp.launch(simulate_capsules, dim=n_env, device=device, inputs=[
        pose, motion, c["roll_brake"], c["yaw_brake"], c["friction_impulse"], c["mass"], c["m_eff"],
        c["r_over_i"], c["radius"], params.half_extent, params.dt, max_steps, params.rest_speed,
        params.rest_steps, 0.5 * params.length, steps])
    return pose.numpy(), motion.numpy(), steps.numpy()


def simulate_numpy(states: np.ndarray, actions: np.ndarray, params: CapsuleParams, max_steps: int | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """As simulate_warp, in float32 NumPy (vectorised over capsules; a capsule at rest is frozen)."""
    f32 = np.float32
    n_env = len(states)
    max_steps = params.max_steps if max_steps is None else int(max_steps)
    c = {k: f32(v) for k, v in _constants(params).items()}
    dt, bound, rest = f32(params.dt), f32(params.half_extent), f32(params.rest_speed)
    half_length = f32(0.5 * params.length)
    q = np.asarray(states, f32)[:, :3].copy()
    m = hit_velocities(states, actions, params)
    active = np.ones(n_env, bool)
    calm = np.zeros(n_env, np.int64)
    steps = np.full(n_env, max_steps, np.int32)

    def brake(rate, step):
        return np.sign(rate) * np.maximum(np.abs(rate) - step, f32(0))

    for step in range(max_steps):
        idx = np.flatnonzero(active)
        if len(idx) == 0:
            break
        qa, ma = q[idx], m[idx]
        v, w, s = ma[:, :2], brake(ma[:, 2], c["yaw_brake"]), brake(ma[:, 3], c["roll_brake"])
        axis = np.stack([np.cos(qa[:, 2]), np.sin(qa[:, 2])], axis=1)
        normal = np.stack([-axis[:, 1], axis[:, 0]], axis=1)
        slip_a = np.sum(v * axis, axis=1)
        slip_n = np.sum(v * normal, axis=1) - c["radius"] * s
        pa, pn = -c["mass"] * slip_a, -c["m_eff"] * slip_n
        slides = pa * pa + pn * pn > c["friction_impulse"] * c["friction_impulse"]
        slip = np.sqrt(slip_a * slip_a + slip_n * slip_n)
        safe = np.where(slides, slip, f32(1))
        pa = np.where(slides, -c["friction_impulse"] * slip_a / safe, pa)
        pn = np.where(slides, -c["friction_impulse"] * slip_n / safe, pn)
        v = v + (axis * pa[:, None] + normal * pn[:, None]) / c["mass"]
        s = s - pn * c["r_over_i"]
        qa = np.column_stack([qa[:, 0] + v[:, 0] * dt, qa[:, 1] + v[:, 1] * dt, qa[:, 2] + w * dt]).astype(f32)
        q[idx], m[idx] = qa, np.column_stack([v, w, s]).astype(f32)
        fell = (np.abs(qa[:, 0]) > bound) | (np.abs(qa[:, 1]) > bound)
        fastest = np.maximum(np.sqrt(np.sum(v * v, axis=1)), np.maximum(np.abs(w) * half_length,
                                                                         np.abs(s) * c["radius"]))
        calm[idx] = np.where(fastest < rest, calm[idx] + 1, 0)
        done = idx[fell | (calm[idx] >= params.rest_steps)]
        active[done] = False
        steps[done] = step + 1
    return q, m, steps


def capsule_axis_points(states: np.ndarray, params: CapsuleParams, count: int = 2) -> np.ndarray:
    """`count` points (N, count, 2) evenly along the axis segment between the two cap centres."""
    states = np.asarray(states, np.float64)
    axis = np.stack([np.cos(states[:, 2]), np.sin(states[:, 2])], axis=1)
    along = np.linspace(-0.5, 0.5, count)[None, :, None] * params.length
    return states[:, None, :2] + along * axis[:, None, :]
