"""Shared fixtures: the paper's parameters and a reproducible random state sampler."""

from __future__ import annotations

from pathlib import Path

import pytest

import ncbf_gym
from ncbf_gym import ACCParams

try:
    import ncbf_gym.agents
except ModuleNotFoundError as exc:  # a checkout's ncbf_gym/ shadows a regular install
    raise ModuleNotFoundError(
        f"{exc} in ncbf_gym at {Path(ncbf_gym.__file__).parent}: the install maps the "
        "repository's agents/ and configs/ into ncbf_gym; from a checkout, install it with "
        'pip install -e ".[test]"'
    ) from exc


@pytest.fixture(scope="session")
def params() -> ACCParams:
    return ACCParams()
