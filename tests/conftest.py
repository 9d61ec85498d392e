"""Shared fixtures: one small ball dataset per test session (generated once, a few seconds)."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def ball_dir(tmp_path_factory):
    from ndiv_data.build import GenerateRequest, generate

    out = tmp_path_factory.mktemp("ball")
    generate(GenerateRequest("ball", out, n=300, dense_n=1000, seed=3, image_size=32))
    return out
