"""The rope's `particle` layout: one Warp thread per particle (or bending constraint), a launch per colour.

The same substep as the `env` layout of xpbd_rod.py, the same numbers (tests/test_rope.py), kept to
measure the choice: on a CPU one thread per rope running the whole simulation is about twice as fast
(benchmarks/bench_rope.py), because a launch per colour per substep costs more than it spreads. The
chain solve of the stretch constraints is sequential along a rope, so it is one thread per rope here too.
"""
from __future__ import annotations

import warp as wp

from ndiv_data.sim.rod_model import RodConstants, bend_delta, solve_stretch, table_friction


@wp.kernel
def predict(x: wp.array2d(dtype=wp.vec2), v: wp.array2d(dtype=wp.vec2), p: wp.array2d(dtype=wp.vec2),
            active: wp.array(dtype=wp.int32), c: RodConstants):
    e, i = wp.tid()
    if active[e] == 1:
        p[e, i] = x[e, i] + v[e, i] * c.dt


@wp.kernel
def bend_colour(p: wp.array2d(dtype=wp.vec2), active: wp.array(dtype=wp.int32), colour: int, c: RodConstants):
    e, j = wp.tid()
    i = colour + 1 + 3 * j
    if active[e] == 1 and i < p.shape[1] - 1:
        lam = bend_delta(p[e, i - 1], p[e, i], p[e, i + 1], c.w, c.bend_alpha)
        p[e, i - 1] = p[e, i - 1] + lam * c.w
        p[e, i] = p[e, i] - lam * (2.0 * c.w)
        p[e, i + 1] = p[e, i + 1] + lam * c.w


@wp.kernel
def stretch_chain(p: wp.array2d(dtype=wp.vec2), normal: wp.array2d(dtype=wp.vec2), upper: wp.array2d(dtype=float),
                  rhs: wp.array2d(dtype=float), active: wp.array(dtype=wp.int32), c: RodConstants):
    e = wp.tid()  # the chain solve is sequential along a rope: one thread per rope in both layouts
    if active[e] == 1:
        solve_stretch(p, normal, upper, rhs, e, c.w, c.rest, c.stretch_alpha)


@wp.kernel
def friction_and_velocity(x: wp.array2d(dtype=wp.vec2), v: wp.array2d(dtype=wp.vec2), p: wp.array2d(dtype=wp.vec2),
                          active: wp.array(dtype=wp.int32), c: RodConstants):
    e, i = wp.tid()
    if active[e] == 1:
        moved = table_friction(x[e, i], p[e, i], c.static_reach, c.kinetic_step)
        v[e, i] = (moved - x[e, i]) * (c.keep / c.dt)
        x[e, i] = moved


@wp.kernel
def check_rest(v: wp.array2d(dtype=wp.vec2), active: wp.array(dtype=wp.int32), calm: wp.array(dtype=wp.int32),
               steps_taken: wp.array(dtype=wp.int32), step: int, c: RodConstants):
    e = wp.tid()
    if active[e] == 1:
        fastest = float(0.0)
        for i in range(v.shape[1]):
            fastest = wp.max(fastest, wp.length(v[e, i]))
        if fastest < c.rest_speed:
            calm[e] = calm[e] + 1
        else:
            calm[e] = 0
        if calm[e] >= c.rest_steps:
            active[e] = 0
            steps_taken[e] = step + 1


def run_particle_layout(x, v, p, normal, upper, rhs, steps, c: RodConstants, device: str) -> None:
    """Run the substeps on the Warp arrays of simulate_warp (positions x and `steps` are updated in place)."""
    n_env, n = x.shape
    active = wp.ones(n_env, dtype=wp.int32, device=device)
    calm = wp.zeros(n_env, dtype=wp.int32, device=device)
    for step in range(c.max_steps):
        wp.launch(predict, dim=(n_env, n), inputs=[x, v, p, active, c], device=device)
        for colour in range(3):
            wp.launch(bend_colour, dim=(n_env, n // 3), inputs=[p, active, colour, c], device=device)
        for _ in range(c.stretch_iterations):
            wp.launch(stretch_chain, dim=n_env, inputs=[p, normal, upper, rhs, active, c], device=device)
        wp.launch(friction_and_velocity, dim=(n_env, n), inputs=[x, v, p, active, c], device=device)
        wp.launch(check_rest, dim=n_env, inputs=[v, active, calm, steps, step, c], device=device)
        # a rope at rest stays frozen, so stopping once all are at rest changes nothing
        if step % 50 == 49 and not active.numpy().any():
            break
