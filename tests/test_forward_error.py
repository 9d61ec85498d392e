"""The forward model's error in physical units, read off the state layout (evaluation/forward_error.py)."""
import numpy as np
import pytest

from ndiv_train.evaluation.forward_error import forward_scores, physical_error

ROLLER = {"dim": 3, "fields": [{"name": "position", "units": "m", "start": 0, "stop": 2},
                               {"name": "heading", "units": "rad", "start": 2, "stop": 3}]}
ROPE = {"dim": 6, "fields": [{"name": "particles", "units": "m", "start": 0, "stop": 6}]}


def test_points_are_compared_in_centimetres_and_angles_wrapped_in_degrees():
    actual = np.array([[0.0, 0.0, np.pi - 0.01], [0.1, 0.2, 0.0]])
    predicted = np.array([[0.03, 0.04, -np.pi + 0.01], [0.1, 0.2, np.radians(10.0)]])  # 5 cm off, then 0
    err = physical_error(ROLLER, predicted, actual)
    assert err["pos_cm"] == pytest.approx(2.5)  # (5 + 0) / 2
    assert err["angle_deg"] == pytest.approx((np.degrees(0.02) + 10.0) / 2)  # across the wrap: 0.02 rad, not 2 pi


def test_a_rope_error_is_the_mean_over_its_particles():
    actual = np.zeros((1, 6))
    predicted = np.array([[0.01, 0.0, 0.0, 0.02, 0.0, 0.0]])  # particles off by 1, 2 and 0 cm
    assert physical_error(ROPE, predicted, actual) == {"pos_cm": pytest.approx(1.0), "angle_deg": None}


def test_no_move_and_the_simulator_go_through_the_same_function():
    current = np.array([0.0, 0.0, 0.0])
    simulated = np.array([[0.3, 0.4, 0.5], [0.0, 0.1, -0.5]])
    scores = forward_scores(ROLLER, current, simulated, predicted=simulated + [0.0, 0.01, 0.0])
    assert scores["nomove_pos_cm"] == pytest.approx((50.0 + 10.0) / 2)
    assert scores["nomove_angle_deg"] == pytest.approx(np.degrees(0.5))
    assert scores["fwd_pos_cm"] == pytest.approx(1.0) and scores["fwd_angle_deg"] == pytest.approx(0.0)
    assert scores["sim_pos_cm"] == 0.0 and scores["sim_angle_deg"] == 0.0
    assert "fwd_pos_cm" not in forward_scores(ROLLER, current, simulated, predicted=None)  # a row without F


def test_shapes_must_match():
    with pytest.raises(ValueError, match="differ in shape"):
        physical_error(ROLLER, np.zeros((2, 3)), np.zeros((3, 3)))
