"""Roller: hit a capsule lying on a table (the seed's "hitting a capsule").

A state is a capsule at rest on the table, (x, y, theta); the action is a horizontal impulse
(hit_along, hit_height, push_angle, impulse) at a point of its body: along the axis from the centre
(towards the marked end), above or below the axis (top or back spin), in a direction given by the
angle from the capsule's left normal (turning towards the marked end), and how hard. The capsule
slides along its axis, rolls across it and spins about the vertical (ndiv_data/sim/rigid_capsule.py);
next_state is its pose at rest. The hidden valid set: four boxes in the action space, disjoint in
push_angle (shared by every state of a seed unless `cells = "per_state"`), and outcome limits checked
by simulation: the capsule comes to rest wholly on the table and clear of a keep-out disc, drawn in
the image (specs/tasks.md).
"""
from __future__ import annotations

import numpy as np

from ndiv_data import render
from ndiv_data.constraints import BoxesKeepOut, keepout_disc, keepout_rows, outside_discs
from ndiv_data.sim import rigid_capsule
from ndiv_data.sim.rigid_capsule import CapsuleParams
from ndiv_data.tasks.base import StateField, Task, check_cells

NUM_CELLS = 4
IMPULSE_RANGE = (0.01, 0.1)  # N s
HEIGHT_FRACTION = 0.8  # hits from -0.8 r to 0.8 r about the axis
START_REGION = 0.3  # m: initial centres lie in [-START_REGION, START_REGION]^2
CAPSULE_RGB = (40, 120, 60)
END_RGB = (200, 40, 40)
OUTLINE_POINTS = 12  # per end cap


