"""benchmarks/probe_smoothing.py: `boxes` draws only inside the hidden cells, in proportion, across the angle wrap."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ndiv_data.constraints import Boxes
from tests.script_module import SCRIPTS, load_script

probe = load_script("probe_smoothing", SCRIPTS.parent / "benchmarks")
LOW, HIGH = np.array([-1.0, -np.pi]), np.array([1.0, np.pi])


def box_truth() -> SimpleNamespace:
    """A truth-like object with the action box of a (position, angle) task."""
    return SimpleNamespace(low=LOW, high=HIGH,
                           normalize=lambda a: 2.0 * (np.asarray(a) - LOW) / (HIGH - LOW) - 1.0,
                           denormalize=lambda a: (np.asarray(a) + 1.0) * 0.5 * (HIGH - LOW) + LOW)


def test_boxes_draws_inside_the_cells_in_proportion_even_across_the_angle_wrap():
    # cell 0 runs from 2.8 rad past pi to 3.6 rad (-2.68): it straddles the wrap of the angle dim
    region = Boxes(low=np.array([[-0.5, 2.8], [0.2, -1.0]]), high=np.array([[0.5, 3.6], [0.9, 0.0]]),
                   period=np.array([0.0, 2 * np.pi]))
    truth, rng = box_truth(), np.random.default_rng(0)
    raw = rng.uniform(LOW, HIGH, (20000, 2))
    pool = truth.normalize(raw[region.component(raw) >= 0][:300])
    periodic = np.array([False, True])
    drawn = probe.boxes(pool, SimpleNamespace(region=region), truth, 5000, periodic, rng)
    labels = region.component(truth.denormalize(drawn))
    assert drawn.shape == (5000, 2) and (labels >= 0).all()
    share = np.mean(region.component(truth.denormalize(pool)) == 0)
    assert abs(np.mean(labels == 0) - share) < 0.03
    angles = truth.denormalize(drawn)[labels == 0, 1]
    assert (angles > 2.8).any() and (angles < -2.7).any()  # both sides of the wrap, nothing between
    assert not ((angles > -2.6) & (angles < 2.8)).any()
