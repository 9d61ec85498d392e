"""Roller task physics: rolling-cylinder closed forms, spin, sliding, Warp == NumPy, the hidden valid set."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ndiv_data.constraints import count_components
from ndiv_data.sim import rigid_capsule
from ndiv_data.tasks import get_task

TASK = get_task("roller")
P = TASK.params
# no rolling resistance and a huge table: the capsule keeps its rolling speed
FREE = replace(P, rolling_resistance=0.0, half_extent=50.0)
AT_ORIGIN = np.zeros((1, 3), np.float32)


def hit(along=0.0, height=0.0, angle=0.0, impulse=0.05):
    return np.array([[along, height, angle, impulse]])


def test_centre_hit_across_the_axis_rolls_at_two_thirds():
    pose, motion, _ = rigid_capsule.simulate_warp(AT_ORIGIN, hit(), FREE, max_steps=2000)
    v0 = 0.05 / P.mass
    speed = np.hypot(*motion[0, :2])
    expected = v0 / (1 + P.inertia_roll / (P.mass * P.radius ** 2))  # 0.675 v0 for this capsule
    assert speed == pytest.approx(expected, rel=1e-3)
    assert speed == pytest.approx(2 / 3 * v0, rel=0.02)  # the solid cylinder's 2/3
    assert motion[0, 3] * P.radius == pytest.approx(speed, rel=1e-4)  # rolling without slipping
    assert abs(motion[0, 0]) < 1e-6 and abs(pose[0, 2]) < 1e-6  # straight across, no spin


def test_hit_at_the_centre_of_percussion_rolls_from_the_start():
    height = P.inertia_roll / (P.mass * P.radius)
    _, motion, _ = rigid_capsule.simulate_warp(AT_ORIGIN, hit(height=height), FREE, max_steps=500)
    assert np.hypot(*motion[0, :2]) == pytest.approx(0.05 / P.mass, rel=1e-3)  # no slip, no loss


def test_backspin_slows_and_topspin_speeds_the_roll():
    speeds = []
    for height in (-0.8 * P.radius, 0.0, 0.8 * P.radius):
        _, motion, _ = rigid_capsule.simulate_warp(AT_ORIGIN, hit(height=height), FREE, max_steps=2000)
        speeds.append(np.hypot(*motion[0, :2]))
    assert speeds[0] < speeds[1] < speeds[2]


def test_off_centre_hit_spins_it():
    pose, _, _ = rigid_capsule.simulate_warp(AT_ORIGIN, hit(along=0.06), P)
    assert pose[0, 2] > 0.3  # a push on the +normal side of the +axis end turns it anticlockwise
    mirrored, _, _ = rigid_capsule.simulate_warp(AT_ORIGIN, hit(along=-0.06), P)
    assert mirrored[0, 2] == pytest.approx(-pose[0, 2], abs=1e-5)


def test_axial_hit_slides_the_closed_form_distance():
    v0 = 0.05 / P.mass
    pose, _, _ = rigid_capsule.simulate_warp(AT_ORIGIN, hit(angle=np.pi / 2), P)
    free = v0 ** 2 / (2 * P.mu * P.gravity)
    assert free - 1.5 * v0 * P.dt <= pose[0, 0] <= free + 1e-6
    assert abs(pose[0, 1]) < 1e-6 and abs(pose[0, 2]) < 1e-6


def test_rolling_resistance_stops_it_at_the_closed_form_distance():
    # slip phase: dv/dt = -mu g, d(r s)/dt = (mu - c_rr) g / k, k = I_roll / (m r^2) (the brake torque acts
    # on the roll throughout); then rolling, decelerating at c_rr g / (1 + k)
    mu, c_rr, g = P.mu, P.rolling_resistance, P.gravity
    v0 = 0.05 / P.mass
    k = P.inertia_roll / (P.mass * P.radius ** 2)
    slip_time = v0 / (g * (mu + (mu - c_rr) / k))
    v_roll = v0 - mu * g * slip_time
    expected = v0 * slip_time - 0.5 * mu * g * slip_time ** 2 + v_roll ** 2 / (2 * c_rr * g / (1 + k))
    pose, _, _ = rigid_capsule.simulate_warp(AT_ORIGIN, hit(), P)
    assert pose[0, 1] == pytest.approx(expected, rel=0.01)


def test_capsule_stays_rigid_and_comes_to_rest():
    rng = np.random.default_rng(0)
    states = np.stack([TASK.state_for(0, i) for i in range(8)])
    starts = np.repeat(states, 8, axis=0)
    actions = TASK.sample_box(rng, len(starts)).astype(np.float32)
    pose, motion, steps = rigid_capsule.simulate_warp(starts, actions, P)
    ends = rigid_capsule.capsule_axis_points(pose, P, 2)
    np.testing.assert_allclose(np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1), P.length, rtol=1e-6)
    on_table = (np.abs(pose[:, :2]) <= P.half_extent).all(axis=1)
    assert (steps[on_table] < P.max_steps).all() and np.isfinite(pose).all()
    fastest = np.maximum(np.hypot(motion[:, 0], motion[:, 1]), np.abs(motion[:, 3]) * P.radius)
    assert (fastest[on_table] < P.rest_speed).all()


def test_warp_equals_numpy():
    rng = np.random.default_rng(1)
    states = np.repeat(np.stack([TASK.state_for(0, i) for i in range(6)]), 10, axis=0)
    actions = TASK.sample_box(rng, len(states)).astype(np.float32)
    pose, motion, steps = rigid_capsule.simulate_warp(states, actions, P)
    ref_pose, ref_motion, ref_steps = rigid_capsule.simulate_numpy(states, actions, P)
    same = steps == ref_steps  # float32 cos/sin may differ by an ulp, so a rest test could flip
    assert same.mean() > 0.95
    np.testing.assert_allclose(pose[same], ref_pose[same], atol=1e-5)


def test_results_are_deterministic_and_independent_of_the_batch():
    rng = np.random.default_rng(2)
    states = np.repeat(TASK.state_for(0, 3)[None], 30, axis=0)
    actions = TASK.sample_box(rng, 30).astype(np.float32)
    together = TASK.simulate(states, actions)
    np.testing.assert_array_equal(TASK.simulate(states, actions), together)
    for k in (0, 29):
        np.testing.assert_array_equal(TASK.simulate(states[k:k + 1], actions[k:k + 1])[0], together[k])


def test_hidden_set_has_four_components_and_outcome_limits():
    state = TASK.state_for(0, 0)
    region = TASK.region_for(0, 0, state)
    assert region.num_components == 4
    periodic = np.array([False, False, True, False])
    assert count_components(region, TASK.action_low, TASK.action_high, 16, periodic) == 4
    x, y, r = TASK.keepout(state)
    nxt = np.array([state, [P.half_extent, 0.0, 0.0], [x, y, 0.0], [np.nan] * 3], np.float32)
    ok = TASK.outcome_valid(np.repeat(state[None], 4, axis=0), np.zeros((4, 4)), nxt)
    np.testing.assert_array_equal(ok, [True, False, False, False])


def test_generated_rows_are_valid(tmp_path):
    from ndiv_data.generate import GenerateRequest, build_kind

    req = GenerateRequest("roller", tmp_path, n=40, dense_n=400, states=2, test_states=1, seed=5, image_size=32)
    _, arrays, _ = build_kind(req, "dense")
    state = arrays["states/state"][0]
    region = TASK.region_for(5, int(arrays["states/id"][0]), state)
    np.testing.assert_array_equal(region.component(arrays["action"]), arrays["constraint/component"])
    assert len(np.unique(arrays["constraint/component"])) >= 3
    starts = np.repeat(state[None], 400, axis=0)
    assert TASK.outcome_valid(starts, arrays["action"], arrays["next_state"]).all()
    assert (np.abs(arrays["next_state"][:, 2]) <= np.pi).all()


def test_images_and_arrows():
    states = np.stack([TASK.state_for(0, i) for i in range(3)])
    images = TASK.render(states, 64)
    assert images.shape == (3, 64, 64, 3)
    green = (images[..., 1].astype(int) - images[..., 0]) > 40
    assert (green.sum(axis=(1, 2)) > 8).all()
    big = TASK.render(states[:1], 128)[0]
    drawn = TASK.draw_actions(big, states[0], np.array([[0.05, 0.0, 0.0, 0.1]]), [(0, 0, 255)])
    assert (drawn != big).any(axis=2).sum() > 10
