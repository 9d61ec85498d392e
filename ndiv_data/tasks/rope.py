"""Rope: push a rope lying on a table at a point along it (the seed's "pushing a rope").

A state is a rope of P particles at rest on the table (positions in metres); the action is a push
(contact_arc, push_angle, impulse): where along the rope (arc length from the marked end), which way
(the angle from the rope's local left normal, turning towards its tangent) and how hard. The rope is
simulated with XPBD until it is at rest (ndiv_data/sim/xpbd_rod.py); next_state is its particle
positions then. The hidden valid set: four boxes in the action space, disjoint in contact_arc (each a
direction cone and an impulse band; shared by every state of a seed unless `cells = "per_state"`), and
outcome limits checked by simulation: the rope stays on the table, out of a keep-out disc (drawn in the
image), does not touch itself and is not overstretched (specs/tasks.md).
"""
from __future__ import annotations

import numpy as np

from ndiv_data import render
from ndiv_data.constraints import BoxesKeepOut, keepout_disc, keepout_rows, outside_discs
from ndiv_data.sim import rod_model, xpbd_rod
from ndiv_data.sim.rod_model import RodParams
from ndiv_data.tasks.base import StateField, Task, check_cells

NUM_CELLS = 4
IMPULSE_RANGE = (0.003, 0.03)  # N s
EDGE_MARGIN = 0.06  # m: initial ropes keep this far inside the table edge
MAX_STRETCH = 0.01  # outcome limit: no segment more than 1% off its rest length
ROPE_RGB = (40, 90, 170)
END_RGB = (200, 40, 40)


