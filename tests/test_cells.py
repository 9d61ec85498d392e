"""Rope and roller: cells shared by every state (the default) or drawn per state; the keep-out disc drawn."""
from __future__ import annotations

import numpy as np
import pytest

from ndiv_data.errors import NdivError
from ndiv_data.tasks import get_task, task_overrides
from ndiv_data.tasks.base import KEEPOUT_RGB


@pytest.mark.parametrize("name", ["rope", "roller"])
def test_shared_cells_are_the_same_for_every_state_of_a_seed(name):
    task = get_task(name)
    assert task.params.cells == "shared" and task.sim_params()["cells"] == "shared"
    states = [task.state_for(0, sid) for sid in range(2)]
    a, b = (task.region_for(0, sid, s) for sid, s in enumerate(states))
    np.testing.assert_array_equal(a.low, b.low)
    np.testing.assert_array_equal(a.high, b.high)
    assert not np.array_equal(a.keepout, b.keepout)  # the state still shapes the set: its own disc
    assert not np.array_equal(task.region_for(1, 0, states[0]).low, a.low)  # another seed, other cells


@pytest.mark.parametrize("name", ["rope", "roller"])
def test_per_state_cells_differ_between_states(name):
    task = get_task(name, cells="per_state")
    states = [task.state_for(0, sid) for sid in range(2)]
    a, b = (task.region_for(0, sid, s) for sid, s in enumerate(states))
    assert not np.array_equal(a.low, b.low)
    assert get_task(name, **task.sim_params()).params == task.params  # the mode round-trips through the file


@pytest.mark.parametrize("name", ["rope", "roller"])
def test_the_keepout_disc_is_drawn_unless_switched_off(name):
    task, hidden = get_task(name), get_task(name, show_keepout=False)
    state = task.state_for(0, 0)
    x, y, _ = task.keepout(state)
    size = 64
    col = int((x / task.view_half() + 1) * 0.5 * size)
    row = int((1 - y / task.view_half()) * 0.5 * size)
    shown, plain = task.render(state[None], size)[0], hidden.render(state[None], size)[0]
    np.testing.assert_array_equal(shown[row, col], KEEPOUT_RGB)
    assert not np.array_equal(plain[row, col], KEEPOUT_RGB)
    grey = (shown != plain).any(axis=2).sum()
    assert grey > 20  # a disc of radius >= 5 cm covers > 20 pixels at 64 x 64


def test_cells_choice_is_checked():
    assert task_overrides("rope") == {} and task_overrides("roller", "per_state") == {"cells": "per_state"}
    with pytest.raises(NdivError, match="unknown cells 'foo'"):
        task_overrides("rope", "foo")
    with pytest.raises(NdivError, match="--cells is for"):
        task_overrides("ball", "shared")
