"""Ball: push a ball away from the centre of a table (the seed's synthetic experiment).

One fixed state (the ball at rest at the table centre); the action is a horizontal impulse
(p_x, p_y) in N s; the outcome is where the ball comes to rest on an anisotropic, walled table.
The hidden valid set is five annular sectors of unequal size around an off-centre point of the
impulse plane (specs/tasks.md), so dropping a mode moves the mean and covariance.
"""
from __future__ import annotations

import numpy as np

from ndiv_data import render
from ndiv_data.constraints import AnnularSectors
from ndiv_data.sim.planar_ball import BallParams, simulate_warp
from ndiv_data.tasks.base import StateField, Task

# r_lo, r_hi (N s), theta_lo, theta_hi (degrees): unequal, separated by >= 15 degrees or a radial gap.
SECTORS_DEG = np.array([
    [0.040, 0.130, 5.0, 65.0],
    [0.060, 0.105, 95.0, 140.0],
    [0.030, 0.120, 165.0, 235.0],
    [0.085, 0.125, 255.0, 300.0],
    [0.050, 0.090, 318.0, 342.0],
])
SECTOR_CENTER = np.array([0.02, -0.015])  # N s


class BallTask(Task):
    name = "ball"
    summary = "push a ball from the table centre; 2-D impulse; five-sector hidden valid set"
    action_names = ("impulse_x", "impulse_y")
    action_units = ("N s", "N s")
    action_low = np.array([-0.15, -0.15])
    action_high = np.array([0.15, 0.15])
    state_fields = (StateField("position", "m", 2, "ball centre (x, y) on the table, origin at its centre"),)
    fixed_state = True

    def __init__(self, **overrides):
        self.params = BallParams(**overrides)

    def make_state(self, rng: np.random.Generator) -> np.ndarray:
        return np.zeros(2, np.float32)

    def make_region(self, state: np.ndarray, rng: np.random.Generator) -> AnnularSectors:
        sectors = SECTORS_DEG.copy()
        sectors[:, 2:] = np.deg2rad(sectors[:, 2:])
        sectors[:, 2:] = np.where(sectors[:, 2:3] >= np.pi, sectors[:, 2:] - 2 * np.pi, sectors[:, 2:])
        return AnnularSectors(center=SECTOR_CENTER.copy(), sectors=sectors)

    def simulate(self, states: np.ndarray, actions: np.ndarray, device: str = "cpu") -> np.ndarray:
        return simulate_warp(states, actions, self.params, device)

    def render(self, states: np.ndarray, size: int) -> np.ndarray:
        p = self.params
        view = self.view_half()
        out = np.empty((len(states), size, size, 3), np.uint8)
        centers = render.world_to_pixel(np.asarray(states)[:, :2], view, size)
        for k in range(len(states)):
            img = render.table_image(size, view, p.half_extent)
            render.disc(img, centers[k], p.radius, view, (200, 30, 30))
            out[k] = img
        return out

    def draw_actions(self, image: np.ndarray, state: np.ndarray, actions: np.ndarray, colors) -> np.ndarray:
        """Pushes as arrows from the ball, length proportional to the impulse."""
        scale = 0.9 * self.params.half_extent / float(self.action_high.max())
        tails = np.repeat(np.asarray(state[:2], np.float64)[None], len(actions), axis=0)
        return render.arrows(image.copy(), tails, tails + np.asarray(actions)[:, :2] * scale, self.view_half(), colors)