class RollerTask(Task):
    name = "roller"
    summary = "hit a capsule lying on a table; it slides, rolls, spins; 4-D hit; four-cell valid set + outcome limits"
    action_names = ("hit_along", "hit_height", "push_angle", "impulse")
    action_units = ("m", "m", "rad", "N s")
    state_fields = (
        StateField("position", "m", 2, "capsule centre (x, y) on the table, origin at its centre, y up"),
        StateField("heading", "rad", 1, "direction of the axis towards the marked end, from +x, in [-pi, pi)"),
    )
    default_states = 32
    default_test_states = 4

    def __init__(self, **overrides):
        self.params = CapsuleParams(**overrides)
        check_cells(self.params)
        p = self.params
        self.action_low = np.array([-0.5 * p.length, -HEIGHT_FRACTION * p.radius, -np.pi, IMPULSE_RANGE[0]])
        self.action_high = np.array([0.5 * p.length, HEIGHT_FRACTION * p.radius, np.pi, IMPULSE_RANGE[1]])

    def make_state(self, rng: np.random.Generator) -> np.ndarray:
        x, y = rng.uniform(-START_REGION, START_REGION, 2)
        return np.array([x, y, rng.uniform(-np.pi, np.pi)], np.float32)

    # --- hidden valid set ------------------------------------------------------------------------
    def make_region(self, state: np.ndarray, rng: np.random.Generator) -> BoxesKeepOut:
        """Four direction cones, a quarter turn apart (+- 0.2 rad), each with a hit-point patch and an impulse band."""
        span = self.action_high - self.action_low
        centre = rng.uniform(-np.pi, np.pi) + 0.5 * np.pi * np.arange(NUM_CELLS) + rng.uniform(-0.2, 0.2, NUM_CELLS)
        half = rng.uniform(0.2, 0.45, NUM_CELLS)
        low, high = np.empty((NUM_CELLS, 4)), np.empty((NUM_CELLS, 4))
        for dim in (0, 1, 3):
            size = rng.uniform(0.4, 0.8, NUM_CELLS) * span[dim]
            low[:, dim] = self.action_low[dim] + rng.uniform(0.0, 1.0, NUM_CELLS) * (span[dim] - size)
            high[:, dim] = low[:, dim] + size
        low[:, 2] = np.mod(centre - half + np.pi, 2 * np.pi) - np.pi
        high[:, 2] = low[:, 2] + 2 * half
        f32 = np.float32  # the stored (float32) parameters are the region
        return BoxesKeepOut(low=low.astype(f32), high=high.astype(f32), period=np.array([0, 0, 2 * np.pi, 0], f32),
                            keepout=self.keepout(state)[None])

    def keepout(self, state: np.ndarray) -> np.ndarray:
        """The keep-out disc (x, y, r) of a state, a function of the state alone: radius 5-10 cm,
        5-25 cm from the capsule's surface, on the table."""
        p = self.params
        axis = rigid_capsule.capsule_axis_points(np.asarray(state)[None], p, 9)[0]
        return keepout_disc(state, axis, p.half_extent, radius=(0.05, 0.1), gap=(0.05 + p.radius, 0.25 + p.radius))

    def outcome_valid(self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray,
                      simulated: bool = True) -> np.ndarray:
        """At rest, wholly on the table (both end caps), clear of the keep-out disc (every check holds for a
        predicted pose as for a simulated one, so `simulated` changes nothing here)."""
        p = self.params
        nxt = np.asarray(next_states, np.float64)
        if len(nxt) == 0:
            return np.zeros(0, bool)
        ok = np.isfinite(nxt).all(axis=1)
        nxt = np.where(ok[:, None], nxt, 0.0)
        ends = rigid_capsule.capsule_axis_points(nxt, p, 2)
        ok &= np.abs(ends).max(axis=(1, 2)) <= p.half_extent - p.radius
        discs = keepout_rows(states, self.keepout)
        ok &= outside_discs(rigid_capsule.capsule_axis_points(nxt, p, 9), discs, clearance=p.radius)
        return ok

    # --- simulation and images -------------------------------------------------------------------
    def simulate(self, states: np.ndarray, actions: np.ndarray, device: str = "cpu") -> np.ndarray:
        """Poses at rest (N, 3), heading wrapped into [-pi, pi); NaN rows for capsules still moving at max_steps."""
        pose, _, steps = rigid_capsule.simulate_warp(states, actions, self.params, device)
        pose[:, 2] = np.mod(pose[:, 2] + np.pi, 2 * np.pi) - np.pi
        pose[steps >= self.params.max_steps] = np.nan
        return pose

    def _outlines(self, states: np.ndarray) -> np.ndarray:
        """Capsule outlines (N, 2 * OUTLINE_POINTS, 2) in metres: two half circles joined."""
        p = self.params
        states = np.asarray(states, np.float64)
        ends = rigid_capsule.capsule_axis_points(states, p, 2)
        turn = np.linspace(-0.5 * np.pi, 0.5 * np.pi, OUTLINE_POINTS)
        head = states[:, 2:3] + turn[None]  # the half circle around the marked (+axis) end
        tail = head + np.pi
        cap = lambda centre, ang: centre[:, None, :] + p.radius * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        return np.concatenate([cap(ends[:, 1], head), cap(ends[:, 0], tail)], axis=1)

    def render(self, states: np.ndarray, size: int) -> np.ndarray:
        """The capsule from above, its marked (+axis) end a red dot, and the keep-out disc grey (`show_keepout`)."""
        p = self.params
        view = self.view_half()
        states = np.asarray(states)
        out = np.empty((len(states), size, size, 3), np.uint8)
        out[:] = render.table_image(size, view, p.half_extent)
        outline = render.world_to_pixel(self._outlines(states), view, size)
        heads = render.world_to_pixel(rigid_capsule.capsule_axis_points(states, p, 2)[:, 1], view, size)
        self.draw_keepouts(out, states)
        for k in range(len(states)):
            render.fill_polygon(out[k], outline[k], CAPSULE_RGB)
            render.disc(out[k], heads[k], 0.6 * p.radius, view, END_RGB)
        return out

    def draw_actions(self, image: np.ndarray, state: np.ndarray, actions: np.ndarray, colors) -> np.ndarray:
        """Each hit as an arrow ending at its hit point on the axis, along the push, its length proportional
        to the impulse."""
        img = image.copy()
        actions = np.asarray(actions, np.float64)
        if len(actions) == 0:
            return img
        theta = float(state[2])
        axis = np.array([np.cos(theta), np.sin(theta)])
        normal = np.array([-axis[1], axis[0]])
        point = np.asarray(state[:2], np.float64) + actions[:, :1] * axis
        angle = actions[:, 2:3]
        direction = np.cos(angle) * normal + np.sin(angle) * axis
        length = 0.3 * self.params.half_extent * actions[:, 3:4] / self.action_high[3]
        return render.arrows(img, point - direction * length, point, self.view_half(), colors)
