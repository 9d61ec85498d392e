"""Shared fixtures: a small ball and a small roller dataset per test session (generated once, a few seconds), the
tiny trainer files, and a tiny ball run fitted on the ball data."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def fit_cache_folder(tmp_path_factory):
    """The chain fits' disk cache (ndiv_train/sample/fit_cache.py) in a folder of this session, not ~/.cache."""
    import os

    os.environ["NDIV_CACHE"] = str(tmp_path_factory.mktemp("ndiv-cache"))
    yield
    os.environ.pop("NDIV_CACHE", None)


@pytest.fixture(scope="session")
def ball_dir(tmp_path_factory):
    from ndiv_data.generate import GenerateRequest, generate

    out = tmp_path_factory.mktemp("ball")
    generate(GenerateRequest("ball", out, n=300, dense_n=1000, seed=3, image_size=32))
    return out


@pytest.fixture(scope="session")
def roller(tmp_path_factory):
    """A small two-state roller folder: sparse rows over two states, dense rows of two held-out states."""
    from ndiv_data.generate import GenerateRequest, generate

    out = tmp_path_factory.mktemp("roller")
    generate(GenerateRequest("roller", out, n=150, dense_n=200, states=2, test_states=2, seed=5, image_size=16))
    return out


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    """A tiny trainer file (tests/train_data.py: two states, two action clusters each) and its dense twin."""
    from tests.train_data import write_tiny

    folder = tmp_path_factory.mktemp("tiny")
    write_tiny(folder / "dense.h5", kind="dense")
    return write_tiny(folder / "sparse.h5")


PLAN_FIT = {"hidden": 32, "feature_dim": 8, "latent_dim": 3, "ae_batch": 8, "samples_per_state": 16,
            "ae_steps": 5, "steps": 20}


@pytest.fixture(scope="session")
def ball_run(ball_dir, tmp_path_factory):
    """A tiny ball run (direct F) on the session's ball data: proposals, planning and forward models."""
    from ndiv_train.sample import load_run
    from ndiv_train.train.fit import fit
    from ndiv_train.train.runs import plan_run

    out = tmp_path_factory.mktemp("plan") / "run"
    fit(plan_run(ball_dir / "sparse.h5", out, False, PLAN_FIT, preset="none"), progress=False)
    return load_run(out)


# DataLoader workers fork. JAX and TensorFlow start threads when first imported, and a fork after
# that can deadlock (JAX warns so), so the forking tests run before any test imports either.
FORKING_FIRST = ("test_loaders_torch.py",)


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: item.path.name not in FORKING_FIRST)  # stable: the rest keep their order
