"""Shared fixtures: the paper's parameters and a reproducible random state sampler."""

from __future__ import annotations

import pytest

from ncbf_gym import ACCParams


@pytest.fixture(scope="session")
def params() -> ACCParams:
    return ACCParams()
