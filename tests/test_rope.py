"""Rope task physics: XPBD rod checks, Warp == NumPy, states, the hidden valid set, images."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ndiv_data.constraints import count_components
from ndiv_data.sim import rod_model, xpbd_rod
from ndiv_data.tasks import get_task

TASK = get_task("rope")
P = TASK.params


@pytest.fixture(scope="module")
def pushes():
    """40 pushes on 4 rope states, the strongest half of the impulse range."""
    rng = np.random.default_rng(0)
    states = np.stack([TASK.state_for(0, i) for i in range(4)])
    start = np.repeat(states, 10, axis=0)
    low, high = TASK.action_low.copy(), TASK.action_high.copy()
    low[2] = 0.5 * (low[2] + high[2])
    return start, rng.uniform(low, high, size=(len(start), 3)).astype(np.float32)


@pytest.fixture(scope="module")
def traced(pushes):
    start, actions = pushes
    return xpbd_rod.simulate_numpy(start, actions, P, trace=True)


def test_warp_equals_numpy_in_both_layouts(pushes, traced):
    start, actions = pushes
    final_np, steps_np, _, _ = traced
    for layout in ("env", "particle"):
        final, steps = xpbd_rod.simulate_warp(start, actions, P, layout=layout)
        np.testing.assert_array_equal(steps, steps_np, err_msg=layout)
        np.testing.assert_allclose(final, final_np, atol=1e-5, err_msg=layout)


def test_segment_lengths_stay_within_one_percent(traced):
    _, _, _, stretch = traced  # every substep, every rope
    assert stretch.max() < 0.01


def test_no_nan_and_every_rope_comes_to_rest(pushes, traced):
    final, steps, _, _ = traced
    assert np.isfinite(final).all()
    assert steps.max() < P.max_steps


def test_rope_is_at_rest_when_recorded(pushes):
    start, actions = pushes
    final, _ = xpbd_rod.simulate_warp(start, actions, P)
    again, steps = xpbd_rod.simulate_warp(final, np.zeros_like(actions), P)
    np.testing.assert_array_equal(again, final)  # static friction holds it exactly
    assert (steps == P.rest_steps).all()


def test_energy_does_not_grow_after_the_push(traced):
    _, _, energy, _ = traced  # kinetic + bending, row 0 right after the push
    assert (energy.max(axis=0) <= energy[0] * 1.01).all()
    assert (energy[-1] < 0.5 * energy[0]).all()  # friction took most of it


@pytest.mark.parametrize("angle", [0.0, np.pi, 0.6, -2.5])
def test_push_moves_the_contact_region_along_the_push(angle):
    state = TASK.state_for(0, 1)[None]
    arc = np.array([0.3 * P.length, 0.5 * P.length, 0.7 * P.length])
    actions = np.stack([arc, np.full(3, angle), np.full(3, 0.015)], axis=1)
    states = np.repeat(state, 3, axis=0)
    final, _ = xpbd_rod.simulate_warp(states, actions, P)
    direction = rod_model.push_direction(states, actions, P)
    nearest = np.rint(arc / P.rest_length).astype(int)
    rows = np.arange(3)
    moved = (final.reshape(3, -1, 2) - states.reshape(3, -1, 2))[rows, nearest]
    along = np.sum(moved * direction, axis=1)
    assert (along > 0.01).all()  # at least 1 cm along the push
    assert (along > 0.7 * np.linalg.norm(moved, axis=1)).all()  # mostly along it


def test_push_moves_total_momentum_and_spreads_it():
    state = TASK.state_for(0, 2)[None]
    action = np.array([[0.2, 0.3, 0.02]])
    v = rod_model.push_velocities(state, action, P)
    momentum = P.particle_mass * v.sum(axis=1)[0]
    np.testing.assert_allclose(momentum, 0.02 * rod_model.push_direction(state, action, P)[0], rtol=1e-5)
    assert (np.linalg.norm(v[0], axis=1) > 0.05 * np.linalg.norm(v[0], axis=1).max()).sum() >= 4


def test_results_do_not_depend_on_the_batch(pushes):
    start, actions = pushes
    together, _ = xpbd_rod.simulate_warp(start, actions, P)
    for k in (0, 17, 39):
        alone, _ = xpbd_rod.simulate_warp(start[k:k + 1], actions[k:k + 1], P)
        np.testing.assert_array_equal(alone[0], together[k])
    again, _ = xpbd_rod.simulate_warp(start, actions, P)
    np.testing.assert_array_equal(again, together)


def test_states_are_deterministic_on_the_table_at_rest_and_untangled():
    states = np.stack([TASK.state_for(7, i) for i in range(12)])
    np.testing.assert_array_equal(states, np.stack([TASK.state_for(7, i) for i in range(12)]))
    assert not np.array_equal(states[0], TASK.state_for(8, 0))
    assert np.abs(states).max() < P.half_extent - 0.05
    assert not rod_model.self_contact(states, P).any()
    assert rod_model.segment_stretch(states, P).max() < 0.01
    rest, steps = xpbd_rod.simulate_warp(states, np.zeros((12, 3)), P)
    np.testing.assert_array_equal(rest, states)


def test_hidden_set_has_four_components_and_a_keepout_disc():
    for sid in range(3):
        state = TASK.state_for(0, sid)
        region = TASK.region_for(0, sid, state)
        assert region.num_components == 4
        periodic = np.array([False, True, False])
        assert count_components(region, TASK.action_low, TASK.action_high, 48, periodic) == 4
        x, y, r = region.keepout[0]
        gap = np.linalg.norm(state.reshape(-1, 2) - [x, y], axis=1).min() - r
        assert 0.04 <= gap <= 0.12 and abs(x) + r <= P.half_extent and abs(y) + r <= P.half_extent
        np.testing.assert_array_equal(TASK.keepout(state), region.keepout[0])


def test_outcome_limits():
    state = TASK.state_for(0, 0)
    x, y, r = TASK.keepout(state)
    pts = state.reshape(-1, 2)
    off_table = (pts + [P.half_extent, 0.0]).ravel()
    in_disc = (pts - pts[0] + [x, y]).ravel()
    folded = pts.copy()
    folded[20:] = folded[19] - (folded[20:] - folded[19])  # second half laid back onto the first
    unsettled = np.full_like(state, np.nan)
    nxt = np.stack([state, off_table, in_disc, folded.ravel(), unsettled])
    starts = np.repeat(state[None], len(nxt), axis=0)
    ok = TASK.outcome_valid(starts, np.zeros((len(nxt), 3)), nxt)
    np.testing.assert_array_equal(ok, [True, False, False, False, False])


def test_a_predicted_rope_is_not_held_to_its_segment_lengths():
    state = TASK.state_for(0, 0)
    pts = state.reshape(-1, 2)
    stretched = (pts - pts.mean(0)) * 1.05 + pts.mean(0)  # every segment 5% long, the rope where it was
    nxt = np.stack([state, stretched.ravel(), (pts + [P.half_extent, 0.0]).ravel()])
    starts = np.repeat(state[None], 3, axis=0)
    np.testing.assert_array_equal(TASK.outcome_valid(starts, np.zeros((3, 3)), nxt), [True, False, False])
    np.testing.assert_array_equal(TASK.outcome_valid(starts, np.zeros((3, 3)), nxt, simulated=False),
                                  [True, True, False])


def test_simulate_marks_ropes_not_at_rest():
    task = get_task("rope", max_steps=20)
    state = task.state_for(0, 0)[None]
    nxt = task.simulate(state, np.array([[0.3, 0.0, 0.03]], np.float32))
    assert np.isnan(nxt).all() and not task.outcome_valid(state, np.zeros((1, 3)), nxt)[0]


def test_images_show_the_rope():
    states = np.stack([TASK.state_for(0, i) for i in range(3)])
    images = TASK.render(states, 64)
    assert images.shape == (3, 64, 64, 3) and images.dtype == np.uint8
    np.testing.assert_array_equal(images, TASK.render(states, 64))
    blue = (images[..., 2].astype(int) - images[..., 0]) > 60
    assert (blue.sum(axis=(1, 2)) > 40).all()  # a 0.6 m x 2.5 cm rope covers ~50 pixels at 64 x 64
    assert TASK.render(states, 128).shape == (3, 128, 128, 3)


def test_draw_actions_draws_arrows():
    state = TASK.state_for(0, 0)
    image = TASK.render(state[None], 128)[0]
    actions = np.array([[0.1, 0.0, 0.03], [0.5, np.pi, 0.02]])
    drawn = TASK.draw_actions(image, state, actions, [(255, 0, 0), (0, 255, 0)])
    assert (drawn != image).any(axis=2).sum() > 20


def test_parameters_round_trip_through_sim_params():
    task = get_task("rope", num_particles=24, length=0.4)
    again = get_task("rope", **task.sim_params())
    assert again.params == task.params and again.state_dim == 48
    assert again.action_high[0] == pytest.approx(0.4)


def test_generated_rows_are_valid_and_reproducible(tmp_path):
    from ndiv_data.generate import GenerateRequest, build_kind

    req = GenerateRequest("rope", tmp_path, n=40, dense_n=300, states=2, test_states=1, seed=2, image_size=32)
    _, arrays, _ = build_kind(req, "dense")
    state = arrays["states/state"][0]
    region = TASK.region_for(2, int(arrays["states/id"][0]), state)
    np.testing.assert_array_equal(region.component(arrays["action"]), arrays["constraint/component"])
    assert len(np.unique(arrays["constraint/component"])) >= 3
    starts = np.repeat(state[None], 300, axis=0)
    assert TASK.outcome_valid(starts, arrays["action"], arrays["next_state"]).all()
    np.testing.assert_array_equal(TASK.simulate(starts[:30], arrays["action"][:30]), arrays["next_state"][:30])
    np.testing.assert_array_equal(TASK.render(arrays["next_state"][:30], 32), arrays["next_image"][:30])


def test_a_short_rope_works_too():
    params = replace(P, num_particles=12, length=0.2)
    rng = np.random.default_rng(1)
    start = np.zeros((3, 12, 2), np.float32)
    start[:, :, 0] = np.arange(12) * params.rest_length - 0.1
    actions = np.column_stack([rng.uniform(0, 0.2, 3), rng.uniform(-3, 3, 3), np.full(3, 0.005)])
    final, steps = xpbd_rod.simulate_warp(start.reshape(3, -1), actions, params)
    ref, ref_steps = xpbd_rod.simulate_numpy(start.reshape(3, -1), actions, params)
    np.testing.assert_allclose(final, ref, atol=1e-5)
    assert (steps < params.max_steps).all() and rod_model.segment_stretch(final, params).max() < 0.01

