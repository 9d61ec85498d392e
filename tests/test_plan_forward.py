"""Another run's forward model, or the mean of several (TrainedRun.forward_from, sample/forward_mean.py),
ranking a run's proposals: `ndiv-train propose --f-run`."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ndiv_cli.common import run as run_cli
from ndiv_cli.train import app
from ndiv_data.errors import NdivError


def _moved_f(ball_run):
    """The run again, its F's weights moved by 0.05: another forward model of the same file."""
    import torch

    from ndiv_train.sample import load_run

    moved = load_run(ball_run.run_dir)
    with torch.no_grad():
        for weight in moved.nets["dyn"].parameters():
            weight.add_(0.05)
    return moved


def test_another_runs_forward_model_predicts_and_is_named(ball_run, ball_dir, tmp_path, capsys):
    """forward_from: a run's predictions become another run's F's (here the same run with F's weights
    moved), and the answer names that F; a run of another file is refused."""
    from types import SimpleNamespace

    from ndiv_train.sample import load_run

    early = _moved_f(ball_run)
    states, images, _ = ball_run.load_states(ball_dir / "dense.h5", [0])
    actions = ball_run.sample_actions(states, images, 20, rng=0)
    own = ball_run.predict_next_state(states, images, actions)
    borrowed = load_run(ball_run.run_dir)
    borrowed.forward_from(early)
    assert np.array_equal(borrowed.predict_next_state(states, images, actions),
                          early.predict_next_state(states, images, actions))
    assert not np.allclose(early.predict_next_state(states, images, actions), own)
    assert borrowed.forward_model == {"run": str(early.run_dir), "current": "read", "symmetric": False}
    borrowed.forward_from(None)
    assert np.array_equal(borrowed.predict_next_state(states, images, actions), own)
    with pytest.raises(NdivError, match="predicts for runs of its own training file only"):
        borrowed.forward_from(SimpleNamespace(data_path=tmp_path / "other.h5", run_dir="runs/other"))
    out = tmp_path / "f.json"
    argv = ["propose", "--run", str(ball_run.run_dir), "--data", str(ball_dir / "dense.h5"), "--state", "0",
            "--goal", "0.1,0.1", "-m", "50", "--f-run", str(ball_run.run_dir), "--out", str(out)]
    assert run_cli(app, "ndiv-train", argv) == 0, capsys.readouterr().err
    expected = {"run": str(ball_run.run_dir), "current": "read", "symmetric": False}
    assert json.loads(out.read_text())["forward_model"] == expected
    assert run_cli(app, "ndiv-train", argv + ["--f-run", str(ball_run.run_dir)]) == 0, capsys.readouterr().err
    assert json.loads(out.read_text())["forward_model"]["run"] == f"mean of {ball_run.run_dir}, {ball_run.run_dir}"


def test_a_mean_of_forward_models_predicts_their_mean(ball_run, ball_dir, tmp_path):
    """MeanForward: a run ranked by two F predicts the mean of their predictions; runs of another file,
    or reading the state otherwise, are refused."""
    from types import SimpleNamespace

    from ndiv_train.sample import load_run
    from ndiv_train.sample.forward_mean import MeanForward

    moved = _moved_f(ball_run)
    states, images, _ = ball_run.load_states(ball_dir / "dense.h5", [0])
    actions = ball_run.sample_actions(states, images, 20, rng=0)
    own, other = (r.predict_next_state(states, images, actions) for r in (ball_run, moved))
    ranked = load_run(ball_run.run_dir)
    ranked.forward_from(MeanForward([ball_run, moved]))
    np.testing.assert_allclose(ranked.predict_next_state(states, images, actions), 0.5 * (own + other), rtol=1e-6)
    assert not np.allclose(own, other)
    assert ranked.forward_model["run"] == f"mean of {ball_run.run_dir}, {moved.run_dir}"
    with pytest.raises(NdivError, match="trained on one file"):
        MeanForward([ball_run, SimpleNamespace(data_path=tmp_path / "other.h5", f_current="read")])
    with pytest.raises(NdivError, match="read the current state alike"):
        MeanForward([ball_run, SimpleNamespace(data_path=ball_run.data_path, f_current="given")])


def test_only_a_chain_forward_model_averages_its_symmetries(ball_run):
    with pytest.raises(NdivError, match="averages a chain's symmetries"):
        ball_run.f_symmetric = True
    ball_run.f_symmetric = False  # turning it off is always allowed
    assert ball_run.forward_model["symmetric"] is False