class RopeTask(Task):
    name = "rope"
    summary = "push a rope on a table at a point along it; XPBD rod; 3-D push; four-cell valid set + outcome limits"
    action_names = ("contact_arc", "push_angle", "impulse")
    action_units = ("m", "rad", "N s")
    default_states = 32
    default_test_states = 4

    def __init__(self, **overrides):
        self.params = RodParams(**overrides)
        check_cells(self.params)
        n = self.params.num_particles
        self.action_low = np.array([0.0, -np.pi, IMPULSE_RANGE[0]])
        self.action_high = np.array([self.params.length, np.pi, IMPULSE_RANGE[1]])
        self.state_fields = (StateField(
            "positions", "m", 2 * n,
            f"particle i of {n} at (x, y) = (state[2i], state[2i+1]); i = 0 is the marked end, arc length "
            f"i * {self.params.rest_length:.5g} m; origin at the table centre, y up"),)

    # --- states ----------------------------------------------------------------------------------
    def make_state(self, rng: np.random.Generator) -> np.ndarray:
        """A random smooth rope, placed on the table without crossing itself, then left to settle."""
        p = self.params
        u = np.linspace(0.0, 1.0, p.num_particles - 1)
        bound = p.half_extent - EDGE_MARGIN
        for _ in range(1000):
            k = np.arange(1, 4)[:, None]
            heading = rng.uniform(-np.pi, np.pi) + np.sum(
                rng.normal(0.0, 1.2 / k) * np.sin(k * np.pi * u + rng.uniform(0, 2 * np.pi, (3, 1))), axis=0)
            steps = p.rest_length * np.stack([np.cos(heading), np.sin(heading)], axis=1)
            pts = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
            pts -= 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            room = bound - np.abs(pts).max(axis=0)
            if np.any(room < 0):
                continue
            pts += rng.uniform(-room, room)
            state = pts.astype(np.float32).ravel()
            if rod_model.self_contact(state[None], p)[0]:
                continue
            settled = self._settle(state)
            if settled is not None:
                return settled
        raise RuntimeError("no rope state found in 1000 tries")  # never happens with the defaults

    def _settle(self, state: np.ndarray) -> np.ndarray | None:
        """The state after resting on the table (static friction holds all but the sharpest bends)."""
        final, steps = xpbd_rod.simulate_warp(state[None], np.array([[0.0, 0.0, 0.0]]), self.params)
        ok = steps[0] < self.params.max_steps and not rod_model.self_contact(final, self.params)[0]
        return final[0].astype(np.float32) if ok else None

    def state_point(self, states: np.ndarray) -> np.ndarray:
        """The rope's centroid, for scatter plots."""
        return np.asarray(states).reshape(len(states), self.params.num_particles, 2).mean(axis=1)

    # --- hidden valid set ------------------------------------------------------------------------
    def make_region(self, state: np.ndarray, rng: np.random.Generator) -> BoxesKeepOut:
        """Four cells, disjoint in contact_arc; each a direction cone about one normal and an impulse band."""
        length = self.params.length
        cuts = np.sort(rng.uniform(0.15, 0.85, NUM_CELLS - 1))
        while np.diff(np.concatenate([[0.0], cuts, [1.0]])).min() < 0.12:
            cuts = np.sort(rng.uniform(0.15, 0.85, NUM_CELLS - 1))
        edges = np.concatenate([[0.0], cuts, [1.0]]) * length
        width = np.diff(edges)
        keep = rng.uniform(0.55, 0.8, NUM_CELLS) * width
        arc_lo = edges[:-1] + rng.uniform(0.0, 1.0, NUM_CELLS) * (width - keep)
        side = rng.permutation(np.array([0, 1] * (NUM_CELLS // 2)))  # both sides of the rope appear
        centre = side * np.pi + rng.normal(0.0, 0.35, NUM_CELLS)
        half = rng.uniform(0.4, 0.8, NUM_CELLS)
        ang_lo = np.mod(centre - half + np.pi, 2 * np.pi) - np.pi
        weakest, strongest = IMPULSE_RANGE
        band = rng.uniform(0.35, 0.7, NUM_CELLS) * (strongest - weakest)
        imp_lo = weakest + rng.uniform(0.0, 1.0, NUM_CELLS) * (strongest - weakest - band)
        low = np.stack([arc_lo, ang_lo, imp_lo], axis=1)
        high = np.stack([arc_lo + keep, ang_lo + 2 * half, imp_lo + band], axis=1)
        f32 = np.float32  # the stored (float32) parameters are the region
        return BoxesKeepOut(low=low.astype(f32), high=high.astype(f32), period=np.array([0, 2 * np.pi, 0], f32),
                            keepout=self.keepout(state)[None])

    def keepout(self, state: np.ndarray) -> np.ndarray:
        """The keep-out disc (x, y, r) of a state, a function of the state alone: radius 5-9 cm,
        4-12 cm from the rope, on the table."""
        points = np.asarray(state).reshape(-1, 2)
        return keepout_disc(state, points, self.params.half_extent, radius=(0.05, 0.09), gap=(0.04, 0.12))

    def outcome_valid(self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray,
                      simulated: bool = True) -> np.ndarray:
        """At rest, on the table, out of the keep-out disc, not touching itself, no segment stretched > 1%
        (the last for a simulated rest state only: a predicted rope's segments are the model's)."""
        p = self.params
        nxt = np.asarray(next_states, np.float64)
        if len(nxt) == 0:
            return np.zeros(0, bool)
        pts = nxt.reshape(len(nxt), p.num_particles, 2)
        ok = np.isfinite(nxt).all(axis=1)
        pts = np.where(ok[:, None, None], pts, 0.0)
        ok &= np.abs(pts).max(axis=(1, 2)) <= p.half_extent - 0.5 * p.width
        discs = keepout_rows(states, self.keepout)
        ok &= outside_discs(pts, discs, clearance=0.5 * p.width)
        if simulated:
            ok &= rod_model.segment_stretch(pts, p) <= MAX_STRETCH
        ok[ok] = ~rod_model.self_contact(pts[ok], p)
        return ok

    # --- simulation and images -------------------------------------------------------------------
    def simulate(self, states: np.ndarray, actions: np.ndarray, device: str = "cpu") -> np.ndarray:
        """Rest positions (N, 2P); NaN rows for ropes not at rest within max_steps."""
        final, steps = xpbd_rod.simulate_warp(states, actions, self.params, device)
        final[steps >= self.params.max_steps] = np.nan
        return final

    def render(self, states: np.ndarray, size: int) -> np.ndarray:
        """The rope as a filled stroke of its true width (plus a 1-pixel centre line, so that the sharpest
        bends, where the stroke's inner edge folds over, stay filled), its end 0 marked by a red dot, and the keep-out disc grey (`show_keepout`)."""
        p = self.params
        view = self.view_half()
        points = np.asarray(states, np.float64).reshape(len(states), p.num_particles, 2)
        out = np.empty((len(points), size, size, 3), np.uint8)
        out[:] = render.table_image(size, view, p.half_extent)
        outline = render.world_to_pixel(render.stroke_outline(points, 0.5 * p.width), view, size)
        centre = render.world_to_pixel(points, view, size)
        self.draw_keepouts(out, states)
        for k in range(len(points)):
            render.fill_polygon(out[k], outline[k], ROPE_RGB)
            render.polyline(out[k], centre[k], 1, ROPE_RGB)
            render.disc(out[k], centre[k, 0], 0.6 * p.width, view, END_RGB)
        return out

    def draw_actions(self, image: np.ndarray, state: np.ndarray, actions: np.ndarray, colors) -> np.ndarray:
        """Each push as an arrow ending at its contact point, along the push, length proportional to the impulse."""
        img = image.copy()
        actions = np.asarray(actions, np.float64)
        if len(actions) == 0:
            return img
        states = np.repeat(np.asarray(state)[None], len(actions), axis=0)
        contact, _, _ = rod_model.contact_frame(states, actions[:, 0], self.params)
        direction = rod_model.push_direction(states, actions, self.params)
        length = 0.25 * self.params.half_extent * actions[:, 2:3] / self.action_high[2]
        return render.arrows(img, contact - direction * length, contact, self.view_half(), colors)
