"""`ndiv-train evaluate --f-current`: where F takes the current state from when the table's next states are
predicted, recorded in eval.json and named by the report; chain fits shared by the runs of a process."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ndiv_cli.common import run as run_cli
from ndiv_cli.train import app
from ndiv_data import outcomes
from ndiv_data.generate import GenerateRequest, generate
from ndiv_train.evaluation import report
from ndiv_train.evaluation.evaluate import samples_path
from ndiv_train.sample import chain_fit, load_run

ROPE = {"n": 60, "dense_n": 64, "states": 4, "test_states": 1, "seed": 2, "image_size": 32}
FIT = {"method": "ndiv", "hidden": 32, "feature_dim": 8, "latent_dim": 3, "ae_batch": 8, "samples_per_state": 8,
       "ae_steps": 5, "steps": 10, "dynamics": "residual_chain", "f_motion_state": "true"}
CURRENTS = ("read", "given", "fitted")


@pytest.fixture(scope="module")
def evals(tmp_path_factory):
    """A tiny rope run (a chain F whose motion is trained on true states) evaluated from each current."""
    from ndiv_train.train.fit import fit
    from ndiv_train.train.runs import plan_run

    root = tmp_path_factory.mktemp("current")
    generate(GenerateRequest("rope", root / "data", **ROPE))
    fit(plan_run(root / "data" / "sparse.h5", root / "run", False, FIT, preset="none"), progress=False)
    out = {}
    for current in CURRENTS:
        path = root / f"eval-{current}.json"
        argv = ["evaluate", "--run", root / "run", "--dense", root / "data" / "dense.h5", "--out", path, "--n", "32",
                "--f-current", current]
        assert run_cli(app, "ndiv-train", [str(a) for a in argv]) == 0
        out[current] = (json.loads(path.read_text()), dict(np.load(samples_path(path))))
    return root, out


def _row(samples: dict, part: str, row: str = "ndiv") -> np.ndarray:
    """The one test state's `part` of a row of samples.npz (row "state": the state itself)."""
    return next(v for k, v in samples.items() if k.startswith(f"{row}/") and k.endswith(f"/{part}"))


def test_each_current_is_recorded_and_predicts_as_the_run_does(evals):
    root, out = evals
    assert [out[c][0]["f_current"] for c in CURRENTS] == list(CURRENTS)
    nexts = {c: _row(out[c][1], "next") for c in CURRENTS}
    assert not np.allclose(nexts["read"], nexts["given"]) and not np.allclose(nexts["read"], nexts["fitted"])
    run = load_run(root / "run")
    low, high = run.info.action_low, run.info.action_high
    for current in CURRENTS:  # the saved actions predicted again outside the evaluation: the same next states
        samples = out[current][1]
        state, image = _row(samples, "state", "state"), _row(samples, "image", "state")
        actions = (_row(samples, "actions") - low) / (high - low) * 2.0 - 1.0
        run.f_current = current
        run.drawing = outcomes.drawing(run.data_path) if current == "fitted" else None
        again = run.predict_next_state(state[None], image[None], actions[None])[0]
        np.testing.assert_allclose(again, _row(samples, "next"), atol=1e-4, err_msg=current)


def test_the_report_names_a_current_other_than_the_read_out(evals, tmp_path):
    root, out = evals
    for current, needle in (("read", None), ("fitted", "the chain fitted to the image on the task's drawing"),
                            ("given", "the true state given (not a claim row)")):
        text = report.markdown(report.aggregate([out[current][0]]), [out[current][0]])
        assert (needle in text) if needle else "F's current state" not in text, current


def test_fits_are_shared_by_runs_that_read_an_image_alike(evals, monkeypatch):
    root, out = evals
    image = _row(out["read"][1], "image", "state")[None]
    first = load_run(root / "run").fitted_states(image)  # fitted in the evaluations above, or here
    calls = []
    real = chain_fit.fit_chain
    monkeypatch.setattr(chain_fit, "fit_chain", lambda *a, **k: calls.append(1) or real(*a, **k))
    np.testing.assert_array_equal(load_run(root / "run").fitted_states(image), first)  # another run object
    assert not calls
    image = image.copy()
    image[0, 0, 0] ^= 1  # another image: fitted anew
    load_run(root / "run").fitted_states(image)
    assert calls


def test_fits_kept_on_disk_serve_another_process(evals, monkeypatch):
    from ndiv_train.sample import trained_run

    root, out = evals
    image = _row(out["read"][1], "image", "state")[None]
    run = load_run(root / "run")
    run.drawing = outcomes.drawing(run.data_path)
    first = run.fitted_states(image)  # fitted on the drawing here or in the evaluations above: kept on disk
    monkeypatch.setattr(trained_run, "_FITS", {})  # what another process starts with
    calls = []
    monkeypatch.setattr(chain_fit, "fit_chain", lambda *a, **k: calls.append("fit"))
    monkeypatch.setattr(trained_run.chain_refine, "refine_chain", lambda *a, **k: calls.append("refine"))
    again = load_run(root / "run")
    again.drawing = outcomes.drawing(again.data_path)
    np.testing.assert_array_equal(again.fitted_states(image), first)  # read from disk, bit for bit
    assert not calls
    monkeypatch.setattr(trained_run, "_FITS", {})
    monkeypatch.setenv("NDIV_CACHE", "none")  # the cache off: fitted again
    with pytest.raises(TypeError):  # the stand-in fit returns nothing: proof that it was called
        again.fitted_states(image)
    assert calls == ["fit"]


@pytest.mark.parametrize("current, needle", [("fitted", "cannot be given the current state"),  # a direct F
                                             ("given", "cannot be given the current state"),
                                             ("x", "F's current state is one of read, given, fitted")])
def test_a_current_the_run_cannot_take_is_one_error_line(ball_run, ball_dir, tmp_path, capsys, current, needle):
    out = tmp_path / "e.json"
    argv = ["evaluate", "--run", ball_run.run_dir, "--dense", ball_dir / "dense.h5", "--out", out, "--f-current", current]
    code = run_cli(app, "ndiv-train", [str(a) for a in argv])
    err = capsys.readouterr().err
    assert code != 0 and needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not out.exists()
