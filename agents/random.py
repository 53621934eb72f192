"""Uniformly random actions, seeded per episode."""

from __future__ import annotations

from typing import Any

import numpy as np

from ncbf_gym.agents.base import Agent, observation
from ncbf_gym.errors import ConfigError
from ncbf_gym.params import ACCParams

__all__ = ["RandomAgent"]


class RandomAgent(Agent):
    """Actions drawn uniformly from ``[-1, 1]`` on every step.

    Args:
        seed: Seed of the generator until the first :meth:`reset` with a seed.
        params: Model parameters (unused; for a uniform signature).
    """

    name = "random"

    def __init__(self, seed: int | None = None, params: ACCParams | dict | None = None) -> None:
        super().__init__(params)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ConfigError(f"RandomAgent: seed={seed!r} is invalid: expected an int or None")
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        """Reseed the generator (``None`` keeps the current stream)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def act(self, obs: Any) -> np.ndarray:
        observation(obs)  # a bad observation is an error even when it is not used
        return self._rng.uniform(-1.0, 1.0, size=1).astype(np.float32)
