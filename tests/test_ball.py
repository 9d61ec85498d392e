"""Ball task physics: closed forms, walls, Warp == NumPy, the hidden valid set."""
from __future__ import annotations

import numpy as np
import pytest

from ndiv_data.constraints import count_components
from ndiv_data.sim.planar_ball import BallParams, simulate_numpy, simulate_warp
from ndiv_data.tasks import get_task

P = BallParams()


def mu(theta):
    return P.mu_x * np.cos(theta) ** 2 + P.mu_y * np.sin(theta) ** 2


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 90.0, 135.0, 250.0])
def test_sliding_distance_matches_closed_form(theta_deg):
    theta = np.deg2rad(theta_deg)
    v0 = 0.6
    impulse = P.mass * v0 * np.array([[np.cos(theta), np.sin(theta)]])
    end = simulate_warp(np.zeros((1, 2), np.float32), impulse, P)[0]
    free = v0 ** 2 / (2 * mu(theta) * P.gravity)
    assert free < P.half_extent - P.radius  # no wall on the way
    distance = np.hypot(*end)
    # semi-implicit Euler stops v0 dt / 2 short of the continuous distance
    assert free - 0.75 * v0 * P.dt <= distance < free
    assert np.allclose(end / distance, [np.cos(theta), np.sin(theta)], atol=1e-4)  # straight line


def test_wall_bounce_matches_closed_form():
    v0 = 1.5
    a = P.mu_x * P.gravity
    bound = P.half_extent - P.radius
    v_wall = np.sqrt(v0 ** 2 - 2 * a * bound)
    expected_x = bound - (P.restitution * v_wall) ** 2 / (2 * a)
    end = simulate_warp(np.zeros((1, 2), np.float32), np.array([[P.mass * v0, 0.0]]), P)[0]
    assert abs(end[0] - expected_x) < 2 * v0 * P.dt
    assert abs(end[1]) < 1e-6


def test_every_push_ends_on_the_table_at_rest():
    rng = np.random.default_rng(0)
    task = get_task("ball")
    impulses = task.sample_box(rng, 3000)
    end = simulate_warp(np.zeros((3000, 2), np.float32), impulses, P)
    assert np.all(np.abs(end) <= P.half_extent - P.radius + 1e-6)
    longer = simulate_warp(np.zeros((3000, 2), np.float32), impulses, BallParams(max_steps=8000))
    np.testing.assert_array_equal(end, longer)  # at rest: more steps change nothing


def test_map_is_nonlinear_because_of_walls():
    impulses = np.array([[0.05, 0.0], [0.10, 0.0], [0.12, 0.0], [0.15, 0.0]])
    end = simulate_warp(np.zeros((4, 2), np.float32), impulses, P)[:, 0]
    assert end[1] > 3.5 * end[0]  # quadratic in the impulse while free ...
    assert end[3] < end[2]  # ... and not even monotone once the rim throws the ball back


def test_warp_equals_numpy_reference():
    rng = np.random.default_rng(1)
    impulses = get_task("ball").sample_box(rng, 2000)
    start = np.zeros((2000, 2), np.float32)
    np.testing.assert_allclose(simulate_warp(start, impulses, P), simulate_numpy(start, impulses, P), atol=2e-5)


def test_batch_composition_does_not_change_a_row():
    rng = np.random.default_rng(2)
    impulses = get_task("ball").sample_box(rng, 500)
    start = np.zeros((500, 2), np.float32)
    whole = simulate_warp(start, impulses, P)
    part = simulate_warp(start[:7], impulses[:7], P)
    np.testing.assert_array_equal(whole[:7], part)


def test_hidden_set_has_five_separated_components():
    task = get_task("ball")
    region = task.make_region(task.make_state(None), None)
    assert region.num_components == 5
    assert count_components(region, task.action_low, task.action_high, resolution=400) == 5


def test_membership_of_known_points():
    task = get_task("ball")
    region = task.make_region(None, None)
    center = np.array([0.02, -0.015])
    polar = lambda r, deg: center + r * np.array([np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))])
    points = np.array([polar(0.08, 35), polar(0.08, 120), polar(0.08, 200), polar(0.1, 280), polar(0.07, 330),
                       polar(0.08, 80), polar(0.02, 35), polar(0.14, 120), [0.0, 0.0]])
    np.testing.assert_array_equal(region.component(points), [0, 1, 2, 3, 4, -1, -1, -1, -1])


def test_components_are_unequal_and_the_set_is_off_centre():
    task = get_task("ball")
    region = task.make_region(None, None)
    grid = task.sample_box(np.random.default_rng(4), 200_000)
    comp = region.component(grid)
    areas = np.bincount(comp[comp >= 0], minlength=5)
    assert areas.max() > 4 * areas.min()
    valid = grid[comp >= 0]
    assert np.linalg.norm(valid.mean(axis=0)) > 0.01  # N s: the valid set's mean is off the box centre
