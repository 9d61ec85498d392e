"""Shared fixtures: one small ball dataset per test session (generated once, a few seconds)."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def ball_dir(tmp_path_factory):
    from ndiv_data.generate import GenerateRequest, generate

    out = tmp_path_factory.mktemp("ball")
    generate(GenerateRequest("ball", out, n=300, dense_n=1000, seed=3, image_size=32))
    return out


# DataLoader workers fork. JAX and TensorFlow start threads when first imported, and a fork after
# that can deadlock (JAX warns so), so the forking tests run before any test imports either.
FORKING_FIRST = ("test_loaders_torch.py",)


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: item.path.name not in FORKING_FIRST)  # stable: the rest keep their order
