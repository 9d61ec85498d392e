"""Render and compare (ndiv_train/sample/chain_fit.py, chain_refine.py): a rope read off the task's own images."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from ndiv_data import render
from ndiv_data.tasks import get_task
from ndiv_data.tasks.base import KEEPOUT_RGB
from ndiv_data.tasks.rope import END_RGB, ROPE_RGB
from ndiv_train.sample import chain_fit, chain_refine

TASK = get_task("rope")
P = TASK.params


@pytest.fixture(scope="module")
def ropes():
    """(images, chains) of 12 rope states, 64 x 64 as the task draws them."""
    states = np.stack([TASK.state_for(3, i) for i in range(12)])
    return TASK.render(states, 64), states.reshape(len(states), -1, 2)


@pytest.fixture(scope="module")
def look(ropes):
    images, chains = ropes
    return chain_fit.calibrate(images[:8], chains[:8], P.half_extent, P.width, steps=100)


def test_calibration_finds_the_renderers_colours(look):
    np.testing.assert_allclose(look.table.numpy(), np.array(render.TABLE_RGB) / 255, atol=1e-6)
    np.testing.assert_allclose(look.body.numpy(), np.array(ROPE_RGB) / 255, atol=2 / 255)
    np.testing.assert_allclose(look.end.numpy(), np.array(END_RGB) / 255, atol=2 / 255)
    np.testing.assert_allclose(look.other.numpy(), np.array(KEEPOUT_RGB) / 255, atol=2 / 255)
    assert look.view_half == pytest.approx(1.08 * P.half_extent)


def test_soft_render_gradient_matches_finite_differences(look):
    grid = chain_fit.pixel_centres(16, 0.1, torch.float64)
    small = chain_fit.Appearance(**{k: (v.double() if torch.is_tensor(v) else v) for k, v in vars(look).items()})
    small.size, small.view_half = 16, 0.1
    points = (torch.rand(2, 5, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) - 0.5) * 0.12
    points.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: chain_fit.soft_render(p, small, grid), (points,), eps=1e-7, atol=1e-5)


def test_projection_holds_every_segment_at_its_rest_length():
    rng = np.random.default_rng(0)
    points = torch.tensor(np.cumsum(rng.normal(0, 0.02, (3, 40, 2)), axis=1))
    chain_fit.project_lengths(points, 0.015, sweeps=200)
    np.testing.assert_allclose(torch.diff(points, dim=1).norm(dim=-1).numpy(), 0.015, atol=1e-6)


def test_a_rope_is_read_off_its_image_to_a_fraction_of_a_pixel(ropes, look):
    """Held-apart ropes from a read-out shifted 1.5 cm and turned 3 degrees about its centre (a 64-pixel
    image's pixel is 1.7 cm): the fit comes back to within 0.6 cm per particle on the mean."""
    images, chains = ropes[0][8:], ropes[1][8:]
    turn = np.deg2rad(3.0)
    rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    centre = chains.mean(axis=1, keepdims=True)
    init = (chains - centre) @ rot.T + centre + np.array([0.012, -0.009])
    fitted = chain_fit.fit_chain(images, init, look, P.rest_length, schedule=((2.0, 100), (1.0, 100), (0.5, 50)))
    before = np.linalg.norm(init - chains, axis=-1).mean()
    after = np.linalg.norm(fitted - chains, axis=-1).mean()
    assert before > 0.015 and after < 0.006, (before, after)


def test_slide_moves_a_straight_chain_along_itself():
    chain = np.stack([np.linspace(0, 0.39, 40), np.full(40, 0.1)], axis=1)
    np.testing.assert_allclose(chain_refine.slide(chain, 0.0), chain, atol=1e-12)
    np.testing.assert_allclose(chain_refine.slide(chain, 0.004), chain + [0.004, 0.0], atol=1e-12)
    np.testing.assert_allclose(chain_refine.slide(chain, -0.025), chain - [0.025, 0.0], atol=1e-12)


def test_the_tasks_drawing_pins_a_rope_to_a_tenth_of_a_pixel(ropes):
    """Ropes (drawn with their keep-out disc) from an init slid 1 cm along itself and shifted 0.5 cm (what
    the soft fit leaves, at its worst): refined on the task's drawing of the rope alone, they come back to
    within 0.15 cm per particle on the mean, none more than 0.25 cm (a pixel is 1.7 cm), every segment at
    its rest length."""
    images, chains = ropes[0][8:], ropes[1][8:]
    draw_task = get_task("rope", show_keepout=False)
    pixel = 2 * draw_task.view_half() / images.shape[1]
    errors = []
    for image, chain in zip(images, chains):
        init = chain_refine.slide(chain, 0.01) + np.array([0.004, -0.003])
        refined = chain_refine.refine_chain(image, init, lambda c: draw_task.render(c.reshape(len(c), -1), 64),
                                            P.rest_length, pixel)
        errors.append([np.linalg.norm(x - chain, axis=-1).mean() for x in (init, refined)])
        np.testing.assert_allclose(np.linalg.norm(np.diff(refined, axis=0), axis=1), P.rest_length, rtol=1e-3)
    before, after = np.array(errors).T
    assert before.mean() > 0.01 and after.mean() < 0.0015 and after.max() < 0.0025, errors
